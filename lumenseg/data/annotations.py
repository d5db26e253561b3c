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

Hostile exports (docs/contracts.md, "Hostile inputs"): every vertex must be a finite number (else
an error naming the file and region); a region is cut at the image border by the rasteriser, with
a warning when any vertex lies outside the image, and refused when a vertex lies more than one
image size outside it (no drawing tool puts one there). Sizes are checked against the pixel
limit before anything is decoded (``lumenseg.data.limits``).
"""

from __future__ import annotations

import base64
import binascii
import csv
import json
import logging
import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from deploy.plumbing.safepath import resolve_inside
from lumenseg.data.format import DatasetError
from lumenseg.data.importers import IMAGE_EXTS
from lumenseg.data.limits import check_size, checked_header, imdecode, imread, load_json

log = logging.getLogger("lumenseg.data")

_SHIFT = 4  # fixed-point bits for cv2.fillPoly: vertices at 1/16 px


@dataclass
class Frame:
    """One annotated image: its file name, size (h, w) if the export says, and its regions.

    ``polygons``: arrays (N, 2) of (x, y) px; ``masks``: full-size {0,1} masks (RLE, mask PNGs);
    ``where``: for each polygon, the file and region it came from (for error messages).
    """

    file: str
    size: tuple[int, int] | None = None
    polygons: list[np.ndarray] = field(default_factory=list)
    masks: list[np.ndarray] = field(default_factory=list)
    image: np.ndarray | None = None  # an image embedded in the export (labelme imageData)
    where: list[str] = field(default_factory=list)

    def add_polygon(self, pts: object, where: str) -> None:
        """Append a polygon (N x 2 numbers, x y px) after checking every vertex is finite."""
        self.polygons.append(polygon(pts, where))
        self.where.append(where)

    @property
    def n_regions(self) -> int:
        return len(self.polygons) + len(self.masks)


def polygon(pts: object, where: str) -> np.ndarray:
    """``pts`` as a float64 (N, 2) array of (x, y) px; DatasetError naming ``where`` unless it is
    a list of numeric pairs with every coordinate finite."""
    try:
        a = np.asarray(pts, np.float64)
    except (TypeError, ValueError, OverflowError):
        raise DatasetError(f"{where}: vertices must be numbers (x, y) px, got "
                           f"{str(pts)[:80]}") from None
    if a.size == 0:
        return a.reshape(0, 2)
    if a.ndim != 2 or a.shape[1] != 2:
        raise DatasetError(f"{where}: vertices must be (x, y) pairs, got shape {list(a.shape)}")
    if not np.isfinite(a).all():
        k = int(np.flatnonzero(~np.isfinite(a).all(axis=1))[0])
        raise DatasetError(f"{where}: vertex {k} is {a[k].tolist()}: coordinates must be finite")
    return a


def check_inside(pts: np.ndarray, shape: tuple[int, int], where: str) -> None:
    """The clipping rule: vertices inside the image are drawn as they are; a vertex outside it
    but within one image size of its border is a warning (the rasteriser cuts the region at the
    border); one farther out is a DatasetError naming ``where``."""
    if len(pts) == 0:
        return
    h, w = shape
    x, y = pts[:, 0], pts[:, 1]
    far = (x < -w) | (x > 2 * w) | (y < -h) | (y > 2 * h)
    if far.any():
        k = int(np.flatnonzero(far)[0])
        raise DatasetError(f"{where}: vertex {k} at {pts[k].tolist()} px is far outside the "
                           f"{w}x{h} image (more than one image size beyond its border)")
    out = (x < 0) | (x > w) | (y < 0) | (y > h)
    if out.any():
        log.warning("warning: %s: %d vertex(es) outside the %dx%d image; the region is cut at "
                    "the image border", where, int(out.sum()), w, h)


def rasterise(frame: Frame, shape: tuple[int, int]) -> np.ndarray:
    """The union of a frame's regions as a uint8 {0,1} mask of ``shape`` (h, w); vertices are
    checked with ``check_inside`` first."""
    out = np.zeros(shape, np.uint8)
    for k, p in enumerate(frame.polygons):
        where = frame.where[k] if k < len(frame.where) else f"{frame.file} region {k}"
        check_inside(polygon(p, where), shape, where)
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


def _num(obj: dict, key: str, where: str, min_value: float | None = None) -> float:
    """``obj[key]`` as a finite float (>= ``min_value`` if given); DatasetError naming the key."""
    if key not in obj:
        raise DatasetError(f"{where}: region without key {key!r}")
    v = obj[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise DatasetError(f"{where}: {key} = {str(v)[:40]!r}, expected a finite number")
    if min_value is not None and v < min_value:
        raise DatasetError(f"{where}: {key} = {v!r}, expected >= {min_value:g}")
    return float(v)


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
        return _rect(_num(sa, "x", where), _num(sa, "y", where), _num(sa, "width", where),
                     _num(sa, "height", where))
    if name == "circle":
        r = _num(sa, "r", where, 0.0)
        return _ellipse(_num(sa, "cx", where), _num(sa, "cy", where), r, r)
    if name == "ellipse":
        return _ellipse(_num(sa, "cx", where), _num(sa, "cy", where), _num(sa, "rx", where, 0.0),
                        _num(sa, "ry", where, 0.0),
                        _num(sa, "theta", where) if "theta" in sa else 0.0)
    if name in ("point", "polyline", None):
        return None
    raise DatasetError(f"{where}: unknown VIA shape {str(name)[:40]!r}")


def _label_ok(attrs: object, label: str | None) -> bool:
    if label is None:
        return True
    if not isinstance(attrs, dict):
        return False
    return label in {str(v) for v in attrs.values()} or label in attrs


# --- readers: each returns {file name: Frame} ---------------------------------------------------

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
            if sa and _label_ok(ra, label):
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
            if _label_ok(reg.get("region_attributes", {}), label):
                poly = _via_shape(reg.get("shape_attributes", {}), where)
                if poly is not None:
                    fr.polygons.append(poly)
                    fr.where.append(where)
    return frames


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
            fr.polygons.append(_rect(min(x1, x2), min(y1, y2), abs(x2 - x1), abs(y2 - y1)))
            fr.where.append(where)
        elif kind == "circle":
            (cx, cy), (px, py) = _points(pts, 2, where)
            r = float(np.hypot(px - cx, py - cy))
            fr.polygons.append(_ellipse(cx, cy, r, r))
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


def _rle(seg: dict, h: int, w: int, where: str) -> dict:
    """A COCO RLE checked before decoding: ``size`` [h, w] of its image, ``counts`` a list of
    non-negative integers summing to h * w, or a compressed string."""
    size = seg.get("size", [h, w])
    if not isinstance(size, list) or size != [h, w]:
        raise DatasetError(f"{where}: RLE size {str(size)[:40]} but image {h}x{w}")
    counts = seg["counts"]
    if isinstance(counts, list):
        if not all(isinstance(c, int) and not isinstance(c, bool) and c >= 0 for c in counts):
            bad = next(c for c in counts if not (isinstance(c, int) and not isinstance(c, bool)
                                                 and c >= 0))
            raise DatasetError(f"{where}: RLE counts hold {str(bad)[:40]!r}; expected "
                               "non-negative integers")
        if sum(counts) != h * w:
            raise DatasetError(f"{where}: RLE counts sum to {sum(counts)}, the image has "
                               f"{h}x{w} = {h * w} px")
        return {"counts": counts, "size": [h, w]}
    if isinstance(counts, str):
        return {"counts": counts.encode(), "size": [h, w]}
    raise DatasetError(f"{where}: RLE counts must be a list of integers or a string")


def read_coco(path: Path, label: str | None = None) -> dict[str, Frame]:
    """A COCO instances JSON: polygons (lists of x, y) and RLE (``counts`` list or string, via
    pycocotools); every image listed is a frame, those without annotations are unannotated."""
    from pycocotools import mask as cocomask  # the reference RLE codec (kept by the COCO team)

    obj = load_json(path, "COCO JSON")
    if not isinstance(obj, dict) or not isinstance(obj.get("images"), list):
        raise DatasetError(f"{path}: not a COCO JSON with an 'images' list")
    images, anns = obj["images"], obj.get("annotations", [])
    if not isinstance(anns, list) or not isinstance(obj.get("categories", []), list):
        raise DatasetError(f"{path}: keys 'annotations' and 'categories' must be lists")
    cats = {c.get("id"): c.get("name") for c in obj.get("categories", []) if isinstance(c, dict)}
    if label is not None and label not in cats.values():
        raise DatasetError(f"{path}: no category named {label!r} (have {sorted(map(str, cats.values()))})")
    by_id: dict[int, Frame] = {}
    for k, im in enumerate(images):
        where = f"{path} images[{k}]"
        if not isinstance(im, dict) or not isinstance(im.get("file_name"), str) \
                or "id" not in im:
            raise DatasetError(f"{where}: expected an object with 'id', 'file_name' (a string), "
                               "'height', 'width'")
        size = check_size(im.get("height"), im.get("width"), f"{where} height/width")
        by_id[im["id"]] = Frame(im["file_name"], size)
    for a in anns:
        if not isinstance(a, dict) or "image_id" not in a:
            raise DatasetError(f"{path}: an annotation must be an object with an 'image_id'")
        where = f"{path} annotation {str(a.get('id'))[:20]}"
        fr = by_id.get(a["image_id"]) if isinstance(a["image_id"], (int, str)) else None
        if fr is None:
            raise DatasetError(f"{where}: image_id {str(a['image_id'])[:20]} not in 'images'")
        if label is not None and cats.get(a.get("category_id")) != label:
            continue
        seg = a.get("segmentation")
        h, w = fr.size
        if isinstance(seg, list):
            for j, s in enumerate(seg):
                if not isinstance(s, list) or len(s) % 2:
                    raise DatasetError(f"{where} polygon {j}: expected a flat list x1, y1, x2, "
                                       "y2, ...")
                if len(s) >= 6:
                    fr.add_polygon([s[i:i + 2] for i in range(0, len(s), 2)],
                                   f"{where} polygon {j}")
        elif isinstance(seg, dict) and "counts" in seg:
            rle = _rle(seg, h, w, where)
            if isinstance(rle["counts"], list):
                rle = cocomask.frPyObjects(rle, h, w)
            with warnings.catch_warnings():  # pycocotools 2.0.x vs numpy 2 copy-keyword notice
                warnings.simplefilter("ignore", DeprecationWarning)
                try:
                    fr.masks.append(cocomask.decode(rle).astype(np.uint8))
                except (ValueError, TypeError, OverflowError) as e:
                    raise DatasetError(f"{where}: undecodable RLE ({e})") from None
        else:
            raise DatasetError(f"{where}: segmentation must be a polygon list or an RLE dict")
    return {f.file: f for f in by_id.values()}


def _cvat_labelmap(path: Path) -> dict[str, tuple[int, int, int]]:
    """``labelmap.txt``: lines ``name:r,g,b:parts:actions``, each colour 0..255."""
    out = {}
    for i, line in enumerate(path.read_text(encoding="utf-8", errors="replace").splitlines(), 1):
        if not line.strip() or line.startswith("#"):
            continue
        parts = line.split(":")
        try:
            colour = tuple(int(c) for c in parts[1].split(","))
        except (IndexError, ValueError):
            colour = ()
        if len(colour) != 3 or not all(0 <= c <= 255 for c in colour):
            raise DatasetError(f"{path} line {i}: {line[:60]!r}: expected name:r,g,b with each "
                               "colour 0..255")
        out[parts[0]] = colour
    return out


def read_cvat(root: Path, label: str | None = None) -> dict[str, Frame]:
    """CVAT "Segmentation mask 1.1" (unzipped): ``labelmap.txt``, ``ImageSets/Segmentation/
    default.txt`` and ``SegmentationClass/<name>.png`` coloured by label. CVAT writes a mask for
    every image, so an all-background mask counts as unannotated. A stem whose mask lies outside
    ``SegmentationClass/`` (``..``, a symbolic link out) is refused."""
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
    stems = (listing.read_text(encoding="utf-8", errors="replace").split() if listing.is_file()
             else sorted(p.stem for p in cls.glob("*.png")))
    frames = {}
    for stem in stems:
        mp = resolve_inside(cls, f"{stem}.png", str(listing), DatasetError)
        if not mp.is_file():
            raise DatasetError(f"{cls / (stem + '.png')}: missing class mask")
        m = imread(mp, cv2.IMREAD_COLOR, "class mask")
        rgb = m[..., ::-1]
        fr = Frame(stem, m.shape[:2])
        for colour in wanted.values():
            region = np.all(rgb == np.asarray(colour, np.uint8), axis=-1)
            if region.any():
                fr.masks.append(region.astype(np.uint8))
        frames[stem] = fr
    return frames
