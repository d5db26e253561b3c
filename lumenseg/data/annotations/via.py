"""VIA 2 exports (VGG Image Annotator): the CSV or the JSON (project or ``via_region_data``);
polygons, rectangles, circles and ellipses become polygons, points and polylines are left out."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from lumenseg.data.annotations.frame import Frame, ellipse, label_matches, number, polygon, rect
from lumenseg.data.format import DatasetError
from lumenseg.data.limits import load_json


def _via_shape(sa: dict, where: str) -> np.ndarray | None:
    """A VIA 2 ``shape_attributes`` dict as a polygon; None for shapes without area."""
    if not isinstance(sa, dict):
        raise DatasetError(f"{where}: shape_attributes must be an object, got {str(sa)[:40]!r}")
    name = sa.get("name")
    if name == "polygon":
        xs, ys = sa.get("all_points_x"), sa.get("all_points_y")
        if not isinstance(xs, list) or not isinstance(ys, list):
            raise DatasetError(f"{where}: polygon region needs lists all_points_x, all_points_y")
        if len(xs) != len(ys):
            raise DatasetError(f"{where}: all_points_x and all_points_y differ in length")
        return polygon(list(zip(xs, ys, strict=True)), where)
    if name == "rect":
        return rect(number(sa, "x", where), number(sa, "y", where), number(sa, "width", where),
                     number(sa, "height", where))
    if name == "circle":
        r = number(sa, "r", where, 0.0)
        return ellipse(number(sa, "cx", where), number(sa, "cy", where), r, r)
    if name == "ellipse":
        return ellipse(number(sa, "cx", where), number(sa, "cy", where), number(sa, "rx", where, 0.0),
                        number(sa, "ry", where, 0.0),
                        number(sa, "theta", where) if "theta" in sa else 0.0)
    if name in ("point", "polyline", None):
        return None
    raise DatasetError(f"{where}: unknown VIA shape {str(name)[:40]!r}")


def _via_csv_rows(path: Path) -> list[dict]:
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            reader = csv.DictReader(fh)
            try:
                return list(reader)
            except csv.Error as e:  # e.g. a field over csv's 128 KB limit
                raise DatasetError(f"{path} line {reader.line_num}: unreadable CSV ({e})") from None
    except UnicodeDecodeError as e:
        raise DatasetError(f"{path}: not UTF-8 text ({e})") from None


def read_via(path: Path, label: str | None = None) -> dict[str, Frame]:
    """VIA 2 export: the CSV (``filename,file_size,file_attributes,region_count,region_id,
    region_shape_attributes,region_attributes``) or the JSON (project or ``via_region_data``)."""
    frames: dict[str, Frame] = {}
    if path.suffix.lower() == ".csv":
        rows = _via_csv_rows(path)
        need = {"filename", "region_count", "region_shape_attributes", "region_attributes"}
        if not rows or not need <= set(rows[0]):
            raise DatasetError(f"{path}: not a VIA CSV export (columns {sorted(need)} expected)")
        for i, row in enumerate(rows, start=2):
            where = f"{path} line {i}"
            if any(row.get(k) is None for k in need):
                raise DatasetError(f"{where}: a short row (columns {sorted(need)} expected)")
            fr = frames.setdefault(row["filename"], Frame(row["filename"]))
            try:
                sa = json.loads(row["region_shape_attributes"] or "{}")
                ra = json.loads(row["region_attributes"] or "{}")
            except json.JSONDecodeError as e:
                raise DatasetError(f"{where}: malformed region JSON ({e})") from None
            except RecursionError:
                raise DatasetError(f"{where}: region JSON nested too deeply") from None
            if sa and label_matches(ra, label):
                poly = _via_shape(sa, where)
                if poly is not None:
                    fr.polygons.append(poly)
                    fr.where.append(where)
        return frames
    obj = load_json(path, "VIA JSON")
    if not isinstance(obj, dict):
        raise DatasetError(f"{path}: a VIA JSON must be an object, got {type(obj).__name__}")
    items = obj.get("_via_img_metadata", obj)
    if not isinstance(items, dict):
        raise DatasetError(f"{path}: key '_via_img_metadata' must be an object")
    for key, it in items.items():
        if not isinstance(it, dict) or not isinstance(it.get("filename"), str):
            raise DatasetError(f"{path}: entry {str(key)[:60]!r} has no 'filename' string (VIA 2 "
                               "JSON expected)")
        fr = frames.setdefault(it["filename"], Frame(it["filename"]))
        regions = it.get("regions", [])
        regions = regions.values() if isinstance(regions, dict) else regions  # VIA 1 used a dict
        if not isinstance(regions, (list, type({}.values()))):
            raise DatasetError(f"{path}: {it['filename']}: 'regions' must be a list")
        for k, reg in enumerate(regions):
            where = f"{path} {it['filename']} region {k}"
            if not isinstance(reg, dict):
                raise DatasetError(f"{where}: a region must be an object, got {str(reg)[:40]!r}")
            if label_matches(reg.get("region_attributes", {}), label):
                poly = _via_shape(reg.get("shape_attributes", {}), where)
                if poly is not None:
                    fr.polygons.append(poly)
                    fr.where.append(where)
    return frames
