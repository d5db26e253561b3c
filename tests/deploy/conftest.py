"""A tiny hand-built ONNX 'segmenter' for the deploy tests: prob = sigmoid(k * (R(t) - 0.5)),
i.e. the lumen is wherever the newest frame is red (R > 0.5 in RGB, BGR[..., 2] in the camera)."""

from __future__ import annotations

import numpy as np
import onnx
import pytest
from onnx import TensorProto, helper, numpy_helper

from lumenseg.export.folder import build_manifest, write_model_folder


def red_model(T: int = 3, h: int = 64, w: int = 64, k: float = 40.0) -> onnx.ModelProto:
    """[N, T, 3, H, W] -> [N, 1, H, W] probability that the newest frame's R channel > 0.5."""
    inits = [
        numpy_helper.from_array(np.array(T - 1, dtype=np.int64), "t_last"),
        numpy_helper.from_array(np.array([0], dtype=np.int64), "c0"),
        numpy_helper.from_array(np.array([1], dtype=np.int64), "c1"),
        numpy_helper.from_array(np.array([1], dtype=np.int64), "ax1"),
        numpy_helper.from_array(np.array(0.5, dtype=np.float32), "half"),
        numpy_helper.from_array(np.array(k, dtype=np.float32), "k"),
    ]
    nodes = [
        helper.make_node("Gather", ["frames", "t_last"], ["last"], axis=1),
        helper.make_node("Slice", ["last", "c0", "c1", "ax1"], ["red"]),
        helper.make_node("Sub", ["red", "half"], ["centred"]),
        helper.make_node("Mul", ["centred", "k"], ["logit"]),
        helper.make_node("Sigmoid", ["logit"], ["prob"]),
    ]
    graph = helper.make_graph(
        nodes, "red",
        [helper.make_tensor_value_info("frames", TensorProto.FLOAT, ["N", T, 3, h, w])],
        [helper.make_tensor_value_info("prob", TensorProto.FLOAT, ["N", 1, h, w])],
        initializer=inits,
    )
    return helper.make_model(graph, opset_imports=[helper.make_opsetid("", 18)])


def make_red_folder(folder, T: int = 3, h: int = 64, w: int = 64, k: float = 40.0) -> dict:
    m = build_manifest(T=T, height=h, width=w, model_kind="mf", opset=18, source_run="test")
    return write_model_folder(red_model(T, h, w, k), folder, m)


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
