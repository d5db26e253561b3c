"""Helpers shared by every test package: ``compose`` (a config of configs/ with overrides) and
``toy_onnx`` (a hand-built ONNX 'segmenter' of a few nodes, in a model folder if asked).

Test modules import the plain functions (``from tests.conftest import compose, toy_onnx``; the
repository root is on ``sys.path``, see ``pythonpath`` in pyproject.toml); the fixtures of the
same names hand the same functions to tests that prefer fixtures.
"""

from __future__ import annotations

from pathlib import Path

import pytest


def compose(config: str, *overrides: str, return_hydra_config: bool = False):
    """``configs/<config>.yaml`` composed with ``overrides`` (Hydra's compose API)."""
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir

    from deploy.plumbing.config import CONFIG_DIR

    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        return hydra_compose(config, overrides=list(overrides),
                             return_hydra_config=return_hydra_config)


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
    from lumenseg.export.folder import build_manifest, write_model_folder

    m = build_manifest(T=T, height=h, width=w, model_kind=model_kind, opset=18,
                       source_run=source_run)
    return write_model_folder(model, Path(folder), m)


@pytest.fixture(name="compose")
def compose_fixture():
    """:func:`compose` as a fixture."""
    return compose


@pytest.fixture(name="toy_onnx")
def toy_onnx_fixture():
    """:func:`toy_onnx` as a fixture (the one toy-ONNX builder of the tests)."""
    return toy_onnx
