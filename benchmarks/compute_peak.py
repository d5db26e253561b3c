"""Work and peak of the detector's graph on this CPU: the Conv multiply-accumulates of an ONNX
graph (counted once from the file) and this CPU's peak MAC rate per precision, from its ISA
(/proc/cpuinfo's flags) and its clock measured with an FMA-bound kernel (the VM's nominal
``cpu MHz`` is not what its cores run at: they boost)."""

from __future__ import annotations

import os
import platform
import time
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


def parse_cpuinfo(text: str) -> dict:
    """Model name, nominal clock (GHz, the mean of the ``cpu MHz`` lines; NaN if none) and ISA
    flags of /proc/cpuinfo's text."""
    lines = text.splitlines()
    mhz = [float(ln.split(":")[1]) for ln in lines if ln.startswith("cpu MHz")]
    flags = next((set(ln.split(":")[1].split()) for ln in lines if ln.startswith("flags")), set())
    name = next((ln.split(":")[1].strip() for ln in lines if ln.startswith("model name")),
                platform.processor())
    return {"cpu": name, "clock_ghz": float(np.mean(mhz)) / 1000.0 if mhz else float("nan"),
            "flags": flags}


def fp32_fma_lanes(flags: set[str]) -> int:
    """FP32 FMA lanes per cycle per core: 2 FMA units x 16 lanes with AVX-512, x8 with AVX2 FMA
    (8 without FMA: one 256-bit multiply and one add unit, counted as one MAC per lane)."""
    return 32 if "avx512f" in flags else 16 if "fma" in flags else 8


def peak_gmac_s(cores: int, lanes: int, ghz: float, flags: set[str]) -> dict:
    """Peak GMAC/s of ``cores`` cores at ``ghz`` per precision: FP32 cores x lanes x clock; bf16
    x2 FP32 only with AVX512-BF16 / AMX (else None: OpenVINO runs no bf16 here); INT8 x4 with
    VNNI (AVX512-VNNI / AVX-VNNI / AMX), x2 without (AVX2 pmaddubsw + pmaddwd, saturating)."""
    fp32 = cores * lanes * ghz
    bf16 = 2 * fp32 if {"avx512_bf16", "amx_bf16"} & flags else None
    int8 = (4 if {"avx512_vnni", "avx_vnni", "amx_int8"} & flags else 2) * fp32
    return {"fp32": fp32, "bf16": bf16, "int8": int8}


def clock_from_flops(gflop_s: float, lanes: int) -> float:
    """The clock (GHz) at which one core retiring ``lanes`` FP32 FMAs (2 FLOP each) per cycle
    does ``gflop_s``: the effective clock of an FMA-bound kernel."""
    return gflop_s / (2.0 * lanes)


def sgemm_gflop_s(n: int = 512, repeats: int = 20) -> float:
    """Best FP32 rate (GFLOP/s, 2 n^3 per product) of numpy's ``a @ b`` (OpenBLAS sgemm, an
    FMA-bound kernel) on n x n float32 matrices, on ONE BLAS thread (threadpoolctl), over
    ``repeats`` products after one warm-up: the best, so other jobs' load lowers it little."""
    from threadpoolctl import threadpool_limits

    rng = np.random.default_rng(0)
    a, b = (rng.standard_normal((n, n), dtype=np.float32) for _ in range(2))
    best = float("inf")
    with threadpool_limits(limits=1, user_api="blas"):
        a @ b
        for _ in range(repeats):
            t0 = time.perf_counter()
            a @ b
            best = min(best, time.perf_counter() - t0)
    return 2.0 * n**3 / best / 1e9


#: Independent FMA chains of the clock kernel: more than FMA latency (4-5 cycles) x units (2),
#: so the loop is bound by FMA throughput, not by latency.
FMA_CHAINS = 12
FMA_KERNEL = "\n".join([
    "#include <immintrin.h>",
    "float fma_loop(long iters) {",
    "    const __m256 b = _mm256_set1_ps(0.999999f), c = _mm256_set1_ps(1e-7f);",
    *(f"    __m256 a{j} = _mm256_set1_ps({j + 1}.0f);" for j in range(FMA_CHAINS)),
    "    for (long i = 0; i < iters; ++i) {",   # the chains in registers, one FMA each per step
    *(f"        a{j} = _mm256_fmadd_ps(a{j}, b, c);" for j in range(FMA_CHAINS)),
    "    }",
    "    __m256 s = a0;",
    *(f"    s = _mm256_add_ps(s, a{j});" for j in range(1, FMA_CHAINS)),
    "    float out[8];",
    "    _mm256_storeu_ps(out, s);",
    "    return out[0];",
    "}", ""])


def clock_from_fma_loop(seconds: float, iters: int, chains: int = FMA_CHAINS,
                        fma_units: int = 2) -> float:
    """The clock (GHz) implied by ``iters`` x ``chains`` 256-bit FMAs in ``seconds`` on one
    core that issues ``fma_units`` of them per cycle."""
    return iters * chains / fma_units / seconds / 1e9


def fma_loop_seconds(iters: int = 1_000_000, repeats: int = 30, threads: int = 1) -> float | None:
    """Best time (s) of FMA_KERNEL (FMA_CHAINS independent AVX2 FMA chains, ``iters`` steps)
    compiled with the system's C compiler (cc -O2 -mavx2 -mfma) and called through ctypes
    (which releases the GIL) on ``threads`` threads at once (the cores' clock with that many
    busy; the slowest thread's time per round); None where there is no compiler."""
    import ctypes
    import shutil
    import subprocess
    import tempfile
    from concurrent.futures import ThreadPoolExecutor

    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        return None
    with tempfile.TemporaryDirectory(prefix="lumenseg-fma-") as tmp:
        src, lib = Path(tmp) / "fma.c", Path(tmp) / "fma.so"
        src.write_text(FMA_KERNEL)
        r = subprocess.run([cc, "-O2", "-mavx2", "-mfma", "-shared", "-fPIC", str(src), "-o",
                            str(lib)], capture_output=True)
        if r.returncode != 0:
            return None
        fn = ctypes.CDLL(str(lib)).fma_loop
        fn.argtypes, fn.restype = [ctypes.c_long], ctypes.c_float
        def timed(_=None) -> float:
            t0 = time.perf_counter()
            fn(iters)
            return time.perf_counter() - t0

        fn(iters // 10)
        with ThreadPoolExecutor(threads) as pool:
            best = min(max(pool.map(timed, range(threads))) for _ in range(repeats))
    return best


def cpu_peak(measure: bool = True) -> dict:
    """This CPU's peak multiply-accumulate rate (GMAC/s) per precision: ``peak_gmac_s`` every
    core at ``clock_ghz`` (all cores busy), ``peak_gmac_s_1core`` one core at ``clock_ghz_1core``
    (one busy: it may boost higher).

    The clock is measured (``clock_method``): the best time of a loop of independent AVX2 FMAs
    (``fma_loop_seconds``: FMA_CHAINS chains, throughput-bound, 2 FMA units per core) gives the
    cycles per second at which the cores really issue FMAs (``clock_from_fma_loop``), so
    ``peak_gmac_s`` is cores x lanes x that clock and "of peak" is true while the cores boost.
    Without a C compiler (or AVX2/FMA): one core's best numpy float32 matmul rate
    (``sgemm_gflop_s``) / (2 FLOP x lanes), a lower bound (sgemm reaches about 90 % of the FMA
    units). ``clock_ghz_nominal`` is /proc/cpuinfo's ``cpu MHz`` (the VM's nominal clock, which
    boosting cores exceed); ``measure=False`` uses it instead (tests, no timing). One thread is
    timed: the other cores are assumed to run at the same clock."""
    p = Path("/proc/cpuinfo")
    info = parse_cpuinfo(p.read_text() if p.is_file() else "")
    cores = os.cpu_count() or 1
    lanes = fp32_fma_lanes(info["flags"])
    out = {"cpu": info["cpu"], "cores": cores, "clock_ghz_nominal": info["clock_ghz"],
           "fp32_fma_per_cycle_per_core": lanes}
    fma_s = [fma_loop_seconds(threads=k) for k in (1, cores)] \
        if measure and "fma" in info["flags"] else None
    if fma_s is not None and None not in fma_s:
        ghz1, ghz = (clock_from_fma_loop(t, 1_000_000) for t in fma_s)
        method = (f"best of 30 runs of {FMA_CHAINS} independent AVX2 FMA chains x 1e6 steps "
                  "(cc -O2) at 2 FMA units per cycle, on 1 thread and on every core at once")
    elif measure:
        gf = sgemm_gflop_s()
        ghz1 = ghz = clock_from_flops(gf, lanes)
        out["sgemm_gflop_s_1thread"] = gf
        method = ("best numpy float32 512x512 matmul (OpenBLAS sgemm), 1 thread, of 20: "
                  "GFLOP/s / (2 x FP32 FMA lanes per cycle), a lower bound")
    else:
        ghz1 = ghz = info["clock_ghz"]
        method = "nominal (/proc/cpuinfo cpu MHz)"
    out.update(clock_ghz=ghz, clock_ghz_1core=ghz1, clock_method=method,
               peak_gmac_s=peak_gmac_s(cores, lanes, ghz, info["flags"]),
               peak_gmac_s_1core=peak_gmac_s(1, lanes, ghz1, info["flags"]),
               isa=sorted(f for f in info["flags"] if f.startswith(("avx", "amx", "fma"))))
    return out


def threads_peak(peak: dict, precision: str, threads: int) -> float | None:
    """Peak GMAC/s of ``threads`` cores of ``cpu_peak()``'s result: one core at its one-busy
    clock, more at the all-busy clock (a share of ``peak_gmac_s``); None: no such precision."""
    if threads <= 1 and "peak_gmac_s_1core" in peak:
        return peak["peak_gmac_s_1core"].get(precision)
    pk = peak["peak_gmac_s"].get(precision)
    return None if pk is None else pk * min(threads, peak["cores"]) / peak["cores"]
