"""Importers for annotation-tool exports: VIA (CSV or JSON), labelme, COCO, CVAT segmentation masks.

Every importer reads the tool's export into frames ``(file name, regions)``, rasterises polygons
with OpenCV (``cv2.fillPoly``, sub-pixel vertices), merges all regions of a frame into one lumen
mask (union), orders frames by the number at the end of the file name, groups them by the name
before that number (one group = one video) and splits each group into runs of consecutive frames,
one case per run (``<case>_part<k>``), exactly as the video importer does.

A frame the tool lists but without any region is handled by ``empty``: ``"skip"`` leaves it out
(which splits the run there), ``"empty"`` imports it with an all-wall mask. Labels outside the field
of view (the black border of real endoscopes, ``deploy.fov``) are set to wall unless ``fov=False``.
``case.json`` records the tool, the annotation file, and per frame the source file and its number
of regions.
"""

from __future__ import annotations

import base64
import csv
import json
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from lumenseg.data.format import DatasetError
from lumenseg.data.importers import IMAGE_EXTS

_SHIFT = 4  # fixed-point bits for cv2.fillPoly: vertices at 1/16 px


@dataclass
class Frame:
    """One annotated image: its file name, size (h, w) if the export says, and its regions.

    ``polygons``: arrays (N, 2) of (x, y) px; ``masks``: full-size {0,1} masks (RLE, mask PNGs).
    """

    file: str
    size: tuple[int, int] | None = None
    polygons: list[np.ndarray] = field(default_factory=list)
    masks: list[np.ndarray] = field(default_factory=list)
    image: np.ndarray | None = None  # an image embedded in the export (labelme imageData)

    @property
    def n_regions(self) -> int:
        return len(self.polygons) + len(self.masks)


def rasterise(frame: Frame, shape: tuple[int, int]) -> np.ndarray:
    """The union of a frame's regions as a uint8 {0,1} mask of ``shape`` (h, w)."""
    out = np.zeros(shape, np.uint8)
    polys = [np.round(np.asarray(p, np.float64) * (1 << _SHIFT)).astype(np.int32)
             for p in frame.polygons if len(p) >= 3]
    if polys:
        cv2.fillPoly(out, polys, 1, lineType=cv2.LINE_8, shift=_SHIFT)
    for m in frame.masks:
        if m.shape != shape:
            raise DatasetError(f"{frame.file}: region mask {m.shape} but image {shape}")
        out |= (m > 0).astype(np.uint8)
    return out


# --- shapes ------------------------------------------------------------------------------------

def _ellipse(cx: float, cy: float, rx: float, ry: float, theta_rad: float = 0.0) -> np.ndarray:
    t = np.linspace(0.0, 2.0 * np.pi, 72, endpoint=False)
    x, y = rx * np.cos(t), ry * np.sin(t)
    c, s = np.cos(theta_rad), np.sin(theta_rad)
    return np.stack([cx + c * x - s * y, cy + s * x + c * y], axis=1)


def _rect(x: float, y: float, w: float, h: float) -> np.ndarray:
    return np.array([[x, y], [x + w, y], [x + w, y + h], [x, y + h]], np.float64)


def _via_shape(sa: dict, where: str) -> np.ndarray | None:
    """A VIA 2 ``shape_attributes`` dict as a polygon; None for shapes without area."""
    name = sa.get("name")
    try:
        if name == "polygon":
            xs, ys = sa["all_points_x"], sa["all_points_y"]
            if len(xs) != len(ys):
                raise DatasetError(f"{where}: all_points_x and all_points_y differ in length")
            return np.stack([np.asarray(xs, float), np.asarray(ys, float)], axis=1)
        if name == "rect":
            return _rect(sa["x"], sa["y"], sa["width"], sa["height"])
        if name == "circle":
            return _ellipse(sa["cx"], sa["cy"], sa["r"], sa["r"])
        if name == "ellipse":
            return _ellipse(sa["cx"], sa["cy"], sa["rx"], sa["ry"], float(sa.get("theta", 0.0)))
    except KeyError as e:
        raise DatasetError(f"{where}: {name} region without key {e}") from None
    if name in ("point", "polyline", None):
        return None
    raise DatasetError(f"{where}: unknown VIA shape {name!r}")


def _label_ok(attrs: dict, label: str | None) -> bool:
    return label is None or label in {str(v) for v in attrs.values()} or label in attrs


# --- readers: each returns {file name: Frame} ---------------------------------------------------

def read_via(path: Path, label: str | None = None) -> dict[str, Frame]:
    """VIA 2 export: the CSV (``filename,file_size,file_attributes,region_count,region_id,
    region_shape_attributes,region_attributes``) or the JSON (project or ``via_region_data``)."""
    frames: dict[str, Frame] = {}
    if path.suffix.lower() == ".csv":
        with open(path, newline="") as fh:
            rows = list(csv.DictReader(fh))
        need = {"filename", "region_count", "region_shape_attributes", "region_attributes"}
        if not rows or not need <= set(rows[0]):
            raise DatasetError(f"{path}: not a VIA CSV export (columns {sorted(need)} expected)")
        for i, row in enumerate(rows, start=2):
            where = f"{path} line {i}"
            fr = frames.setdefault(row["filename"], Frame(row["filename"]))
            try:
                sa = json.loads(row["region_shape_attributes"] or "{}")
                ra = json.loads(row["region_attributes"] or "{}")
            except json.JSONDecodeError as e:
                raise DatasetError(f"{where}: malformed region JSON ({e})") from None
            if sa and _label_ok(ra, label):
                poly = _via_shape(sa, where)
                if poly is not None:
                    fr.polygons.append(poly)
        return frames
    try:
        obj = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise DatasetError(f"{path}: malformed VIA JSON ({e})") from None
    items = obj.get("_via_img_metadata", obj)
    for key, it in items.items():
        if not isinstance(it, dict) or "filename" not in it:
            raise DatasetError(f"{path}: entry {key!r} has no 'filename' (VIA 2 JSON expected)")
        fr = frames.setdefault(it["filename"], Frame(it["filename"]))
        regions = it.get("regions", [])
        regions = regions.values() if isinstance(regions, dict) else regions  # VIA 1 used a dict
        for reg in regions:
            if _label_ok(reg.get("region_attributes", {}), label):
                poly = _via_shape(reg.get("shape_attributes", {}), f"{path} {it['filename']}")
                if poly is not None:
                    fr.polygons.append(poly)
    return frames


def _labelme_mask(shape: dict, size: tuple[int, int], where: str) -> np.ndarray:
    """labelme >= 5.3 ``shape_type: mask``: a base64 PNG covering the box given by ``points``."""
    (x1, y1), (x2, y2) = shape["points"][:2]
    buf = np.frombuffer(base64.b64decode(shape["mask"]), np.uint8)
    m = cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE)
    if m is None:
        raise DatasetError(f"{where}: undecodable mask")
    out = np.zeros(size, np.uint8)
    x1, y1 = int(round(x1)), int(round(y1))
    hh, ww = min(m.shape[0], size[0] - y1), min(m.shape[1], size[1] - x1)
    out[y1:y1 + hh, x1:x1 + ww] = m[:hh, :ww] > 0
    del x2, y2
    return out


def read_labelme(folder: Path, label: str | None = None) -> dict[str, Frame]:
    """A folder of labelme JSON files (one per image: ``shapes``, ``imagePath``, ``imageHeight``,
    ``imageWidth``, optional ``imageData``); images of the folder without a JSON are unannotated."""
    if not folder.is_dir():
        raise DatasetError(f"{folder}: folder does not exist")
    frames: dict[str, Frame] = {}
    for jp in sorted(folder.glob("*.json")):
        try:
            obj = json.loads(jp.read_text())
        except (OSError, json.JSONDecodeError) as e:
            raise DatasetError(f"{jp}: malformed labelme JSON ({e})") from None
        if "shapes" not in obj or "imagePath" not in obj:
            raise DatasetError(f"{jp}: not a labelme file (keys 'shapes' and 'imagePath' expected)")
        name = Path(obj["imagePath"].replace("\\", "/")).name
        size = (int(obj["imageHeight"]), int(obj["imageWidth"])) if "imageHeight" in obj else None
        fr = Frame(name, size)
        if obj.get("imageData"):
            buf = np.frombuffer(base64.b64decode(obj["imageData"]), np.uint8)
            fr.image = cv2.imdecode(buf, cv2.IMREAD_COLOR)
            fr.size = fr.size or fr.image.shape[:2]
        for k, sh in enumerate(obj["shapes"]):
            if label is not None and sh.get("label") != label:
                continue
            kind, pts, where = sh.get("shape_type") or "polygon", sh.get("points", []), f"{jp} shape {k}"
            if kind == "polygon":
                fr.polygons.append(np.asarray(pts, float))
            elif kind == "rectangle":
                (x1, y1), (x2, y2) = pts[:2]
                fr.polygons.append(_rect(min(x1, x2), min(y1, y2), abs(x2 - x1), abs(y2 - y1)))
            elif kind == "circle":
                (cx, cy), (px, py) = pts[:2]
                r = float(np.hypot(px - cx, py - cy))
                fr.polygons.append(_ellipse(cx, cy, r, r))
            elif kind == "mask":
                if fr.size is None:
                    raise DatasetError(f"{where}: mask shape but no imageHeight/imageWidth")
                fr.masks.append(_labelme_mask(sh, fr.size, where))
            elif kind not in ("point", "points", "line", "linestrip"):
                raise DatasetError(f"{where}: unknown labelme shape_type {kind!r}")
        frames[name] = fr
    if not frames:
        raise DatasetError(f"{folder}: no labelme .json files")
    for p in sorted(folder.iterdir()):
        if p.suffix.lower() in IMAGE_EXTS and p.name not in frames:
            frames[p.name] = Frame(p.name)
    return frames


def read_coco(path: Path, label: str | None = None) -> dict[str, Frame]:
    """A COCO instances JSON: polygons (lists of x, y) and RLE (``counts`` list or string, via
    pycocotools); every image listed is a frame, those without annotations are unannotated."""
    from pycocotools import mask as cocomask  # the reference RLE codec (kept by the COCO team)

    try:
        obj = json.loads(path.read_text())
        images, anns = obj["images"], obj.get("annotations", [])
    except (OSError, json.JSONDecodeError, KeyError, TypeError) as e:
        raise DatasetError(f"{path}: not a COCO JSON with an 'images' list ({e})") from None
    cats = {c["id"]: c.get("name") for c in obj.get("categories", [])}
    if label is not None and label not in cats.values():
        raise DatasetError(f"{path}: no category named {label!r} (have {sorted(map(str, cats.values()))})")
    by_id: dict[int, Frame] = {}
    for im in images:
        by_id[im["id"]] = Frame(str(im["file_name"]), (int(im["height"]), int(im["width"])))
    for a in anns:
        fr = by_id.get(a["image_id"])
        where = f"{path} annotation {a.get('id')}"
        if fr is None:
            raise DatasetError(f"{where}: image_id {a['image_id']} not in 'images'")
        if label is not None and cats.get(a.get("category_id")) != label:
            continue
        seg = a.get("segmentation")
        h, w = fr.size
        if isinstance(seg, list):
            fr.polygons += [np.asarray(s, float).reshape(-1, 2) for s in seg if len(s) >= 6]
        elif isinstance(seg, dict) and "counts" in seg:
            rle = cocomask.frPyObjects(seg, h, w) if isinstance(seg["counts"], list) else seg
            if isinstance(rle.get("counts"), str):
                rle = {**rle, "counts": rle["counts"].encode()}
            if list(rle["size"]) != [h, w]:
                raise DatasetError(f"{where}: RLE size {rle['size']} but image {h}x{w}")
            with warnings.catch_warnings():  # pycocotools 2.0.x vs numpy 2 copy-keyword notice
                warnings.simplefilter("ignore", DeprecationWarning)
                fr.masks.append(cocomask.decode(rle).astype(np.uint8))
        else:
            raise DatasetError(f"{where}: segmentation must be a polygon list or an RLE dict")
    return {f.file: f for f in by_id.values()}


def _cvat_labelmap(path: Path) -> dict[str, tuple[int, int, int]]:
    out = {}
    for line in path.read_text().splitlines():
        if not line.strip() or line.startswith("#"):
            continue
        name, colour = line.split(":")[:2]
        out[name] = tuple(int(c) for c in colour.split(","))
    return out


def read_cvat(root: Path, label: str | None = None) -> dict[str, Frame]:
    """CVAT "Segmentation mask 1.1" (unzipped): ``labelmap.txt``, ``ImageSets/Segmentation/
    default.txt`` and ``SegmentationClass/<name>.png`` coloured by label. CVAT writes a mask for
    every image, so an all-background mask counts as unannotated."""
    lm_path, cls = root / "labelmap.txt", root / "SegmentationClass"
    if not lm_path.is_file() or not cls.is_dir():
        raise DatasetError(f"{root}: not a CVAT Segmentation mask export "
                           "(labelmap.txt and SegmentationClass/ expected)")
    lm = _cvat_labelmap(lm_path)
    wanted = {k: v for k, v in lm.items() if k != "background" and (label is None or k == label)}
    if not wanted:
        raise DatasetError(f"{lm_path}: no label {label or '(other than background)'} "
                           f"(have {sorted(lm)})")
    listing = root / "ImageSets" / "Segmentation" / "default.txt"
    stems = (listing.read_text().split() if listing.is_file()
             else sorted(p.stem for p in cls.glob("*.png")))
    frames = {}
    for stem in stems:
        mp = cls / f"{stem}.png"
        m = cv2.imread(str(mp), cv2.IMREAD_COLOR)
        if m is None:
            raise DatasetError(f"{mp}: missing or unreadable class mask")
        rgb = m[..., ::-1]
        fr = Frame(stem, m.shape[:2])
        for colour in wanted.values():
            region = np.all(rgb == np.asarray(colour, np.uint8), axis=-1)
            if region.any():
                fr.masks.append(region.astype(np.uint8))
        frames[stem] = fr
    return frames


# --- writing -----------------------------------------------------------------------------------
