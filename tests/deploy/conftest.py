"""A tiny hand-built ONNX 'segmenter' for the deploy tests: prob = sigmoid(k * (R(t) - 0.5)),
i.e. the lumen is wherever the newest frame is red (R > 0.5 in RGB, BGR[..., 2] in the camera)."""

from __future__ import annotations

import numpy as np
import onnx
import pytest

from tests.helpers.models import toy_onnx


def red_model(T: int = 3, h: int = 64, w: int = 64, k: float = 40.0) -> onnx.ModelProto:
    """[N, T, 3, H, W] -> [N, 1, H, W] probability that the newest frame's R channel > 0.5."""
    return toy_onnx(T, h, w, channel="red", threshold=0.5, k=k)


def make_red_folder(folder, T: int = 3, h: int = 64, w: int = 64, k: float = 40.0) -> dict:
    return toy_onnx(T, h, w, channel="red", threshold=0.5, k=k, folder=folder)


def red_disk_frame(w: int, h: int, cx: int, cy: int, r: int) -> np.ndarray:
    """A BGR frame, dark grey, with a red disk of radius r px at (cx, cy) px."""
    import cv2

    img = np.full((h, w, 3), 40, dtype=np.uint8)
    cv2.circle(img, (cx, cy), r, (0, 0, 255), thickness=-1)
    return img


@pytest.fixture
def red_folder(tmp_path):
    """A model folder with the red model, T=3, 64x64."""
    make_red_folder(tmp_path / "red")
    return tmp_path / "red"


@pytest.fixture
def make_red():
    return make_red_folder


@pytest.fixture
def disk_frame():
    return red_disk_frame
