"""Limits on what an import may decode: image and mask sizes checked from headers first.

Every image or mask the importers and the dataset check read has its size (h, w) px read from
its header (``deploy.imagesize``) and compared with the pixel limit before OpenCV allocates it;
an RLE's or a labelme file's declared size is checked the same way before it is decoded.
The limit is ``DEFAULT_MAX_PIXELS`` (50 MP: 24x a 1920x1080 endoscope frame) unless a caller
sets another with ``with pixel_limit(n):`` (``lumenseg-data --max-pixels``).
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from pathlib import Path

import cv2
import numpy as np

from deploy.imagesize import EXTENSION_FORMATS, ImageHeader, read_header
from deploy.sources import read_image
from lumenseg.data.format import DatasetError

DEFAULT_MAX_PIXELS = 50_000_000  # px per image (h * w)
JSON_MAX_BYTES = 256 << 20  # an annotation or record JSON larger than this is refused (bytes)
_MAX_PIXELS: ContextVar[int] = ContextVar("max_pixels", default=DEFAULT_MAX_PIXELS)


@contextmanager
def pixel_limit(n: int | None) -> Iterator[int]:
    """Use ``n`` px as the pixel limit inside the block (None: the default)."""
    n = DEFAULT_MAX_PIXELS if n is None else int(n)
    if n < 1:
        raise DatasetError(f"--max-pixels {n}: expected a positive number of pixels")
    token = _MAX_PIXELS.set(n)
    try:
        yield n
    finally:
        _MAX_PIXELS.reset(token)


def max_pixels() -> int:
    """The pixel limit in force (px per image)."""
    return _MAX_PIXELS.get()


def check_size(h: object, w: object, where: str) -> tuple[int, int]:
    """(h, w) as ints when both are positive integers whose product is within the limit."""
    if isinstance(h, bool) or isinstance(w, bool) or not isinstance(h, (int, np.integer)) \
            or not isinstance(w, (int, np.integer)):
        raise DatasetError(f"{where}: size {h!r}x{w!r} must be two integers (height x width px)")
    h, w = int(h), int(w)
    if h < 1 or w < 1:
        raise DatasetError(f"{where}: size {h}x{w} px must be positive")
    if h * w > max_pixels():
        raise DatasetError(f"{where}: {h}x{w} px = {h * w / 1e6:.1f} MP exceeds the pixel limit "
                           f"of {max_pixels() / 1e6:g} MP (--max-pixels); refused before decoding")
    return h, w


def checked_header(src: str | os.PathLike | bytes, where: str) -> ImageHeader:
    """The header of an image file or of encoded bytes, its size within the limit; DatasetError
    when it is not a PNG/JPEG/BMP/TIFF or the header is truncated."""
    try:
        hdr = read_header(src)
    except OSError as e:
        raise DatasetError(f"{where}: unreadable ({e.strerror or e})") from None
    if hdr is None:
        raise DatasetError(f"{where}: not a PNG, JPEG, BMP or TIFF image (or its header is "
                           "truncated)")
    check_size(hdr.height, hdr.width, where)
    return hdr


def format_mismatch(path: Path, hdr: ImageHeader) -> str | None:
    """Why ``path``'s extension does not fit the format its header shows, or None."""
    want = EXTENSION_FORMATS.get(path.suffix.lower())
    if want is not None and want != hdr.format:
        return f"a {hdr.format.upper()} file named {path.suffix!r} (expected {want.upper()})"
    return None


def imread(path: str | os.PathLike, flags: int, what: str = "image") -> np.ndarray:
    """``cv2.imread(path, flags)`` after the header check; DatasetError naming the file."""
    checked_header(path, str(path))
    img = cv2.imread(str(path), flags)
    if img is None:
        raise DatasetError(f"{path}: unreadable or truncated {what}")
    return img


def read_checked_image(path: str | os.PathLike) -> np.ndarray:
    """``deploy.sources.read_image`` (BGR uint8 HxWx3; DatasetError) after the header check:
    for files from outside the dataset (the importers)."""
    checked_header(path, str(path))
    return read_image(path, DatasetError)


def imdecode(buf: bytes, flags: int, where: str) -> np.ndarray:
    """``cv2.imdecode`` of encoded bytes after the header check; DatasetError naming ``where``."""
    checked_header(buf, where)
    img = cv2.imdecode(np.frombuffer(buf, np.uint8), flags)
    if img is None:
        raise DatasetError(f"{where}: undecodable image data")
    return img


def load_json(path: Path, what: str) -> object:
    """Parse a JSON file, any failure (too large, malformed, nested too deep, not UTF-8) a
    DatasetError naming the file."""
    try:
        size = path.stat().st_size
        if size > JSON_MAX_BYTES:
            raise DatasetError(f"{path}: {size >> 20} MB, larger than the {JSON_MAX_BYTES >> 20} "
                               f"MB a {what} may have")
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise DatasetError(f"{path}: malformed {what} ({e})") from None
    except RecursionError:
        raise DatasetError(f"{path}: malformed {what} (nested too deeply)") from None
