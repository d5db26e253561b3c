"""Frame sources: a video file, a camera index, a folder of frames or a glob, read as one stream
of ``(index, name, frame)`` (BGR uint8, every frame the size of the first).

Used by ``python -m deploy`` and ``lumenseg-data frames``. Bad input is a ``SourceError`` (a
ValueError: exit 2) naming the file: no such source, a video or camera that cannot be opened or
has no frames, an unreadable image, a frame whose size differs from the first frame's. Folder
and glob sources are checked before the first frame is handed out (every image decoded once), so
a caller that writes nothing until its first frame writes nothing for a bad folder.
"""

from __future__ import annotations

import glob
import os
import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

IMAGE_EXTS = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")
_GLOB_CHARS = re.compile(r"[*?\[]")


class SourceError(ValueError):
    """A frame source that cannot be read; the message names the file."""


@dataclass(frozen=True)
class Frame:
    """One frame of a source: ``index`` (0-based position in the source: the video frame
    number, or the place of the file in name order), ``name`` (the file, or ``<video>#<index>``)
    and ``image`` (BGR uint8 HxWx3)."""

    index: int
    name: str
    image: np.ndarray


def _natural_key(p: Path) -> list:
    """File names in the order a person numbers them (frame2 before frame10)."""
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", p.name)]


def kind_of(source: str) -> str:
    """"camera" (a digit string), "glob", "folder" or "video"."""
    if source.isdigit():
        return "camera"
    if _GLOB_CHARS.search(source) and not Path(source).exists():
        return "glob"
    return "folder" if Path(source).is_dir() else "video"


def image_files(source: str) -> list[Path]:
    """The image files of a folder or a glob, in natural name order (SourceError if none)."""
    if kind_of(source) == "glob":
        files = [Path(p) for p in glob.glob(source) if Path(p).is_file()]
        where = f"glob {source!r}"
    else:
        files = [p for p in Path(source).iterdir() if p.is_file()]
        where = f"folder {source}"
    files = sorted((p for p in files if p.suffix.lower() in IMAGE_EXTS), key=_natural_key)
    if not files:
        raise SourceError(f"{where}: no image files ({', '.join(IMAGE_EXTS)})")
    return files


def read_image(path: str | os.PathLike, error: type[Exception] = SourceError) -> np.ndarray:
    """A colour image as BGR uint8 HxWx3 (OpenCV's order); ``error`` (SourceError; the dataset
    code passes its DatasetError) naming the file if it cannot be decoded. The one image reader
    of the project (lumenseg reads its frames with it too)."""
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise error(f"{path}: unreadable or truncated image")
    return img


def check_images(files: list[Path]) -> tuple[int, int]:
    """Decode every file once: each readable and of one size; that size (h, w) px."""
    first, size = None, None
    for p in files:
        hw = read_image(p).shape[:2]
        if size is None:
            first, size = p, hw
        elif hw != size:
            raise SourceError(f"{p}: {hw[1]}x{hw[0]} px, but {first.name} (the first frame) is "
                              f"{size[1]}x{size[0]}: a frame folder holds frames of one size")
    return size


def open_video(source: str) -> cv2.VideoCapture:
    """A video file path or a camera index ("0", "1", ...), opened."""
    if kind_of(source) == "video" and not Path(source).exists():
        raise SourceError(f"cannot open video file {source!r}: no such file, folder or camera "
                          "index")
    cap = cv2.VideoCapture(int(source)) if source.isdigit() else cv2.VideoCapture(source)
    if not cap.isOpened():
        what = "camera index" if source.isdigit() else "video file"
        raise SourceError(f"cannot open {what} {source!r}")
    return cap


def fps_of(source: str, default: float = 10.0) -> float:
    """The source's frame rate (frames/s): the video's, else ``default``."""
    if kind_of(source) not in ("video", "camera"):
        return default
    cap = open_video(source)
    try:
        fps = cap.get(cv2.CAP_PROP_FPS)
    finally:
        cap.release()
    return float(fps) if fps and np.isfinite(fps) and fps > 0 else default


def iter_frames(source: str, every: int = 1, max_frames: int | None = None) -> Iterator[Frame]:
    """Every ``every``-th frame of ``source`` (at most ``max_frames`` of them), in order.

    A video or camera that yields no frame, and a folder/glob with an unreadable image or
    frames of different sizes, raise SourceError (a folder before its first frame is yielded)."""
    if every < 1:
        raise SourceError(f"every={every}: expected a frame step >= 1")
    kind = kind_of(source)
    n_out = 0
    if kind in ("folder", "glob"):
        files = image_files(source)
        check_images(files)
        for i, p in enumerate(files):
            if max_frames is not None and n_out >= max_frames:
                return
            if i % every == 0:
                n_out += 1
                yield Frame(i, str(p), read_image(p))
        return
    cap = open_video(source)
    i = 0
    size = None
    try:
        while max_frames is None or n_out < max_frames:
            ok, img = cap.read()
            if not ok:
                break
            if size is None:
                size = img.shape[:2]
            if i % every == 0:
                n_out += 1
                yield Frame(i, f"{Path(source).name}#{i}", img)
            i += 1
    finally:
        cap.release()
    if i == 0:
        what = f"camera {source}" if kind == "camera" else source
        raise SourceError(f"{what}: no frames could be read (an empty or unsupported video)")


def stem_of(source: str) -> str:
    """A short name for the source (file names of extracted frames, default output names)."""
    kind = kind_of(source)
    if kind == "camera":
        return f"camera{source}"
    if kind == "glob":
        parent = Path(source).parent
        return parent.name or "frames"
    p = Path(source)
    name = p.name if kind == "folder" else p.stem
    return re.sub(r"[^A-Za-z0-9_\-]", "_", name) or "frames"
