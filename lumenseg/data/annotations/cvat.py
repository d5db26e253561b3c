"""CVAT "Segmentation mask 1.1" exports: class masks coloured by ``labelmap.txt``."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from deploy.plumbing.safepath import resolve_inside
from lumenseg.data.annotations.frame import Frame
from lumenseg.data.format import DatasetError
from lumenseg.data.limits import imread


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
