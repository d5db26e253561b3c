"""labelme exports: a folder of JSON files, one per image (polygons, rectangles, circles and
labelme >= 5.3 masks; an embedded ``imageData`` image is kept)."""

from __future__ import annotations

import base64
import binascii
from pathlib import Path

import cv2
import numpy as np

from lumenseg.data.annotations.frame import Frame, ellipse, log, polygon, rect
from lumenseg.data.format import DatasetError
from lumenseg.data.importers import IMAGE_EXTS
from lumenseg.data.limits import check_size, checked_header, imdecode, load_json


def _b64(data: object, where: str) -> bytes:
    if not isinstance(data, str):
        raise DatasetError(f"{where}: must be a base64 string, got {type(data).__name__}")
    try:
        return base64.b64decode(data, validate=True)
    except (binascii.Error, ValueError) as e:
        raise DatasetError(f"{where}: not valid base64 ({e})") from None


def _points(pts: object, n: int, where: str) -> np.ndarray:
    a = polygon(pts, where)
    if len(a) < n:
        raise DatasetError(f"{where}: needs {n} points, got {len(a)}")
    return a[:n]


def _labelme_mask(shape: dict, size: tuple[int, int], where: str) -> np.ndarray:
    """labelme >= 5.3 ``shape_type: mask``: a base64 PNG covering the box given by ``points``
    (its top-left corner must lie inside the image; the part of the mask beyond the image's right
    or bottom edge is cut, with a warning)."""
    (x1, y1), _ = _points(shape.get("points"), 2, where)
    buf = _b64(shape.get("mask"), f"{where} key 'mask'")
    hdr = checked_header(buf, f"{where} key 'mask'")
    if hdr.height > size[0] or hdr.width > size[1]:
        raise DatasetError(f"{where}: mask of {hdr.width}x{hdr.height} px is larger than its "
                           f"{size[1]}x{size[0]} image")
    x1, y1 = int(round(x1)), int(round(y1))
    if not (0 <= x1 < size[1] and 0 <= y1 < size[0]):
        raise DatasetError(f"{where}: mask corner ({x1}, {y1}) px is outside the {size[1]}x"
                           f"{size[0]} image")
    m = imdecode(buf, cv2.IMREAD_GRAYSCALE, f"{where} key 'mask'")
    out = np.zeros(size, np.uint8)
    hh, ww = min(m.shape[0], size[0] - y1), min(m.shape[1], size[1] - x1)
    if (hh, ww) != m.shape[:2]:
        log.warning("warning: %s: the mask extends beyond the image border and is cut there",
                    where)
    out[y1:y1 + hh, x1:x1 + ww] = m[:hh, :ww] > 0
    return out


def _labelme_frame(jp: Path, obj: object, label: str | None) -> Frame:
    if not isinstance(obj, dict):
        raise DatasetError(f"{jp}: a labelme file must be a JSON object, got {type(obj).__name__}")
    if "shapes" not in obj or "imagePath" not in obj:
        raise DatasetError(f"{jp}: not a labelme file (keys 'shapes' and 'imagePath' expected)")
    if not isinstance(obj["imagePath"], str) or not obj["imagePath"]:
        raise DatasetError(f"{jp}: key 'imagePath' = {repr(obj['imagePath'])[:40]}, expected a "
                           "file name")
    if not isinstance(obj["shapes"], list):
        raise DatasetError(f"{jp}: key 'shapes' must be a list")
    name = Path(obj["imagePath"].replace("\\", "/")).name
    size = None
    if "imageHeight" in obj or "imageWidth" in obj:
        size = check_size(obj.get("imageHeight"), obj.get("imageWidth"),
                          f"{jp} keys imageHeight/imageWidth")
    fr = Frame(name, size)
    if obj.get("imageData"):
        buf = _b64(obj["imageData"], f"{jp} key 'imageData'")
        hdr = checked_header(buf, f"{jp} key 'imageData'")
        if size is not None and (hdr.height, hdr.width) != size:
            raise DatasetError(f"{jp}: imageHeight x imageWidth {size[0]}x{size[1]} but "
                               f"imageData is {hdr.height}x{hdr.width} px")
        fr.image = imdecode(buf, cv2.IMREAD_COLOR, f"{jp} key 'imageData'")
        fr.size = fr.size or fr.image.shape[:2]
    for k, sh in enumerate(obj["shapes"]):
        where = f"{jp} shape {k}"
        if not isinstance(sh, dict):
            raise DatasetError(f"{where}: a shape must be an object, got {str(sh)[:40]!r}")
        if label is not None and sh.get("label") != label:
            continue
        kind, pts = sh.get("shape_type") or "polygon", sh.get("points", [])
        if kind == "polygon":
            fr.add_polygon(pts, where)
        elif kind == "rectangle":
            (x1, y1), (x2, y2) = _points(pts, 2, where)
            fr.polygons.append(rect(min(x1, x2), min(y1, y2), abs(x2 - x1), abs(y2 - y1)))
            fr.where.append(where)
        elif kind == "circle":
            (cx, cy), (px, py) = _points(pts, 2, where)
            r = float(np.hypot(px - cx, py - cy))
            fr.polygons.append(ellipse(cx, cy, r, r))
            fr.where.append(where)
        elif kind == "mask":
            if fr.size is None:
                raise DatasetError(f"{where}: mask shape but no imageHeight/imageWidth")
            fr.masks.append(_labelme_mask(sh, fr.size, where))
        elif kind not in ("point", "points", "line", "linestrip"):
            raise DatasetError(f"{where}: unknown labelme shape_type {str(kind)[:40]!r}")
    return fr


def read_labelme(folder: Path, label: str | None = None) -> dict[str, Frame]:
    """A folder of labelme JSON files (one per image: ``shapes``, ``imagePath``, ``imageHeight``,
    ``imageWidth``, optional ``imageData``); images of the folder without a JSON are unannotated."""
    if not folder.is_dir():
        raise DatasetError(f"{folder}: folder does not exist")
    frames: dict[str, Frame] = {}
    for jp in sorted(folder.glob("*.json")):
        fr = _labelme_frame(jp, load_json(jp, "labelme JSON"), label)
        frames[fr.file] = fr
    if not frames:
        raise DatasetError(f"{folder}: no labelme .json files")
    for p in sorted(folder.iterdir()):
        if p.suffix.lower() in IMAGE_EXTS and p.name not in frames:
            frames[p.name] = Frame(p.name)
    return frames
