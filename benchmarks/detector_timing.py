"""Timing helpers of the detector benchmarks (benchmarks/detector.py, detector_model.py,
detector_postprocess.py): a call's wall and thread CPU time, their statistics, one interleaved
round over several detectors, and a session that returns a fixed probability map (update()
without inference)."""

from __future__ import annotations

import time

import numpy as np


def stats(ts: list[tuple[float, float]]) -> dict:
    """Wall-time p50/p99/fps, and the p50 CPU time of the calling thread."""
    a = np.asarray([t[0] for t in ts]) * 1000.0
    c = np.asarray([t[1] for t in ts]) * 1000.0
    return {"p50_ms": float(np.percentile(a, 50)), "p99_ms": float(np.percentile(a, 99)),
            "fps": float(1000.0 / a.mean()), "thread_cpu_p50_ms": float(np.percentile(c, 50)),
            "n": len(a)}


def clock(fn) -> tuple[float, float]:
    c0, t0 = time.thread_time(), time.perf_counter()
    fn()
    return time.perf_counter() - t0, time.thread_time() - c0


def time_round(dets: dict, frames: list, x_np: np.ndarray, i: int, t_upd: dict, t_inf: dict) -> None:
    """One interleaved round: each detector's update() on frame i and its predict() on the same
    window, (wall, thread CPU) s each; kept from round 0 on (i < 0: warm-up)."""
    for k, d in dets.items():
        u = clock(lambda d=d: d.update(frames[i % len(frames)]))
        f = clock(lambda d=d: d.predict(x_np))
        if i >= 0:
            t_upd[k].append(u)
            t_inf[k].append(f)


class FixedSession:
    """Stands in for the runtime: returns the same probability map (copied) for every window."""

    def __init__(self, prob: np.ndarray) -> None:
        self.prob = prob

    def run(self, x: np.ndarray) -> np.ndarray:
        return self.prob.copy()
