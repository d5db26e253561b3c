"""Pre-labels: a model's lumen masks as editable polygons in an annotation tool's format, so that
a labeller corrects instead of drawing (``lumenseg-data frames --prelabel MODEL --format F``).

Every format is one the project's importers read back (``lumenseg-data import labelme|coco|cvat``,
lumenseg/data/annotations/), laid out under the output folder ``DIR`` beside ``DIR/images/``:

- labelme: ``DIR/images/<frame>.json`` beside each image (open ``DIR/images`` in labelme);
- coco: ``DIR/annotations.json`` (COCO instances, polygon segmentation, category ``lumen``);
- cvat: CVAT "Segmentation mask 1.1" in ``DIR`` (``labelmap.txt``, ``ImageSets/Segmentation/
  default.txt``, ``SegmentationClass/``, ``SegmentationObject/``) and the same as ``DIR/cvat.zip``
  to upload; CVAT turns the masks into polygons on import.

Polygons are the mask's outer contours (OpenCV), simplified with Douglas-Peucker at
``epsilon_px`` (px; 0 keeps every contour vertex); holes are not kept (the importers fill the
union of polygons). A frame where the model finds no lumen gets no polygon.
"""

from __future__ import annotations

import json
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from lumenseg.data.annotations.frame import Frame, rasterise

FORMATS = ("labelme", "cvat", "coco")
LABEL = "lumen"
CVAT_COLOUR = (250, 50, 83)  # RGB of the lumen in the CVAT label map (CVAT's first default)


@dataclass
class Labelled:
    """One extracted frame and its pre-label: ``file`` (name under DIR/images), ``hw`` (px),
    ``polygons`` ((N, 2) float arrays of x, y px)."""

    file: str
    hw: tuple[int, int]
    polygons: list[np.ndarray] = field(default_factory=list)


def mask_polygons(mask: np.ndarray, epsilon_px: float = 1.0, min_area_px: float = 4.0
                  ) -> list[np.ndarray]:
    """The outer contours of a {0,1} mask as polygons (N >= 3 vertices, x/y px), each simplified
    to within ``epsilon_px``; contours enclosing less than ``min_area_px`` are dropped."""
    m = (np.asarray(mask) > 0).astype(np.uint8)
    contours, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    out = []
    for c in contours:
        if cv2.contourArea(c) < min_area_px and len(c) < 8:
            continue
        p = cv2.approxPolyDP(c, epsilon_px, True) if epsilon_px > 0 else c
        if len(p) >= 3:
            out.append(p.reshape(-1, 2).astype(float))
    return out


def _labelme(fr: Labelled) -> dict:
    shapes = [{"label": LABEL, "points": p.tolist(), "group_id": None, "description": "",
               "shape_type": "polygon", "flags": {}} for p in fr.polygons]
    return {"version": "5.2.1", "flags": {}, "shapes": shapes, "imagePath": fr.file,
            "imageData": None, "imageHeight": int(fr.hw[0]), "imageWidth": int(fr.hw[1])}


def _coco(frames: Sequence[Labelled]) -> dict:
    images, anns = [], []
    for i, fr in enumerate(frames, start=1):
        images.append({"id": i, "file_name": fr.file, "height": int(fr.hw[0]),
                       "width": int(fr.hw[1])})
        for p in fr.polygons:
            x0, y0 = p.min(axis=0)
            x1, y1 = p.max(axis=0)
            anns.append({"id": len(anns) + 1, "image_id": i, "category_id": 1, "iscrowd": 0,
                         "segmentation": [p.ravel().tolist()],
                         "area": float(cv2.contourArea(p.astype(np.float32))),
                         "bbox": [float(x0), float(y0), float(x1 - x0), float(y1 - y0)]})
    return {"info": {"description": "lumenseg pre-labels (model output, to be corrected)"},
            "images": images, "annotations": anns,
            "categories": [{"id": 1, "name": LABEL, "supercategory": ""}]}


def _fill(fr: Labelled) -> np.ndarray:
    return rasterise(Frame(fr.file, fr.hw, list(fr.polygons)), fr.hw)


def _write_png(path: Path, img: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), img):
        raise OSError(f"{path}: could not write PNG")


def _cvat(root: Path, frames: Sequence[Labelled]) -> list[Path]:
    files = [root / "labelmap.txt", root / "ImageSets" / "Segmentation" / "default.txt"]
    files[0].write_text("# label:color_rgb:parts:actions\nbackground:0,0,0::\n"
                        f"{LABEL}:{','.join(map(str, CVAT_COLOUR))}::\n")
    files[1].parent.mkdir(parents=True, exist_ok=True)
    files[1].write_text("".join(f"{Path(fr.file).stem}\n" for fr in frames))
    bgr = np.asarray(CVAT_COLOUR[::-1], np.uint8)
    for fr in frames:
        m = _fill(fr) > 0
        cls = np.zeros((*fr.hw, 3), np.uint8)
        cls[m] = bgr
        obj = np.zeros((*fr.hw, 3), np.uint8)  # one instance colour per polygon
        for k, p in enumerate(fr.polygons):
            one = _fill(Labelled(fr.file, fr.hw, [p])) > 0
            obj[one] = ((37 * (k + 1)) % 256, (91 * (k + 1)) % 256, (173 * (k + 1)) % 256)
        stem = Path(fr.file).stem
        for sub, img in (("SegmentationClass", cls), ("SegmentationObject", obj)):
            _write_png(root / sub / f"{stem}.png", img)
            files.append(root / sub / f"{stem}.png")
    return files


def write_prelabels(root: Path, fmt: str, frames: Sequence[Labelled]) -> Path:
    """Write ``frames``' polygons under ``root`` in format ``fmt`` (see the module docstring);
    return what ``lumenseg-data import <fmt> --src`` takes."""
    if fmt not in FORMATS:
        raise ValueError(f"--format {fmt!r}: expected one of {', '.join(FORMATS)}")
    if fmt == "labelme":
        for fr in frames:
            (root / "images" / f"{Path(fr.file).stem}.json").write_text(
                json.dumps(_labelme(fr), indent=1))
        return root / "images"
    if fmt == "coco":
        (root / "annotations.json").write_text(json.dumps(_coco(frames)))
        return root / "annotations.json"
    files = _cvat(root, frames)
    with zipfile.ZipFile(root / "cvat.zip", "w", zipfile.ZIP_DEFLATED) as z:
        for p in files:
            z.write(p, p.relative_to(root).as_posix())
    return root
