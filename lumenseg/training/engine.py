"""One training epoch and one validation pass (the loop in lumenseg.training.loop calls these)."""

from __future__ import annotations

import math
import time
from collections.abc import Iterable

import torch
from torch import nn
from tqdm import tqdm

from lumenseg.metrics import dice_score

from .distributed import DistInfo, all_reduce_sum
from .precision import autocast, input_channels_last


class NonFiniteLossError(RuntimeError):
    """The training loss became NaN or inf; the run stopped and kept its last good checkpoint."""


def _to(batch: dict, device: torch.device, channels_last: bool) -> tuple[torch.Tensor, torch.Tensor]:
    # channels_last is applied to the model's 2-D conv weights (the 5-D window has no such
    # layout); cuDNN/oneDNN then run the 2-D convolutions in NHWC.
    x = input_channels_last(batch["frames"].to(device, non_blocking=True), channels_last)
    y = batch["mask"].to(device, non_blocking=True)
    return x, y


def train_one_epoch(
    model: nn.Module,
    loader: Iterable,
    loss_fn: nn.Module,
    optimizer: torch.optim.Optimizer,
    device: torch.device,
    info: DistInfo,
    *,
    epoch: int,
    max_epochs: int,
    amp: bool = False,
    channels_last: bool = False,
    grad_clip: float = 0.0,
    limit_batches: int | None = None,
    progress: bool = True,
) -> dict:
    """Train one epoch; returns dict(loss (mean over images, all ranks), images, seconds)."""
    model.train()
    t0 = time.perf_counter()
    loss_sum, n_img = 0.0, 0
    bar = tqdm(loader, desc=f"epoch {epoch + 1}/{max_epochs}", leave=False, dynamic_ncols=True,
               disable=not (progress and info.is_main), total=_len(loader, limit_batches))
    for b, batch in enumerate(bar):
        if limit_batches is not None and b >= limit_batches:
            break
        x, y = _to(batch, device, channels_last)
        with autocast(device, amp):
            logits = model(x)
        loss = loss_fn(logits.float(), y)
        bad = torch.tensor([0.0 if math.isfinite(loss.item()) else 1.0], device=device)
        if all_reduce_sum(bad, info).item() > 0:
            raise NonFiniteLossError(
                f"epoch {epoch + 1}, batch {b + 1}: the training loss is {loss.item()} "
                f"(NaN/inf); stopped"
            )
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if grad_clip and grad_clip > 0:
            nn.utils.clip_grad_norm_(model.parameters(), grad_clip)
        optimizer.step()
        loss_sum += loss.item() * x.shape[0]
        n_img += x.shape[0]
        if b % 5 == 0 or b + 1 == bar.total:
            dt = max(time.perf_counter() - t0, 1e-9)
            bar.set_postfix(loss=f"{loss_sum / max(n_img, 1):.4f}", img_s=f"{n_img / dt:.1f}")
    bar.close()
    tot = all_reduce_sum(torch.tensor([loss_sum, float(n_img)], dtype=torch.float64,
                                      device=device), info)
    secs = time.perf_counter() - t0
    return {"loss": float(tot[0] / max(tot[1], 1)), "images": int(tot[1]), "seconds": secs}


@torch.no_grad()
def evaluate(
    model: nn.Module,
    loader: Iterable,
    loss_fn: nn.Module,
    device: torch.device,
    info: DistInfo,
    threshold: float = 0.5,
    amp: bool = False,
    channels_last: bool = False,
) -> dict:
    """Validation: dict(loss, dsc (mean hard DSC per image), images), reduced over ranks."""
    model.eval()
    acc = torch.zeros(3, dtype=torch.float64, device=device)
    for batch in loader:
        x, y = _to(batch, device, channels_last)
        with autocast(device, amp):
            logits = model(x)
        logits = logits.float()
        acc[0] += loss_fn(logits, y).item() * x.shape[0]
        acc[1] += dice_score(torch.sigmoid(logits), y, threshold).sum().item()
        acc[2] += x.shape[0]
    all_reduce_sum(acc, info)
    n = max(float(acc[2]), 1.0)
    return {"loss": float(acc[0]) / n, "dsc": float(acc[1]) / n, "images": int(acc[2])}


def _len(loader: Iterable, limit: int | None) -> int | None:
    try:
        n = len(loader)  # type: ignore[arg-type]
    except TypeError:
        return limit
    return min(n, limit) if limit is not None else n
