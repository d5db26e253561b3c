"""Model folders for tests: ``toy_onnx`` (a hand-built ONNX 'segmenter' of a few nodes, in a
model folder if asked) and ``write_model_folder`` (a folder without a parity check)."""

from __future__ import annotations

import os
from pathlib import Path

import onnx

from deploy.manifest import MANIFEST_NAME, MODEL_NAME
from lumenseg.export.folder import save_onnx, write_manifest


def write_model_folder(model: onnx.ModelProto, folder: str | os.PathLike, manifest: dict) -> dict:
    """save_onnx + onnx.checker + write_manifest, for a model that needs no parity check."""
    folder = Path(folder)
    (folder / MANIFEST_NAME).unlink(missing_ok=True)
    save_onnx(model, folder / MODEL_NAME, manifest)
    onnx.checker.check_model(str(folder / MODEL_NAME), full_check=True)
    return write_manifest(folder, manifest)


def toy_onnx(T: int = 3, h: int = 64, w: int = 64, *, channel: str = "red",
             threshold: float = 0.5, k: float = 40.0, dark: bool = False, folder=None,
             model_kind: str = "mf", source_run: str = "test"):
    """A [N, T, 3, H, W] -> [N, 1, H, W] ONNX model: prob = sigmoid(k (x - threshold)), or
    sigmoid(k (threshold - x)) when ``dark``, where x is the newest frame's ``channel`` ("red":
    channel 0 of the RGB input; "grey": the channel mean). With ``folder``: written there as a
    model folder (model.onnx + manifest.json, opset 18) and the manifest is returned instead.
    Every model passes onnx.checker."""
    import numpy as np
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    inits = [numpy_helper.from_array(np.array(T - 1, dtype=np.int64), "t_last"),
             numpy_helper.from_array(np.array([1], dtype=np.int64), "c1"),
             numpy_helper.from_array(np.array(threshold, dtype=np.float32), "thr"),
             numpy_helper.from_array(np.array(k, dtype=np.float32), "k")]
    if channel == "red":
        inits.append(numpy_helper.from_array(np.array([0], dtype=np.int64), "c0"))
        pick = helper.make_node("Slice", ["last", "c0", "c1", "c1"], ["x"])
    elif channel == "grey":
        pick = helper.make_node("ReduceMean", ["last", "c1"], ["x"], keepdims=1)
    else:
        raise ValueError(f"toy_onnx: channel is red or grey, got {channel!r}")
    nodes = [helper.make_node("Gather", ["frames", "t_last"], ["last"], axis=1), pick,
             helper.make_node("Sub", ["thr", "x"] if dark else ["x", "thr"], ["d"]),
             helper.make_node("Mul", ["d", "k"], ["logit"]),
             helper.make_node("Sigmoid", ["logit"], ["prob"])]
    graph = helper.make_graph(
        nodes, "toy",
        [helper.make_tensor_value_info("frames", TensorProto.FLOAT, ["N", T, 3, h, w])],
        [helper.make_tensor_value_info("prob", TensorProto.FLOAT, ["N", 1, h, w])],
        initializer=inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 18)])
    onnx.checker.check_model(model)
    if folder is None:
        return model
    from lumenseg.export.folder import build_manifest

    m = build_manifest(T=T, height=h, width=w, model_kind=model_kind, opset=18,
                       source_run=source_run)
    return write_model_folder(model, Path(folder), m)
