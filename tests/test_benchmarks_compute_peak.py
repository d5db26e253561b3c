"""benchmarks/compute_peak.py: cpuinfo parsing, the peak per ISA, the clock from the FMA loop."""

import math
import shutil

import pytest

from benchmarks.compute_peak import (
    FMA_CHAINS,
    FMA_KERNEL,
    clock_from_flops,
    clock_from_fma_loop,
    cpu_peak,
    fma_loop_seconds,
    fp32_fma_lanes,
    parse_cpuinfo,
    peak_gmac_s,
    threads_peak,
)

CPUINFO = """processor\t: 0
model name\t: AMD EPYC
cpu MHz\t\t: 2400.000
flags\t\t: fpu sse avx avx2 fma
processor\t: 1
model name\t: AMD EPYC
cpu MHz\t\t: 2500.000
flags\t\t: fpu sse avx avx2 fma
"""


def test_parse_cpuinfo_means_the_nominal_clock_and_reads_the_flags():
    info = parse_cpuinfo(CPUINFO)
    assert info["cpu"] == "AMD EPYC"
    assert info["clock_ghz"] == pytest.approx(2.45)
    assert {"avx2", "fma"} <= info["flags"] and "avx512f" not in info["flags"]


def test_no_mhz_line_gives_nan_clock():
    assert math.isnan(parse_cpuinfo("flags\t: fma\n")["clock_ghz"])


def test_lanes_and_peak_per_isa():
    assert fp32_fma_lanes({"avx2", "fma"}) == 16
    assert fp32_fma_lanes({"avx512f", "fma"}) == 32
    assert fp32_fma_lanes({"avx"}) == 8
    avx2 = peak_gmac_s(2, 16, 3.0, {"avx2", "fma"})
    assert avx2 == {"fp32": 96.0, "bf16": None, "int8": 192.0}   # INT8 x2 without VNNI
    vnni = peak_gmac_s(2, 32, 3.0, {"avx512f", "avx512_vnni", "avx512_bf16"})
    assert vnni == {"fp32": 192.0, "bf16": 384.0, "int8": 768.0}


def test_clock_from_the_loop_and_from_flops():
    # 1e6 steps x 12 chains at 2 FMAs per cycle in 2 ms: 6e6 cycles / 2e-3 s = 3 GHz
    assert clock_from_fma_loop(2e-3, 1_000_000, chains=12) == pytest.approx(3.0)
    assert clock_from_flops(96.0, 16) == pytest.approx(3.0)   # 96 GFLOP/s = 48 GMAC/s / 16 lanes


def test_threads_peak_uses_the_one_core_clock_for_one_thread():
    peak = {"cores": 2, "peak_gmac_s": {"fp32": 100.0, "bf16": None},
            "peak_gmac_s_1core": {"fp32": 52.0, "bf16": None}}
    assert threads_peak(peak, "fp32", 1) == 52.0
    assert threads_peak(peak, "fp32", 2) == 100.0
    assert threads_peak(peak, "fp32", 4) == 100.0     # more threads than cores: the cores' peak
    assert threads_peak(peak, "bf16", 2) is None
    old = {"cores": 2, "peak_gmac_s": {"fp32": 80.0}}  # a JSON written before the measured clock
    assert threads_peak(old, "fp32", 1) == 40.0


def test_nominal_peak_without_measuring():
    pk = cpu_peak(measure=False)
    assert pk["clock_method"].startswith("nominal")
    assert pk["clock_ghz"] == pk["clock_ghz_nominal"] or math.isnan(pk["clock_ghz"])


def test_kernel_has_one_fma_per_chain_in_its_loop():
    loop = FMA_KERNEL.split("for (long i")[1].split("}")[0]
    assert loop.count("_mm256_fmadd_ps") == FMA_CHAINS


@pytest.mark.skipif(shutil.which("cc") is None and shutil.which("gcc") is None,
                    reason="no C compiler")
def test_fma_loop_compiles_and_scales_with_its_steps():
    t = fma_loop_seconds(iters=20_000, repeats=3)
    assert t is not None and 0.0 < t < 1.0
    assert clock_from_fma_loop(t, 20_000) > 0.05      # GHz: it did run the FMAs
