"""Validate a dataset folder without modifying it; list every problem with its file."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from PIL import Image

from lumenseg.data.format import (
    CASE_JSON,
    DATASET_JSON,
    IMAGE_DIR,
    INDEX_DIGITS,
    MASK_DIR,
    DatasetError,
    frame_indices,
    read_json,
)


@dataclass
class Problem:
    path: str
    message: str
    fatal: bool = True

    def __str__(self) -> str:
        return f"{'ERROR' if self.fatal else 'warning'}: {self.path}: {self.message}"


@dataclass
class CheckReport:
    root: str
    problems: list[Problem] = field(default_factory=list)
    summary: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return not any(p.fatal for p in self.problems)

    def add(self, path: Path | str, message: str, fatal: bool = True) -> None:
        self.problems.append(Problem(str(path), message, fatal))


def _read_png(path: Path, flags: int) -> np.ndarray | None:
    """Fully decode an image (PIL verifies truncation, OpenCV gives the array) or None."""
    try:
        with Image.open(path) as im:
            im.load()
    except Exception:  # noqa: BLE001 - any decoding failure is reported the same way
        return None
    return cv2.imread(str(path), flags)


def _check_case(rep: CheckReport, cdir: Path, n_frames: int, stats: dict) -> None:
    try:
        meta = read_json(cdir / CASE_JSON, "case.json")
        stats["sources"][str(meta.get("source", "unknown"))] += 1
    except DatasetError as e:
        rep.add(cdir / CASE_JSON, str(e).split(": ", 1)[-1])
    img_dir, mask_dir = cdir / IMAGE_DIR, cdir / MASK_DIR
    for d in (img_dir, mask_dir):
        if not d.is_dir():
            rep.add(d, "missing folder")
        else:
            for p in sorted(d.iterdir()):
                if not (p.suffix == ".png" and p.stem.isdigit() and len(p.stem) == INDEX_DIGITS):
                    rep.add(p, f"unexpected file (expected {'N' * INDEX_DIGITS}.png)", fatal=False)
    imgs, masks = set(frame_indices(img_dir)), set(frame_indices(mask_dir))
    for i in sorted(imgs - masks):
        rep.add(img_dir / f"{i:06d}.png", "image without mask")
    for i in sorted(masks - imgs):
        rep.add(mask_dir / f"{i:06d}.png", "mask without image")
    idx = sorted(imgs | masks)
    if idx:
        expected = set(range(idx[-1] + 1))
        gaps = sorted(expected - set(idx))
        if gaps:
            rep.add(cdir, f"gap in frame indices: missing {gaps[:10]}{' ...' if len(gaps) > 10 else ''}"
                    " (indices must be consecutive from 000000)")
    n = len(imgs & masks)
    stats["frames"][cdir.name] = n
    if n < 3:
        rep.add(cdir, f"only {n} frame(s): the three-frame (MF) window needs >= 3",
                fatal=n_frames >= 3 or n == 0)
    for i in sorted(imgs & masks):
        ip, mp = img_dir / f"{i:06d}.png", mask_dir / f"{i:06d}.png"
        img = _read_png(ip, cv2.IMREAD_UNCHANGED)
        if img is None:
            rep.add(ip, "unreadable or truncated image")
        elif img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
            rep.add(ip, f"expected an 8-bit 3-channel colour image, got shape {img.shape} {img.dtype}")
        m = _read_png(mp, cv2.IMREAD_UNCHANGED)
        if m is None:
            rep.add(mp, "unreadable or truncated mask")
            continue
        if m.ndim == 3:
            rep.add(mp, f"mask has {m.shape[2]} channels; expected a single-channel PNG", fatal=False)
            m = m[..., 0]
        values = set(np.unique(m).tolist())
        if not (values <= {0, 255} or values <= {0, 1}):
            bad = sorted(values - {0, 1, 255})[:5]
            rep.add(mp, f"mask is not binary: values {bad} (expected 0/255, or 0/1)")
        if img is not None and img.shape[:2] != m.shape[:2]:
            rep.add(mp, f"size {m.shape[1]}x{m.shape[0]} differs from its image "
                        f"{img.shape[1]}x{img.shape[0]} (WxH)")
        if img is not None:
            stats["sizes"][f"{img.shape[1]}x{img.shape[0]}"] += 1
        stats["areas"].append(float((m > 0).mean()))


def check_dataset(root: str | Path, n_frames: int = 3) -> CheckReport:
    """Check the dataset at ``root``; ``n_frames`` = 1 makes short cases a warning, not an error."""
    root = Path(root)
    rep = CheckReport(str(root))
    stats = {"sources": Counter(), "frames": {}, "sizes": Counter(), "areas": []}
    try:
        meta = read_json(root / DATASET_JSON, "dataset.json")
    except DatasetError as e:
        rep.add(root / DATASET_JSON, str(e).split(": ", 1)[-1])
        return rep
    ids = meta.get("cases")
    if not isinstance(ids, list) or not all(isinstance(c, str) for c in ids):
        rep.add(root / DATASET_JSON, "key 'cases' must be a list of case folder names")
        return rep
    if not ids:
        rep.add(root / DATASET_JSON, "empty dataset: no cases")
    if len(set(ids)) != len(ids):
        rep.add(root / DATASET_JSON, "duplicate case names in 'cases'")
    for cid in ids:
        cdir = root / cid
        if not cdir.is_dir():
            rep.add(cdir, "case listed in dataset.json but its folder is missing")
            continue
        _check_case(rep, cdir, n_frames, stats)
    listed = set(ids)
    for p in sorted(root.iterdir()):
        if p.is_dir() and not p.name.startswith(".") and p.name not in listed and (p / CASE_JSON).exists():
            rep.add(p, "case folder not listed in dataset.json", fatal=False)
    for t in meta.get("test_cases", []) or []:
        if t not in listed:
            rep.add(root / DATASET_JSON, f"test case {t!r} is not one of the cases")
    total = sum(stats["frames"].values())
    if ids and total == 0:
        rep.add(root, "empty dataset: no frames")
    areas = np.asarray(stats["areas"]) if stats["areas"] else np.zeros(1)
    rep.summary = {
        "name": meta.get("name"),
        "cases": len(ids),
        "frames": total,
        "frames_per_case": stats["frames"],
        "image_sizes": dict(stats["sizes"]),
        "lumen_area_fraction": {"mean": float(areas.mean()), "min": float(areas.min()),
                                "max": float(areas.max()), "empty_masks": int((areas == 0).sum()),
                                # frames with no lumen in view (e.g. wall close-ups), 0..1
                                "empty_fraction": float((areas == 0).mean()) if total else 0.0},
        "sources": dict(stats["sources"]),
        "test_cases": meta.get("test_cases"),
    }
    return rep


def format_report(rep: CheckReport) -> str:
    """Human-readable summary and problem list."""
    s = rep.summary
    lines = [f"dataset {rep.root}"]
    if s:
        fpc = s["frames_per_case"]
        lines += [
            f"  cases: {s['cases']}   frames: {s['frames']}   sources: {s['sources']}",
            "  frames per case: " + ", ".join(f"{k}={v}" for k, v in fpc.items()),
            f"  image sizes (WxH: frames): {s['image_sizes']}",
            "  lumen area (fraction of image): mean {mean:.3f} min {min:.3f} max {max:.3f}, "
            "empty masks {empty_masks} ({pct:.1f}% of frames: no lumen in view)".format(
                **s["lumen_area_fraction"], pct=100 * s["lumen_area_fraction"]["empty_fraction"]),
        ]
        if s.get("test_cases"):
            lines.append(f"  marked test cases: {s['test_cases']}")
    n_err = sum(p.fatal for p in rep.problems)
    lines += [str(p) for p in rep.problems]
    lines.append("OK" if rep.ok else f"INVALID: {n_err} error(s)")
    return "\n".join(lines)
