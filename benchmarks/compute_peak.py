"""Work and peak of the detector's graph on this CPU: the Conv multiply-accumulates of an ONNX
graph (counted once from the file) and this CPU's peak MAC rate per precision (/proc/cpuinfo)."""

from __future__ import annotations

import os
import platform
from pathlib import Path

import numpy as np


def conv_macs(onnx_path: str | Path) -> int:
    """Multiply-accumulates of one forward (batch 1): every Conv's output elements x its
    weight's elements per output channel (the graph's other ops are a few % of the work)."""
    import onnx
    from onnx import shape_inference

    m = onnx.load(str(onnx_path))
    for d in m.graph.input[0].type.tensor_type.shape.dim[:1]:
        d.ClearField("dim_param")
        d.dim_value = 1
    m = shape_inference.infer_shapes(m)
    shapes = {v.name: [d.dim_value for d in v.type.tensor_type.shape.dim]
              for v in [*m.graph.value_info, *m.graph.output]}
    inits = {i.name: list(i.dims) for i in m.graph.initializer}
    total = 0
    for n in m.graph.node:
        if n.op_type == "Conv":
            out, w = shapes.get(n.output[0]), inits.get(n.input[1])
            if not out or not w or 0 in out:
                raise ValueError(f"{onnx_path}: no static shape for Conv {n.name!r}")
            total += int(np.prod(out)) * int(np.prod(w[1:]))
    return total


def cpu_peak() -> dict:
    """This CPU's peak multiply-accumulate rate (GMAC/s) per precision from /proc/cpuinfo: cores
    x the clock x FP32 FMA lanes per cycle (2 FMA units x 8 lanes with AVX2, x16 with AVX-512);
    bf16 x2 FP32 only with AVX512-BF16 / AMX (else none: OpenVINO runs no bf16 here); INT8 x4
    with VNNI (AVX512-VNNI / AVX-VNNI), x2 without (AVX2 pmaddubsw + pmaddwd, saturating)."""
    text = Path("/proc/cpuinfo").read_text() if Path("/proc/cpuinfo").is_file() else ""
    mhz = [float(line.split(":")[1]) for line in text.splitlines() if line.startswith("cpu MHz")]
    flags = next((set(line.split(":")[1].split()) for line in text.splitlines()
                  if line.startswith("flags")), set())
    name = next((line.split(":")[1].strip() for line in text.splitlines()
                 if line.startswith("model name")), platform.processor())
    ghz = (float(np.mean(mhz)) / 1000.0) if mhz else float("nan")
    cores = os.cpu_count() or 1
    lanes = 32 if "avx512f" in flags else 16 if "fma" in flags else 8
    fp32 = cores * lanes * ghz
    bf16 = 2 * fp32 if {"avx512_bf16", "amx_bf16"} & flags else None
    int8 = (4 if {"avx512_vnni", "avx_vnni", "amx_int8"} & flags else 2) * fp32
    return {"cpu": name, "cores": cores, "clock_ghz": ghz, "fp32_fma_per_cycle_per_core": lanes,
            "peak_gmac_s": {"fp32": fp32, "bf16": bf16, "int8": int8},
            "isa": sorted(f for f in flags if f.startswith(("avx", "amx", "fma")))}
