"""Independent training jobs of the ablation (CV folds, the SF and MF retraining) side by side.

On a CPU machine a run with ``threads=1`` keeps one core busy, and two threads in one process
were no faster than one on the 2-core development machine (docs/training.md); two such runs in
two processes use both cores. ``ablate.parallel``: ``auto`` runs ``cores // threads`` jobs at once
(at most 2 per batch of SF + MF, and 1 on CUDA, under torchrun or without ``threads``), an integer
N runs N at once, 1 one after another. Each job is the same function with the same config as
when run alone, in a fresh (spawned) process, so results do not depend on the setting.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence

from omegaconf import DictConfig, OmegaConf

from deploy.plumbing.workers import available_cores, run_spawned


def _cuda_wanted(device: str) -> bool:
    if device.startswith("cuda"):
        return True
    if device != "auto":
        return False
    import torch

    return bool(torch.cuda.is_available())


def parallel_workers(cfg: DictConfig) -> int:
    """How many training jobs to run at once (``ablate.parallel``; see the module docstring)."""
    raw = cfg.ablate.get("parallel", "auto")
    if raw != "auto":
        if isinstance(raw, bool) or not isinstance(raw, int) or raw < 1:
            raise ValueError(f"ablate.parallel={raw!r}: expected auto or an integer >= 1")
        return int(raw)
    threads = cfg.get("threads")
    if not threads or "WORLD_SIZE" in os.environ or _cuda_wanted(str(cfg.device)):
        return 1
    return max(1, available_cores() // int(threads))


def _call(fn: Callable[[DictConfig], dict], container: dict) -> dict:
    return fn(OmegaConf.create(container))


def run_jobs(fn: Callable[[DictConfig], dict], cfgs: Sequence[DictConfig], workers: int) -> list[dict]:
    """``[fn(c) for c in cfgs]``, up to ``workers`` at once in spawned processes (the configs
    resolved to plain containers); results in order. ``fn`` must be importable."""
    if min(int(workers), len(cfgs)) <= 1:
        return [fn(c) for c in cfgs]
    return run_spawned(_call, [(fn, OmegaConf.to_container(c, resolve=True)) for c in cfgs], workers)
