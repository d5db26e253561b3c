"""deploy.imagesize reads the size OpenCV would decode, from the header alone (every format the
importers accept), and answers None for anything else."""

from __future__ import annotations

import struct

import cv2
import numpy as np
import pytest

from deploy.imagesize import read_header, sniff


@pytest.mark.parametrize("ext,fmt,params", [
    (".png", "png", []), (".jpg", "jpeg", []),
    (".jpg", "jpeg", [cv2.IMWRITE_JPEG_PROGRESSIVE, 1]), (".bmp", "bmp", []),
    (".tif", "tiff", []),
])
@pytest.mark.parametrize("h,w,c", [(37, 53, 3), (5, 300, 1)])
def test_header_size_is_what_opencv_decodes(tmp_path, ext, fmt, params, h, w, c):
    img = np.random.default_rng(0).integers(0, 255, (h, w, c)[:3 if c > 1 else 2], np.uint8)
    ok, buf = cv2.imencode(ext, img, params)
    assert ok
    data = buf.tobytes()
    hdr = read_header(data)
    assert (hdr.format, hdr.height, hdr.width) == (fmt, h, w)
    p = tmp_path / f"x{ext}"
    p.write_bytes(data)
    assert read_header(p) == hdr
    assert cv2.imread(str(p), cv2.IMREAD_UNCHANGED).shape[:2] == (hdr.height, hdr.width)


def test_jpeg_size_after_a_large_app_segment():
    ok, buf = cv2.imencode(".jpg", np.zeros((9, 11, 3), np.uint8))
    data = buf.tobytes()
    app1 = b"\xff\xe1" + struct.pack(">H", 2 + 60000) + b"E" * 60000  # an EXIF-sized segment
    hdr = read_header(data[:2] + app1 + data[2:])
    assert (hdr.height, hdr.width) == (9, 11)


@pytest.mark.parametrize("data", [b"", b"GIF89a....", b"\x89PNG\r\n\x1a\n\0\0", b"\xff\xd8\xff",
                                  b"BM" + b"\0" * 5, b"II*\x00\x08\x00\x00\x00"])
def test_unknown_or_truncated_is_none(data):
    assert read_header(data) is None


def test_sniff():
    assert sniff(b"\xff\xd8\xff\xe0") == "jpeg" and sniff(b"\x89PNG\r\n\x1a\n") == "png"
    assert sniff(b"RIFF....WEBP") is None
