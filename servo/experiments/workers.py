"""``experiments.workers``: the (detector, variant, path) groups of a servo experiment side by
side in spawned processes (deploy.plumbing.workers). Every trial resets its detector and runs on
simulated time, so the rows are the same as one after another (tested)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from deploy.plumbing.workers import available_cores, run_spawned


def experiment_workers(exp: dict, threads: int | None = None) -> int:
    """``experiments.workers``: ``auto`` = the cores this process may use // the detector's
    ``threads`` (1 when unset), else an integer >= 1."""
    raw = exp.get("workers", 1)
    if raw == "auto":
        return max(1, available_cores() // max(1, int(threads or 1)))
    if isinstance(raw, bool) or not isinstance(raw, int) or raw < 1:
        raise ValueError(f"experiments.workers={raw!r}: expected auto or an integer >= 1")
    return int(raw)


def run_groups_parallel(run_group: Callable[..., list[dict]], plain: dict, task: str,
                        groups: list[tuple], J: dict, seed: int, exp: dict, out: Path,
                        models: dict, workers: int) -> list[dict]:
    """The groups' trial rows, ``workers`` groups at once, in the groups' order;
    ``run_group(plain, task, det_kind, variant, path, n, J, seed, exp, out, models)`` (module
    level, importable) runs one group. Each group writes only its own telemetry files."""
    args = [(plain, task, d, v, p, n, J[p], seed, exp, str(out), models) for d, v, p, n in groups]
    return [row for rows in run_spawned(run_group, args, workers) for row in rows]
