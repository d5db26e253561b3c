"""Importers into the standard format: a video + per-frame masks, a flat image/label pair, CVC.

Each importer adds cases to ``out`` (creating or extending its ``dataset.json``). Frames of one case
must be consecutive video frames, so a run of annotated frames with a gap becomes several cases
(``<case>_part<k>``).
"""

from __future__ import annotations

import re
from collections import defaultdict
from collections.abc import Iterable
from pathlib import Path

import cv2
import numpy as np

from lumenseg.data.format import (
    DATASET_JSON,
    DatasetError,
    read_image,
    read_json,
    write_case,
    write_dataset_json,
)

IMAGE_EXTS = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff"}
_TRAILING_INT = re.compile(r"(\d+)$")
_BASE_INDEX = re.compile(r"^(?P<base>.*?)[_\-]?(?P<idx>\d{4})$")


def consecutive_runs(indices: Iterable[int]) -> list[list[int]]:
    """Split sorted integers into runs of consecutive values."""
    runs: list[list[int]] = []
    for i in sorted(indices):
        if runs and i == runs[-1][-1] + 1:
            runs[-1].append(i)
        else:
            runs.append([i])
    return runs


def _images_by_index(folder: Path, pattern: re.Pattern = _TRAILING_INT) -> dict[int, Path]:
    if not folder.is_dir():
        raise DatasetError(f"{folder}: folder does not exist")
    out: dict[int, Path] = {}
    for p in sorted(folder.iterdir()):
        m = pattern.search(p.stem)
        if p.suffix.lower() in IMAGE_EXTS and m:
            idx = int(m.group(1))
            if idx in out:
                raise DatasetError(f"{p}: frame index {idx} also used by {out[idx].name}")
            out[idx] = p
    if not out:
        raise DatasetError(f"{folder}: no image files with a frame number in their name")
    return out


def _read_mask_any(path: Path) -> np.ndarray:
    """A user's mask (any format, possibly lossy): 0/1 kept, 0..255 thresholded at 127.

    Unlike ``format.read_mask`` (any non-zero = lumen, for our own strictly binary PNGs).
    """
    m = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if m is None:
        raise DatasetError(f"{path}: unreadable mask")
    return (m > 127).astype(np.uint8) if m.max() > 1 else m.astype(np.uint8)


def _register(out: Path, new_cases: list[str], name: str, source: str) -> None:
    path = out / DATASET_JSON
    meta = read_json(path, "dataset.json") if path.exists() else {"name": name, "source": source}
    cases = list(meta.get("cases", []))
    cases += [c for c in new_cases if c not in cases]
    extra = {k: v for k, v in meta.items() if k not in ("cases", "name", "format_version")}
    write_dataset_json(out, meta.get("name", name), cases, **extra)


def _write_runs(out: Path, case: str, runs: list[list[int]], load, meta: dict) -> list[str]:
    written = []
    for k, run in enumerate(runs):
        cid = case if len(runs) == 1 else f"{case}_part{k}"
        frames = (load(i)[0] for i in run)
        masks = (load(i)[1] for i in run)
        write_case(out, cid, frames, masks, {**meta, "source_frames": [run[0], run[-1]]})
        written.append(cid)
    return written


def import_video(video: str | Path, masks: str | Path, out: str | Path, case: str | None = None,
                 fps: float | None = None, subject: str | None = None) -> list[str]:
    """Import a video (mp4/avi) and a folder of per-frame masks named by frame number (0-based)."""
    video, masks, out = Path(video), Path(masks), Path(out)
    cap = cv2.VideoCapture(str(video))
    if not cap.isOpened():
        raise DatasetError(f"{video}: cannot open video")
    fps = fps or cap.get(cv2.CAP_PROP_FPS) or None
    mask_paths = _images_by_index(masks)
    frames: dict[int, np.ndarray] = {}
    i = 0
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        if i in mask_paths:
            frames[i] = frame
        i += 1
    cap.release()
    missing = sorted(set(mask_paths) - set(frames))
    if missing:
        raise DatasetError(f"{masks}: masks for frames {missing[:10]} but the video has {i} frames")
    case = case or video.stem
    meta = {"source": "video", "subject": subject or case, "hue": None, "fps": fps,
            "video": str(video)}
    written = _write_runs(out, case, consecutive_runs(frames),
                          lambda k: (frames[k], _read_mask_any(mask_paths[k])), meta)
    _register(out, written, out.name, "video")
    return written


def import_flat(src: str | Path, out: str | Path, image_dir: str = "image",
                label_dir: str = "label", fps: float | None = None) -> list[str]:
    """Import the authors' flat layout: ``image/<base><4-digit index>.*`` + ``label/`` same stems."""
    src, out = Path(src), Path(out)
    idir, ldir = src / image_dir, src / label_dir
    for d in (idir, ldir):
        if not d.is_dir():
            raise DatasetError(f"{d}: folder does not exist (expected {image_dir}/ and {label_dir}/)")
    labels = {p.stem: p for p in ldir.iterdir() if p.suffix.lower() in IMAGE_EXTS}
    groups: dict[str, dict[int, Path]] = defaultdict(dict)
    for p in sorted(idir.iterdir()):
        if p.suffix.lower() not in IMAGE_EXTS:
            continue
        m = _BASE_INDEX.match(p.stem)
        if not m:
            raise DatasetError(f"{p}: name must be <base><4-digit index>, e.g. patient1_0001.png")
        if p.stem not in labels:
            raise DatasetError(f"{p}: no label {ldir / p.stem}.* for this image")
        groups[m.group("base") or "case"][int(m.group("idx"))] = p
    if not groups:
        raise DatasetError(f"{idir}: no images")
    written: list[str] = []
    for base, paths in sorted(groups.items()):
        meta = {"source": "flat", "subject": base, "hue": None, "fps": fps}
        written += _write_runs(out, base, consecutive_runs(paths),
                               lambda k, paths=paths: (read_image(paths[k]),
                                                       _read_mask_any(labels[paths[k].stem])), meta)
    _register(out, written, out.name, "flat")
    return written


def import_cvc(src: str | Path, out: str | Path, case: str = "cvc") -> list[str]:
    """Import CVC-EndoSceneStill: ``bbdd/<n>.bmp`` images and ``gtlumen/<n>.bmp`` lumen masks.

    Still frames carry no video order; consecutive numbers are grouped into cases
    (``"consecutive_video_frames": false`` in case.json), so treat MF results on them with care.
    """
    src, out = Path(src), Path(out)
    imgs, gts = _images_by_index(src / "bbdd"), _images_by_index(src / "gtlumen")
    missing = sorted(set(imgs) - set(gts))
    if missing:
        raise DatasetError(f"{src / 'gtlumen'}: no lumen mask for images {missing[:10]}")
    meta = {"source": "cvc", "subject": case, "hue": None, "fps": None,
            "consecutive_video_frames": False}
    written = _write_runs(out, case, consecutive_runs(imgs),
                          lambda k: (read_image(imgs[k]), _read_mask_any(gts[k])), meta)
    _register(out, written, out.name, "cvc")
    return written
