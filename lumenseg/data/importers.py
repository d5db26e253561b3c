"""Importers into the standard format: a video + per-frame masks, a flat image/label pair, CVC.

Each importer adds cases to ``out`` (creating or extending its ``dataset.json``). Frames of one case
must be consecutive video frames, so a run of annotated frames with a gap becomes several cases
(``<case>_part<k>``). Labels outside the field of view are cleared (``fov``: detected per video,
given as a camera-config spec, or None; see ``lumenseg.data.case_fov``) and the FOV is recorded
in each case.json.
"""

from __future__ import annotations

import itertools
import re
from collections import defaultdict
from collections.abc import Iterable
from pathlib import Path

import cv2
import numpy as np

from deploy.plumbing.safepath import is_inside
from lumenseg.data.case_fov import clear_outside, fov_of_frames, spread
from lumenseg.data.format import (
    DATASET_JSON,
    DatasetError,
    read_json,
    write_case,
    write_dataset_json,
)
from lumenseg.data.limits import check_size, checked_header, imread, read_checked_image
from lumenseg.data.staging import atomic_import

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
    for p in image_files(folder):
        m = pattern.search(p.stem)
        if m:
            idx = int(m.group(1))
            if idx in out:
                raise DatasetError(f"{p}: frame index {idx} also used by {out[idx].name}")
            out[idx] = p
    if not out:
        raise DatasetError(f"{folder}: no image files with a frame number in their name")
    return out


def image_files(folder: Path) -> list[Path]:
    """The image files (IMAGE_EXTS) of ``folder``, sorted. A symbolic link is followed when it
    stays inside the folder and refused (DatasetError naming it) when it points out of it."""
    out = []
    for p in sorted(folder.iterdir()):
        if p.suffix.lower() not in IMAGE_EXTS:
            continue
        if not is_inside(p, folder):
            raise DatasetError(f"{p}: symbolic link to {p.resolve()}, outside {folder}: refused "
                               "(copy the file into the folder)")
        out.append(p)
    return out


def _read_mask_any(path: Path) -> np.ndarray:
    """A user's mask (any format, possibly lossy): 0/1 kept, 0..255 thresholded at 127.

    Unlike ``format.read_mask`` (any non-zero = lumen, for our own strictly binary PNGs).
    """
    m = imread(path, cv2.IMREAD_GRAYSCALE, "mask")
    return (m > 127).astype(np.uint8) if m.max() > 1 else m.astype(np.uint8)


def _register(out: Path, new_cases: list[str], name: str, source: str) -> None:
    path = out / DATASET_JSON
    meta = read_json(path, "dataset.json") if path.exists() else {"name": name, "source": source}
    cases = list(meta.get("cases", []))
    cases += [c for c in new_cases if c not in cases]
    extra = {k: v for k, v in meta.items() if k not in ("cases", "name", "format_version")}
    write_dataset_json(out, meta.get("name", name), cases, **extra)


def _write_runs(out: Path, case: str, runs: list[list[int]], load, meta: dict,
                fov_mask: np.ndarray | None = None) -> list[str]:
    """One case per run; ``load(i) -> (frame, mask)``; labels cleared outside ``fov_mask``."""
    written = []
    for k, run in enumerate(runs):
        cid = case if len(runs) == 1 else f"{case}_part{k}"
        pairs = ((f, clear_outside([m], _fits(fov_mask, m, cid))[0])
                 for f, m in (load(i) for i in run))
        a, b = itertools.tee(pairs)  # consumed in lockstep by write_case: one frame in memory
        frames, masks = (f for f, _ in a), (m for _, m in b)
        write_case(out, cid, frames, masks, {**meta, "source_frames": [run[0], run[-1]]})
        written.append(cid)
    return written


def _fits(fov: np.ndarray | None, mask: np.ndarray, where: str) -> np.ndarray | None:
    if fov is not None and fov.shape != mask.shape[:2]:
        raise DatasetError(f"case {where!r}: a frame of {mask.shape[1]}x{mask.shape[0]} px in a "
                           f"video whose field of view is {fov.shape[1]}x{fov.shape[0]} px")
    return fov


@atomic_import
def import_video(video: str | Path, masks: str | Path, out: str | Path, case: str | None = None,
                 fps: float | None = None, subject: str | None = None,
                 fov: str | dict | None = "auto") -> list[str]:
    """Import a video (mp4/avi) and a folder of per-frame masks named by frame number (0-based);
    the FOV is detected from (up to 16 of) the annotated frames, spread over the video."""
    video, masks, out = Path(video), Path(masks), Path(out)
    cap = cv2.VideoCapture(str(video))
    if not cap.isOpened():
        raise DatasetError(f"{video}: cannot open video")
    fps = fps or cap.get(cv2.CAP_PROP_FPS) or None
    vh, vw = int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)), int(cap.get(cv2.CAP_PROP_FRAME_WIDTH))
    if vh > 0 and vw > 0:  # the container's frame size, before any frame is decoded
        check_size(vh, vw, str(video))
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
    fmask, frec = fov_of_frames([frames[k] for k in sorted(frames)], fov)
    meta = {"source": "video", "subject": subject or case, "hue": None, "fps": fps,
            "video": str(video), "fov": frec}
    written = _write_runs(out, case, consecutive_runs(frames),
                          lambda k: (frames[k], _read_mask_any(mask_paths[k])), meta, fmask)
    _register(out, written, out.name, "video")
    return written


@atomic_import
def import_flat(src: str | Path, out: str | Path, image_dir: str = "image",
                label_dir: str = "label", fps: float | None = None,
                fov: str | dict | None = "auto") -> list[str]:
    """Import the authors' flat layout: ``image/<base><4-digit index>.*`` + ``label/`` same stems
    (one video per base; its FOV detected from up to 16 of its images)."""
    src, out = Path(src), Path(out)
    idir, ldir = src / image_dir, src / label_dir
    for d in (idir, ldir):
        if not d.is_dir():
            raise DatasetError(f"{d}: folder does not exist (expected {image_dir}/ and {label_dir}/)")
    labels = {p.stem: p for p in image_files(ldir)}
    groups: dict[str, dict[int, Path]] = defaultdict(dict)
    for p in image_files(idir):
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
        fmask, frec = fov_of_frames([read_checked_image(p) for p in spread(
            [paths[k] for k in sorted(paths)])], fov)
        meta = {"source": "flat", "subject": base, "hue": None, "fps": fps, "fov": frec}
        written += _write_runs(out, base, consecutive_runs(paths),
                               lambda k, paths=paths: (read_checked_image(paths[k]),
                                                       _read_mask_any(labels[paths[k].stem])),
                               meta, fmask)
    _register(out, written, out.name, "flat")
    return written


@atomic_import
def import_cvc(src: str | Path, out: str | Path, case: str = "cvc",
               fov: str | dict | None = "auto") -> list[str]:
    """Import CVC-EndoSceneStill: ``bbdd/<n>.bmp`` images and ``gtlumen/<n>.bmp`` lumen masks.

    Still frames carry no video order; consecutive numbers are grouped into cases
    (``"consecutive_video_frames": false`` in case.json), so treat MF results on them with care.
    The stills come from one kind of scope: the FOV is detected over up to 16 images of each
    image size (the union of what they show, so a frame's own dark lumen is never cut out).
    """
    src, out = Path(src), Path(out)
    imgs, gts = _images_by_index(src / "bbdd"), _images_by_index(src / "gtlumen")
    missing = sorted(set(imgs) - set(gts))
    if missing:
        raise DatasetError(f"{src / 'gtlumen'}: no lumen mask for images {missing[:10]}")
    by_size: dict[tuple[int, int], list[int]] = defaultdict(list)
    for k in sorted(imgs):
        by_size[_image_size(imgs[k])].append(k)
    # runs of consecutive numbers within one image size (one FOV per size)
    runs = sorted((run, sz) for sz, ks in by_size.items() for run in consecutive_runs(ks))
    written: list[str] = []
    for sz, ks in by_size.items():
        fmask, frec = fov_of_frames([read_checked_image(imgs[k]) for k in spread(ks)], fov)
        meta = {"source": "cvc", "subject": case, "hue": None, "fps": None,
                "consecutive_video_frames": False, "fov": frec}
        for k, (run, rsz) in enumerate(runs):
            if rsz == sz:
                cid = case if len(runs) == 1 else f"{case}_part{k}"
                written += _write_runs(out, cid, [run], lambda i: (read_checked_image(imgs[i]),
                                                                   _read_mask_any(gts[i])),
                                       meta, fmask)
    written.sort(key=lambda c: [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", c)])
    _register(out, written, out.name, "cvc")
    return written


def _image_size(path: Path) -> tuple[int, int]:
    hdr = checked_header(path, str(path))
    return hdr.height, hdr.width
