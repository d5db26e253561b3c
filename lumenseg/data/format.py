"""The on-disk dataset format (docs/contracts.md, "Dataset"), reading and atomic writing.

    <root>/dataset.json                      {"format_version": 1, "name", "source", "cases": [...]}
    <root>/<case>/case.json                  {"source", "subject", "hue", "fps", ...}
    <root>/<case>/images/000000.png          RGB frame stored as an 8-bit colour PNG
    <root>/<case>/masks/000000.png           single-channel mask, 0 = wall, 255 = lumen

Frame indices are 6-digit, consecutive from 0, and index consecutive video frames.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from deploy.plumbing.fileio import write_json_atomic

FORMAT_VERSION = 1
DATASET_JSON = "dataset.json"
CASE_JSON = "case.json"
IMAGE_DIR = "images"
MASK_DIR = "masks"
INDEX_DIGITS = 6


class DatasetError(ValueError):
    """A dataset that cannot be used; the message names the file and what was expected."""


@dataclass
class CaseInfo:
    """One case (a video or a phantom recording): its folder, frame indices and metadata."""

    case_id: str
    dir: Path
    frames: list[int] = field(default_factory=list)
    meta: dict = field(default_factory=dict)

    def image_path(self, idx: int) -> Path:
        return self.dir / IMAGE_DIR / f"{idx:0{INDEX_DIGITS}d}.png"

    def mask_path(self, idx: int) -> Path:
        return self.dir / MASK_DIR / f"{idx:0{INDEX_DIGITS}d}.png"


@dataclass
class DatasetInfo:
    root: Path
    meta: dict
    cases: list[CaseInfo]

    def case(self, case_id: str) -> CaseInfo:
        for c in self.cases:
            if c.case_id == case_id:
                return c
        raise DatasetError(f"{self.root / DATASET_JSON}: no case named {case_id!r}")

    @property
    def n_frames(self) -> int:
        return sum(len(c.frames) for c in self.cases)


def read_json(path: Path, what: str) -> dict:
    """Read a JSON object or raise DatasetError naming the file."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"{path}: missing {what}")
    try:
        obj = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise DatasetError(f"{path}: malformed {what} ({e})") from e
    if not isinstance(obj, dict):
        raise DatasetError(f"{path}: {what} must be a JSON object, got {type(obj).__name__}")
    return obj


def frame_indices(folder: Path) -> list[int]:
    """Sorted integer indices of the ``NNNNNN.png`` files in ``folder`` (others ignored)."""
    if not folder.is_dir():
        return []
    out = []
    for p in folder.iterdir():
        if p.suffix.lower() == ".png" and p.stem.isdigit() and len(p.stem) == INDEX_DIGITS:
            out.append(int(p.stem))
    return sorted(out)


def check_meta(meta: dict, where: Path | str) -> None:
    """dataset.json's format_version, case names and test_cases; DatasetError naming the key."""
    ver = meta.get("format_version", FORMAT_VERSION)
    if ver != FORMAT_VERSION:
        raise DatasetError(f"{where}: format_version {ver!r} is not supported (this version "
                           f"reads {FORMAT_VERSION})")
    ids = meta.get("cases")
    if not isinstance(ids, list) or not all(isinstance(c, str) for c in ids):
        raise DatasetError(f"{where}: key 'cases' must be a list of case folder names")
    for c in ids:
        if not c or c in (".", "..") or "/" in c or "\\" in c or c.startswith("."):
            raise DatasetError(f"{where}: case name {c!r} must be a plain folder name inside the "
                               "dataset (no '/', '..' or leading '.')")
    tc = meta.get("test_cases")
    if tc is not None and (not isinstance(tc, list) or not all(isinstance(c, str) for c in tc)):
        raise DatasetError(f"{where}: key 'test_cases' must be a list of case names, got "
                           f"{tc!r}")


def load_dataset(root: str | Path) -> DatasetInfo:
    """Read ``dataset.json`` and every ``case.json``; raise DatasetError on a broken structure.

    Frame lists come from the image files present. Use ``lumenseg.data.check`` for a full
    validation of images and masks.
    """
    root = Path(root)
    if not root.is_dir():
        raise DatasetError(f"{root}: dataset folder does not exist")
    meta = read_json(root / DATASET_JSON, "dataset.json")
    check_meta(meta, root / DATASET_JSON)
    ids = meta["cases"]
    cases = []
    for cid in ids:
        cdir = root / cid
        cmeta = read_json(cdir / CASE_JSON, "case.json")
        cases.append(CaseInfo(cid, cdir, frame_indices(cdir / IMAGE_DIR), cmeta))
    return DatasetInfo(root, meta, cases)


def read_mask(path: Path) -> np.ndarray:
    """Read a mask as uint8 HxW in {0, 1} (non-zero = lumen); DatasetError if unreadable."""
    m = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if m is None:
        raise DatasetError(f"{path}: unreadable or truncated mask")
    if m.ndim == 3:
        m = m[..., 0]
    return (m > 0).astype(np.uint8)


def _write_png(path: Path, img: np.ndarray) -> None:
    if not cv2.imwrite(str(path), img):
        raise OSError(f"{path}: could not write PNG")


def write_case(
    root: str | Path,
    case_id: str,
    frames_bgr: Iterable[np.ndarray],
    masks: Iterable[np.ndarray],
    meta: dict,
) -> CaseInfo:
    """Write one case (frames BGR uint8 HxWx3, masks HxW with non-zero = lumen) atomically.

    Everything goes to a hidden temporary folder that is renamed to ``<root>/<case_id>`` at the
    end, so an interrupted write never leaves a half case; an existing case is replaced.
    """
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{case_id}.", dir=root))
    try:
        (tmp / IMAGE_DIR).mkdir()
        (tmp / MASK_DIR).mkdir()
        n = 0
        for i, (img, m) in enumerate(zip(frames_bgr, masks, strict=True)):
            if img.shape[:2] != np.asarray(m).shape[:2]:
                raise DatasetError(
                    f"case {case_id!r} frame {i}: image {img.shape[:2]} and mask "
                    f"{np.asarray(m).shape[:2]} differ in size"
                )
            _write_png(tmp / IMAGE_DIR / f"{i:0{INDEX_DIGITS}d}.png", img)
            _write_png(tmp / MASK_DIR / f"{i:0{INDEX_DIGITS}d}.png",
                       (np.asarray(m) > 0).astype(np.uint8) * 255)
            n += 1
        write_json_atomic(tmp / CASE_JSON, {**meta, "n_frames": n})
        dst = root / case_id
        if dst.exists():
            shutil.rmtree(dst)
        os.replace(tmp, dst)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return CaseInfo(case_id, root / case_id, list(range(n)), {**meta, "n_frames": n})


def write_dataset_json(root: str | Path, name: str, cases: list[str], **extra: object) -> Path:
    """Write ``<root>/dataset.json`` listing ``cases`` (atomic)."""
    path = Path(root) / DATASET_JSON
    write_json_atomic(path, {"format_version": FORMAT_VERSION, "name": name,
                             "cases": list(cases), **extra})
    return path
