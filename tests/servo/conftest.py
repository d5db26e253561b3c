"""Fixtures of the servo tests: a hand-built ONNX 'dark-lumen' segmenter in a model folder."""

import numpy as np
import pytest
from onnx import TensorProto, helper, numpy_helper


def dark_model(T=3, h=64, w=64, thr=0.12, k=60.0):
    """prob = sigmoid(k (thr - mean_c I(t))): the lumen is where the newest frame is dark."""
    inits = [numpy_helper.from_array(np.array(T - 1, dtype=np.int64), "t_last"),
             numpy_helper.from_array(np.array([1], dtype=np.int64), "ax1"),
             numpy_helper.from_array(np.array(thr, dtype=np.float32), "thr"),
             numpy_helper.from_array(np.array(k, dtype=np.float32), "k")]
    nodes = [helper.make_node("Gather", ["frames", "t_last"], ["last"], axis=1),
             helper.make_node("ReduceMean", ["last", "ax1"], ["grey"], keepdims=1),
             helper.make_node("Sub", ["thr", "grey"], ["d"]),
             helper.make_node("Mul", ["d", "k"], ["logit"]),
             helper.make_node("Sigmoid", ["logit"], ["prob"])]
    graph = helper.make_graph(
        nodes, "dark", [helper.make_tensor_value_info("frames", TensorProto.FLOAT, ["N", T, 3, h, w])],
        [helper.make_tensor_value_info("prob", TensorProto.FLOAT, ["N", 1, h, w])], initializer=inits)
    return helper.make_model(graph, opset_imports=[helper.make_opsetid("", 18)])


@pytest.fixture
def dark_model_dir(tmp_path):
    """An export folder (model.onnx + manifest.json) with the dark-lumen segmenter, 64x64, T=3."""
    from lumenseg.export.folder import build_manifest, write_model_folder

    m = build_manifest(T=3, height=64, width=64, model_kind="mf", opset=18, source_run="test")
    write_model_folder(dark_model(), tmp_path / "model", m)
    return tmp_path / "model"
