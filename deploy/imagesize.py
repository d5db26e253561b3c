"""An image file's format and size (h, w) px read from its header, without decoding its pixels.

PNG (IHDR), JPEG (the first SOFn marker, walking the segments), BMP (BITMAPINFOHEADER or the
old core header) and TIFF (the first IFD's ImageWidth/ImageLength). The importers check a
size here against their pixel limit before OpenCV allocates it (a 109 KB PNG can declare
30000 x 30000 px = 2.7 GB decoded). Standard library only.
"""

from __future__ import annotations

import io
import os
import struct
from dataclasses import dataclass
from typing import BinaryIO

FORMATS = ("png", "jpeg", "bmp", "tiff")
# the formats each file extension may hold (a JPEG named .png is refused by the dataset check)
EXTENSION_FORMATS = {".png": "png", ".jpg": "jpeg", ".jpeg": "jpeg", ".bmp": "bmp",
                     ".tif": "tiff", ".tiff": "tiff"}
_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
_JPEG_SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}


@dataclass(frozen=True)
class ImageHeader:
    """What a header says: ``format`` (one of FORMATS), ``height`` and ``width`` px."""

    format: str
    height: int
    width: int

    @property
    def pixels(self) -> int:
        return self.height * self.width


def sniff(head: bytes) -> str | None:
    """The format of a file from its first bytes (>= 8), or None when none of FORMATS."""
    if head.startswith(_PNG_MAGIC):
        return "png"
    if head[:3] == b"\xff\xd8\xff":
        return "jpeg"
    if head[:2] == b"BM":
        return "bmp"
    if head[:4] in (b"II*\x00", b"MM\x00*"):
        return "tiff"
    return None


def _png(f: BinaryIO) -> tuple[int, int] | None:
    f.seek(8)
    chunk = f.read(8 + 8)
    if len(chunk) < 16 or chunk[4:8] != b"IHDR":
        return None
    w, h = struct.unpack(">II", chunk[8:16])
    return h, w


def _jpeg(f: BinaryIO) -> tuple[int, int] | None:
    f.seek(2)
    while True:
        b = f.read(1)
        while b == b"\xff":  # fill bytes before a marker
            b = f.read(1)
        if not b:
            return None
        marker = b[0]
        if marker in (0x01, *range(0xD0, 0xD8)):  # stand-alone markers carry no length
            continue
        if marker == 0xD9:  # end of image before any frame header
            return None
        raw = f.read(2)
        if len(raw) < 2:
            return None
        (length,) = struct.unpack(">H", raw)
        if length < 2:
            return None
        if marker in _JPEG_SOF:
            seg = f.read(5)
            if len(seg) < 5:
                return None
            h, w = struct.unpack(">HH", seg[1:5])
            return h, w
        f.seek(length - 2, os.SEEK_CUR)
        # the next byte must start a marker; anything else is not a JPEG we can size
        nxt = f.read(1)
        if nxt != b"\xff":
            return None
        f.seek(-1, os.SEEK_CUR)


def _bmp(f: BinaryIO) -> tuple[int, int] | None:
    f.seek(14)
    raw = f.read(12)
    if len(raw) < 12:
        return None
    (size,) = struct.unpack("<I", raw[:4])
    if size == 12:  # BITMAPCOREHEADER
        w, h = struct.unpack("<HH", raw[4:8])
    else:
        w, h = struct.unpack("<ii", raw[4:12])
    return abs(h), w  # a negative height is a top-down bitmap


def _tiff(f: BinaryIO) -> tuple[int, int] | None:
    f.seek(0)
    head = f.read(8)
    if len(head) < 8:
        return None
    e = "<" if head[:2] == b"II" else ">"
    (off,) = struct.unpack(e + "I", head[4:8])
    f.seek(off)
    raw = f.read(2)
    if len(raw) < 2:
        return None
    (n,) = struct.unpack(e + "H", raw)
    dims: dict[int, int] = {}
    for _ in range(min(n, 4096)):
        ent = f.read(12)
        if len(ent) < 12:
            return None
        tag, typ = struct.unpack(e + "HH", ent[:4])
        if tag in (256, 257):
            fmt = e + ("H" if typ == 3 else "I")
            dims[tag] = struct.unpack(fmt, ent[8:10] if typ == 3 else ent[8:12])[0]
    if 256 not in dims or 257 not in dims:
        return None
    return dims[257], dims[256]


_READERS = {"png": _png, "jpeg": _jpeg, "bmp": _bmp, "tiff": _tiff}


def read_header(src: str | os.PathLike | bytes) -> ImageHeader | None:
    """The format and size of an image file (a path) or of encoded bytes; None when the bytes
    are none of FORMATS or the header is truncated. Reads the header only (a few KB at most,
    seeking past JPEG segments)."""
    if isinstance(src, (bytes, bytearray, memoryview)):
        return _from(io.BytesIO(bytes(src)))
    with open(src, "rb") as f:
        return _from(f)


def _from(f: BinaryIO) -> ImageHeader | None:
    fmt = sniff(f.read(8))
    if fmt is None:
        return None
    try:
        hw = _READERS[fmt](f)
    except (struct.error, OSError, ValueError):
        return None
    if hw is None:
        return None
    return ImageHeader(fmt, int(hw[0]), int(hw[1]))
