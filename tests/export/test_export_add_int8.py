"""lumenseg.export.add_int8 (INT8 added to a published folder), the QDQ bypass of the NNCF file,
and the shipped reference folder's INT8 entry."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
from onnx import TensorProto, helper

from deploy.manifest import sha256_file
from lumenseg.export.add_int8 import main as add_int8_main
from lumenseg.export.model_card import runtimes_line, update_card_runtimes
from lumenseg.export.runtimes import bypass_quantizers

REFERENCE = Path(__file__).resolve().parents[2] / "models" / "reference"


def _qdq_graph() -> onnx.ModelProto:
    """x -> Add(x, x) -> Q/DQ -> Relu -> Q/DQ -> Mul(., 3): one quantiser after the Add, one not."""
    s, z = helper.make_tensor("s", TensorProto.FLOAT, [], [0.1]), helper.make_tensor(
        "z", TensorProto.UINT8, [], [128])
    s2 = helper.make_tensor("s2", TensorProto.FLOAT, [], [0.25])  # the Add's coarser step
    three = helper.make_tensor("three", TensorProto.FLOAT, [], [3.0])
    nodes = [helper.make_node("Add", ["x", "x"], ["a"], name="add"),
             helper.make_node("QuantizeLinear", ["a", "s2", "z"], ["aq"], name="q_add"),
             helper.make_node("DequantizeLinear", ["aq", "s2", "z"], ["ad"], name="dq_add"),
             helper.make_node("Relu", ["ad"], ["r"], name="relu"),
             helper.make_node("QuantizeLinear", ["r", "s", "z"], ["rq"], name="q_relu"),
             helper.make_node("DequantizeLinear", ["rq", "s", "z"], ["rd"], name="dq_relu"),
             helper.make_node("Mul", ["rd", "three"], ["y"], name="mul")]
    g = helper.make_graph(nodes, "g", [helper.make_tensor_value_info("x", TensorProto.FLOAT, [4])],
                          [helper.make_tensor_value_info("y", TensorProto.FLOAT, [4])],
                          [s, s2, z, three])
    return helper.make_model(g, opset_imports=[helper.make_opsetid("", 13)])


def _run(m: onnx.ModelProto, x: np.ndarray) -> np.ndarray:
    s = ort.InferenceSession(m.SerializeToString(), providers=["CPUExecutionProvider"])
    return s.run(None, {"x": x})[0]


def test_bypass_quantizers_keeps_the_add_output_fp32_only():
    m = _qdq_graph()
    x = np.array([0.013, -0.3, 0.77, 1.3], np.float32)
    before = _run(m, x)
    assert bypass_quantizers(m, ("Add",)) == 2  # the Q and DQ after the Add
    onnx.checker.check_model(m)
    ops = [n.name for n in m.graph.node]
    assert "q_add" not in ops and "dq_add" not in ops and "q_relu" in ops
    r = np.maximum(2 * x, 0)  # Relu of the exact sum, then the remaining 0.1-step quantiser
    want = (np.clip(np.round(r / np.float32(0.1)) + 128, 0, 255) - 128) * np.float32(0.1) * 3
    np.testing.assert_allclose(_run(m, x), want, rtol=1e-6)
    assert not np.allclose(before, _run(m, x))  # 2.6 was 2.5 through the Add's quantiser


def test_runtimes_line_and_card_update(tmp_path):
    checks = {"onnxruntime/fp32": {"passed": True}, "openvino/int8": {"passed": False}}
    assert runtimes_line({"checks": checks}) == (
        "- Runtimes checked against PyTorch at export and shipped: onnxruntime/fp32; failed the "
        "export's parity rule: openvino/int8.")
    (tmp_path / "MODEL_CARD.md").write_text(
        "# card\n- Files: `model.onnx`, `manifest.json` (sha256), x.\n"
        "- Runtimes checked against PyTorch at export and shipped: OLDLIST.\n## Data\n")
    checks["openvino/int8"] = {"passed": True, "ran": True, "mask_agreement": 0.9992,
                               "frames": 16}
    (tmp_path / "manifest.json").write_text(json.dumps(
        {"checks": checks, "int8_recipe": {"bias_correction": False, "calibration_windows": 8}}))
    (tmp_path / "int8_nncf").mkdir()
    update_card_runtimes(tmp_path)
    update_card_runtimes(tmp_path)  # idempotent: one INT8 line
    text = (tmp_path / "MODEL_CARD.md").read_text()
    assert "shipped: onnxruntime/fp32, openvino/int8." in text and "OLDLIST" not in text
    assert text.count("- INT8 (added") == 1 and "99.920 % on 16 windows, passed" in text
    assert "`int8_nncf/` (the INT8 file)" in text and text.endswith("## Data\n")


def test_add_int8_refuses_bad_input_before_writing(tmp_path, capsys):
    folder = tmp_path / "m"
    folder.mkdir()
    shutil.copy(REFERENCE / "manifest.json", folder / "manifest.json")
    (folder / "model.onnx").write_bytes(b"not the published file")
    before = (folder / "manifest.json").read_bytes()
    ds = tmp_path / "ds"
    assert add_int8_main([str(folder), "--calib", str(ds), "--data", str(ds)]) == 2
    assert "the same dataset as --calib" in capsys.readouterr().err
    assert add_int8_main([str(folder), "--calib", str(ds), "--data", str(tmp_path / "o")]) == 2
    assert "sha256 differs" in capsys.readouterr().err
    assert (folder / "manifest.json").read_bytes() == before
    assert sorted(p.name for p in folder.iterdir()) == ["manifest.json", "model.onnx"]


def test_reference_folder_ships_its_int8_file_as_checked():
    m = json.loads((REFERENCE / "manifest.json").read_text())
    assert sha256_file(REFERENCE / "model.onnx") == m["sha256"]  # FP32 file unchanged
    for k in ("onnxruntime/int8", "openvino/int8"):
        c = m["checks"][k]
        assert c["model"] == "int8_nncf/model.onnx"
        assert sha256_file(REFERENCE / c["model"]) == c["sha256"]
        assert c["passed"] == (c["mask_agreement"] >= 0.999 and c["dsc_change"] >= -0.02)
    assert m["int8_recipe"]["bias_correction"] is False


def test_quantize_conv_inputs_requantises_the_conv_input_after_a_concat(tmp_path):
    from lumenseg.export.runtimes import quantize_conv_inputs

    w = helper.make_tensor("w", TensorProto.FLOAT, [1, 2, 1, 1], [0.5, -0.25])
    nodes = [helper.make_node("Concat", ["x", "x"], ["c"], axis=1, name="cat"),
             helper.make_node("Conv", ["c", "w"], ["y"], name="conv")]
    g = helper.make_graph(nodes, "g",
                          [helper.make_tensor_value_info("x", TensorProto.FLOAT, ["n", 1, 2, 2])],
                          [helper.make_tensor_value_info("y", TensorProto.FLOAT, ["n", 1, 2, 2])],
                          [w])
    m = helper.make_model(g, opset_imports=[helper.make_opsetid("", 13)])
    onnx.save(m, tmp_path / "fp32.onnx")
    calib = np.linspace(-1.0, 2.0, 16, dtype=np.float32).reshape(4, 1, 2, 2)
    q = onnx.load(tmp_path / "fp32.onnx")
    assert quantize_conv_inputs(q, tmp_path / "fp32.onnx", calib, "x", ("Relu",)) == 0
    assert quantize_conv_inputs(q, tmp_path / "fp32.onnx", calib, "x", ("Concat",)) == 1
    onnx.checker.check_model(q)
    assert [n.op_type for n in q.graph.node] == ["Concat", "QuantizeLinear",
                                                 "DequantizeLinear", "Conv"]
    x = np.array([[[[0.1, -0.7], [1.33, 2.0]]]], np.float32)
    sq = ort.InferenceSession(q.SerializeToString(), providers=["CPUExecutionProvider"])
    sf = ort.InferenceSession(m.SerializeToString(), providers=["CPUExecutionProvider"])
    got, want = sq.run(None, {"x": x})[0], sf.run(None, {"x": x})[0]
    step = 3.0 / 255  # the calibration range [-1, 2] in 255 steps
    assert np.abs(got - want).max() <= 0.25 * step + 1e-6 and not np.array_equal(got, want)
