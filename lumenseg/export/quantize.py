"""Reduced-precision variants of an exported FP32 model: INT8 static quantisation (calibrated on
dataset windows) and FP16 (onnxruntime's float16 converter), plus a small latency probe."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np
import onnx

from deploy.sessions import make_session


class _Windows:
    """onnxruntime.quantization CalibrationDataReader over [N, T, 3, H, W] windows, one a time."""

    def __init__(self, name: str, x: np.ndarray) -> None:
        self._it = iter([{name: x[i:i + 1]} for i in range(len(x))])

    def get_next(self) -> dict | None:
        return next(self._it, None)

    def rewind(self) -> None:  # not needed by MinMax calibration
        pass


def quantize_int8(fp32_path: str | Path, calib_x: np.ndarray, input_name: str) -> onnx.ModelProto:
    """Static QDQ INT8 model (per-channel int8 weights, uint8 activations, MinMax calibration)."""
    from onnxruntime.quantization import CalibrationMethod, QuantFormat, QuantType, quantize_static
    from onnxruntime.quantization.shape_inference import quant_pre_process

    if len(calib_x) == 0:
        raise ValueError("INT8 calibration needs at least one dataset window")
    with tempfile.TemporaryDirectory(prefix="lumenseg-int8-") as tmp:
        pre, q = Path(tmp) / "pre.onnx", Path(tmp) / "int8.onnx"
        quant_pre_process(str(fp32_path), str(pre), skip_symbolic_shape=True)
        quantize_static(str(pre), str(q), _Windows(input_name, calib_x),
                        quant_format=QuantFormat.QDQ, per_channel=True,
                        activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8,
                        calibrate_method=CalibrationMethod.MinMax)
        return onnx.load(str(q))


def convert_fp16(fp32_path: str | Path) -> onnx.ModelProto:
    """FP16 weights and activations, FP32 input/output kept (so deploy feeds it the same)."""
    from onnxruntime.transformers.float16 import convert_float_to_float16

    model = onnx.load(str(fp32_path))
    del model.graph.value_info[:]  # stale fp32 shape/type annotations confuse the converter
    model = convert_float_to_float16(model, keep_io_types=True)
    toposort(model.graph)
    return model


def toposort(graph: onnx.GraphProto) -> None:
    """Reorder ``graph.node`` topologically in place (the float16 converter appends its input
    casts at the end, which onnx.checker rejects)."""
    ready = {i.name for i in graph.input} | {t.name for t in graph.initializer} | {""}
    pending, ordered = list(graph.node), []
    while pending:
        rest = [n for n in pending if not all(i in ready for i in n.input)]
        done = [n for n in pending if all(i in ready for i in n.input)]
        if not done:
            raise ValueError(f"graph {graph.name!r} has a cycle or dangling inputs: "
                             f"{[n.name for n in rest[:5]]}")
        for n in done:
            ready.update(n.output)
        ordered += done
        pending = rest
    del graph.node[:]
    graph.node.extend(ordered)


def session_latency(onnx_path: str | Path, x1: np.ndarray, threads: int = 1,
                    repeats: int = 20) -> float:
    """Median wall time (s) of one session.run on a single window [1, T, 3, H, W]."""
    s = make_session(onnx_path, threads)
    name = s.get_inputs()[0].name
    for _ in range(3):
        s.run(None, {name: x1})
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        s.run(None, {name: x1})
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts))
