"""Adam and its learning-rate schedule (``cfg.optim``): ReduceLROnPlateau on the val DSC, or a
cosine decay per epoch (``optim.schedule=cosine``, ours)."""

from __future__ import annotations

import math

import torch
from omegaconf import DictConfig
from torch import nn


def build_optimiser(cfg: DictConfig, model: nn.Module, lr0: float, max_epochs: int):
    """(optimizer, scheduler, scaler) of ``cfg.optim`` for a run of ``max_epochs``."""
    o = cfg.optim
    if o.name != "adam":
        raise ValueError(f"optim.name: only 'adam' is supported, got {o.name!r}")
    optimizer = torch.optim.Adam(model.parameters(), lr=lr0, betas=tuple(o.betas),
                                 eps=float(o.eps), weight_decay=float(o.weight_decay))
    schedule = str(o.get("schedule", "plateau"))
    if schedule == "plateau":
        scheduler = torch.optim.lr_scheduler.ReduceLROnPlateau(
            optimizer, mode="max", factor=float(o.plateau.factor), patience=int(o.plateau.patience),
            min_lr=float(o.plateau.min_lr))
    elif schedule == "cosine":
        factor = cosine_factor(max_epochs, lr0, float(o.cosine.min_lr),
                               int(o.cosine.warmup_epochs))
        scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, factor)
    else:
        raise ValueError(f"optim.schedule: expected plateau or cosine, got {schedule!r}")
    scaler = torch.amp.GradScaler("cuda", enabled=False)  # bf16 autocast needs no loss scaling
    return optimizer, scheduler, scaler


def cosine_factor(max_epochs: int, lr0: float, min_lr: float, warmup_epochs: int = 0):
    """f(epoch) with lr = lr0 * f: linear warm-up from lr0 / 10 over ``warmup_epochs``, then a
    cosine from lr0 at that epoch to ``min_lr`` at the last epoch (``max_epochs - 1``)."""
    floor = min(1.0, min_lr / lr0) if lr0 > 0 else 0.0
    span = max(1, max_epochs - 1 - warmup_epochs)

    def factor(epoch: int) -> float:
        if epoch < warmup_epochs:
            return 0.1 + 0.9 * epoch / warmup_epochs
        t = min(1.0, (epoch - warmup_epochs) / span)
        return floor + (1.0 - floor) * 0.5 * (1.0 + math.cos(math.pi * t))

    return factor


def step_scheduler(scheduler, val_dsc: float) -> None:
    """Plateau steps on the val DSC, the cosine on the epoch count."""
    if isinstance(scheduler, torch.optim.lr_scheduler.ReduceLROnPlateau):
        scheduler.step(val_dsc)
    else:
        scheduler.step()
