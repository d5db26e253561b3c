"""Validate a dataset folder without modifying it; list every problem with its file."""

from __future__ import annotations

import hashlib
import json
import os
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from PIL import Image

from deploy.plumbing.fileio import write_json_atomic
from deploy.plumbing.safepath import is_inside
from lumenseg.data.case_fov import case_fov_mask
from lumenseg.data.format import (
    CASE_JSON,
    DATASET_JSON,
    IMAGE_DIR,
    INDEX_DIGITS,
    MASK_DIR,
    DatasetError,
    check_meta,
    frame_indices,
    read_json,
)
from lumenseg.data.limits import checked_header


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


def _read_png(rep: CheckReport, path: Path, flags: int, what: str) -> np.ndarray | None:
    """Fully decode a frame's PNG (its header first: a PNG within the pixel limit; then PIL
    verifies truncation, OpenCV gives the array), or None with the problem added to ``rep``."""
    try:
        hdr = checked_header(path, str(path))
    except DatasetError as e:
        rep.add(path, str(e).split(": ", 1)[-1])
        return None
    if hdr.format != "png":
        rep.add(path, f"a {hdr.format.upper()} file named .png: re-encode it as PNG (the format "
                      "stores lossless PNG frames)")
        return None
    try:
        with Image.open(path) as im:
            im.load()
    except Exception:  # any decoding failure is reported the same way
        rep.add(path, f"unreadable or truncated {what}")
        return None
    img = cv2.imread(str(path), flags)
    if img is None:
        rep.add(path, f"unreadable or truncated {what}")
    return img


def _check_case(rep: CheckReport, cdir: Path, n_frames: int, stats: dict) -> None:
    meta: dict = {}
    try:
        meta = read_json(cdir / CASE_JSON, "case.json")
        stats["sources"][str(meta.get("source", "unknown"))] += 1
    except DatasetError as e:
        rep.add(cdir / CASE_JSON, str(e).split(": ", 1)[-1])
    fovs: dict[tuple[int, int], np.ndarray | None] = {}

    def fov_at(shape: tuple[int, int]) -> np.ndarray | None:
        if shape not in fovs:
            try:
                fovs[shape] = case_fov_mask(meta, shape)
            except (ValueError, TypeError, KeyError) as e:
                rep.add(cdir / CASE_JSON, f"bad field-of-view record 'fov' ({e})")
                meta.pop("fov", None)
                fovs[shape] = case_fov_mask(meta, shape)
        return fovs[shape]
    img_dir, mask_dir = cdir / IMAGE_DIR, cdir / MASK_DIR
    outside: set[Path] = set()  # symlinks out of the case: reported, never read
    for d in (img_dir, mask_dir):
        if not d.is_dir():
            rep.add(d, "missing folder")
        else:
            for p in sorted(d.iterdir()):
                if not is_inside(p, cdir):
                    rep.add(p, f"symbolic link to {p.resolve()}, outside the case folder: "
                               "refused (copy the file in)")
                    outside.add(p)
                    continue
                named = p.stem.isdigit() and len(p.stem) == INDEX_DIGITS
                if named and p.suffix.lower() == ".png" and p.suffix != ".png":
                    rep.add(p, f"extension {p.suffix!r} must be lower-case: rename it to "
                               f"{p.stem}.png")
                elif not (p.suffix == ".png" and named):
                    rep.add(p, f"unexpected file (expected {'N' * INDEX_DIGITS}.png)", fatal=False)
    imgs = {i for i in frame_indices(img_dir) if (img_dir / f"{i:06d}.png").is_file()}
    masks = {i for i in frame_indices(mask_dir) if (mask_dir / f"{i:06d}.png").is_file()}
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
    if n == 1 and meta.get("still") is True:  # a labelled still: the MF window repeats it
        stats["stills"] += 1
    elif n < 3:
        rep.add(cdir, f"only {n} frame(s): the three-frame (MF) window needs >= 3 (a single "
                "still imported by lumenseg-data is marked \"still\": true in case.json)",
                fatal=n_frames >= 3 or n == 0)
    for i in sorted(imgs & masks):
        ip, mp = img_dir / f"{i:06d}.png", mask_dir / f"{i:06d}.png"
        if ip in outside or mp in outside:
            continue
        img = _read_png(rep, ip, cv2.IMREAD_UNCHANGED, "image")
        if img is not None and (img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8):
            rep.add(ip, f"expected an 8-bit 3-channel colour image, got shape {img.shape} {img.dtype}")
        m = _read_png(rep, mp, cv2.IMREAD_UNCHANGED, "mask")
        if m is None:
            continue
        if m.ndim == 3:
            c = m[..., :3]
            if np.any(c != c[..., :1]):  # e.g. the lumen painted red: it would read as empty
                rep.add(mp, f"mask has {m.shape[2]} channels with non-grey pixels (a colour "
                            "drawing?); expected a single-channel 0/255 PNG")
                continue
            rep.add(mp, f"mask has {m.shape[2]} grey channels; expected a single-channel PNG",
                    fatal=False)
            m = m[..., 0]
        if m.dtype != np.uint8:
            rep.add(mp, f"mask is {m.dtype}; expected an 8-bit single-channel 0/255 PNG")
            continue
        values = set(np.unique(m).tolist())
        if not (values <= {0, 255} or values <= {0, 1}):
            bad = sorted(values - {0, 1, 255})[:5] or sorted(values)
            rep.add(mp, f"mask is not binary: values {bad} (expected 0/255, or 0/1, not both)")
        if img is not None and img.shape[:2] != m.shape[:2]:
            rep.add(mp, f"size {m.shape[1]}x{m.shape[0]} differs from its image "
                        f"{img.shape[1]}x{img.shape[0]} (WxH)")
        fov = fov_at(m.shape[:2])
        if fov is not None and np.any((m > 0) & (fov == 0)):
            rep.add(mp, f"{int(((m > 0) & (fov == 0)).sum())} lumen pixel(s) outside the field "
                        "of view recorded in case.json (training reads them as wall)", fatal=False)
        if img is not None:
            stats["sizes"][f"{img.shape[1]}x{img.shape[0]}"] += 1
        stats["areas"].append(float((m > 0).mean()))


def check_dataset(root: str | Path, n_frames: int = 3) -> CheckReport:
    """Check the dataset at ``root``; ``n_frames`` = 1 makes short cases a warning, not an error."""
    root = Path(root)
    rep = CheckReport(str(root))
    stats = {"sources": Counter(), "frames": {}, "sizes": Counter(), "areas": [], "stills": 0}
    try:
        meta = read_json(root / DATASET_JSON, "dataset.json")
    except DatasetError as e:
        rep.add(root / DATASET_JSON, str(e).split(": ", 1)[-1])
        return rep
    try:
        check_meta(meta, root / DATASET_JSON)
    except DatasetError as e:
        rep.add(root / DATASET_JSON, str(e).split(": ", 1)[-1])
        return rep
    ids = meta["cases"]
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
    for t in meta.get("test_cases") or []:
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
        "stills": stats["stills"],  # one-frame cases marked "still" (MF window: the frame x 3)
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
            *([f"  stills: {s['stills']} single labelled frames (the three-frame window repeats "
               "each, a camera at rest)"] if s.get("stills") else []),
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


_PASSED: dict[tuple[str, int], str] = {}   # (root, n_frames) -> fingerprint, this process


def dataset_fingerprint(root: str | Path) -> str:
    """sha256 of every file's relative path, size and mtime under ``root`` (hidden ones skipped)."""
    root = Path(root)
    h = hashlib.sha256()
    for dirpath, dirnames, filenames in os.walk(root):
        dirnames[:] = sorted(d for d in dirnames if not d.startswith("."))
        for f in sorted(filenames):
            if f.startswith("."):
                continue
            p = Path(dirpath) / f
            st = p.stat()
            h.update(f"{p.relative_to(root)}\0{st.st_size}\0{st.st_mtime_ns}\n".encode())
    return h.hexdigest()


def require_valid(root: str | Path, n_frames: int = 3, cache_dir: str | Path | None = None,
                  what: str = "data.root") -> None:
    """Raise DatasetError (one line: the first errors and how to see all) unless ``root`` passes
    :func:`check_dataset`. A pass is remembered by the dataset's fingerprint (file list, sizes,
    mtimes) in this process and in ``cache_dir``, so an unchanged dataset is not checked again."""
    root = Path(root)
    if not root.is_dir():
        raise DatasetError(f"{what}={root}: dataset folder does not exist")
    key = (str(root.resolve()), int(n_frames))
    fp = dataset_fingerprint(root)
    cache = None
    if cache_dir is not None:
        cache = Path(cache_dir) / (hashlib.sha256(repr(key).encode()).hexdigest()[:16] + ".json")
    if _PASSED.get(key) == fp:
        return
    if cache is not None and cache.is_file():
        try:
            if json.loads(cache.read_text()).get("fingerprint") == fp:
                _PASSED[key] = fp
                return
        except (OSError, ValueError):
            pass
    rep = check_dataset(root, n_frames)
    if not rep.ok:
        errs = [p for p in rep.problems if p.fatal]
        first = "; ".join(f"{p.path}: {p.message}" for p in errs[:3])
        more = f" (and {len(errs) - 3} more)" if len(errs) > 3 else ""
        raise DatasetError(f"{what}={root} fails the dataset check with {len(errs)} error(s): "
                           f"{first}{more}; run `lumenseg-data check {root}` for the full list")
    _PASSED[key] = fp
    if cache is not None:
        try:
            write_json_atomic(cache, {"root": key[0], "n_frames": key[1], "fingerprint": fp})
        except OSError:
            pass  # the cache is an optimisation only
