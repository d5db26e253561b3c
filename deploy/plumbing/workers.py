"""Independent jobs side by side in spawned processes (one home for the ablation's training jobs
and the servo experiments' trial groups; torch-free so that ``servo`` may use it)."""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor


def available_cores() -> int:
    """CPU cores this process may run on (its affinity mask)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def run_spawned(fn: Callable, args: Sequence[tuple], workers: int) -> list:
    """``[fn(*a) for a in args]``, up to ``workers`` at once in spawned processes, results in
    order. ``fn`` must be importable (module level). The first failure is raised after the jobs
    already running have ended; the ones not started are cancelled."""
    workers = min(int(workers), len(args))
    if workers <= 1:
        return [fn(*a) for a in args]
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
        futures = [pool.submit(fn, *a) for a in args]
        try:
            return [f.result() for f in futures]
        except BaseException:
            for f in futures:
                f.cancel()
            raise
