"""Dice loss (soft) and BCE + Dice, sharing the Dice definition of lumenseg.metrics.

Per image, on sigmoid probabilities p and target t in {0, 1}:
    TP = sum(p t), FP = sum(p (1 - t)), FN = sum((1 - p) t)
    DSC = (2 TP + s) / (2 TP + FP + FN + s),   L = 1 - DSC,   averaged over the batch.
``s`` (``loss.smooth``, default 1.0) keeps the gradient finite; with s = 0 an image whose target
and prediction are both empty counts as DSC = 1 (loss 0), the same empty-mask rule as the metric.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

LOSSES = ("dice", "bce_dice")


def soft_dice(prob: torch.Tensor, target: torch.Tensor, smooth: float = 1.0) -> torch.Tensor:
    """Soft DSC per image for [N, ...] probabilities and targets -> tensor [N]."""
    p = prob.reshape(prob.shape[0], -1).float()
    t = target.reshape(target.shape[0], -1).float()
    tp = (p * t).sum(1)
    denom = p.sum(1) + t.sum(1)  # = 2TP + FP + FN
    dsc = (2 * tp + smooth) / (denom + smooth).clamp_min(1e-12)
    return torch.where(denom + smooth > 0, dsc, torch.ones_like(dsc))


class DiceLoss(nn.Module):
    """1 - soft DSC of sigmoid(logits), per image then averaged."""

    def __init__(self, smooth: float = 1.0) -> None:
        super().__init__()
        if smooth < 0:
            raise ValueError(f"loss.smooth must be >= 0, got {smooth}")
        self.smooth = float(smooth)

    def forward(self, logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        return 1.0 - soft_dice(torch.sigmoid(logits.float()), target, self.smooth).mean()


class BCEDiceLoss(nn.Module):
    """bce_weight * BCE(logits) + (1 - bce_weight) * DiceLoss."""

    def __init__(self, smooth: float = 1.0, bce_weight: float = 0.5) -> None:
        super().__init__()
        if not 0.0 <= bce_weight <= 1.0:
            raise ValueError(f"loss.bce_weight must be in [0, 1], got {bce_weight}")
        self.dice = DiceLoss(smooth)
        self.w = float(bce_weight)

    def forward(self, logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        bce = F.binary_cross_entropy_with_logits(logits.float(), target.float())
        return self.w * bce + (1.0 - self.w) * self.dice(logits, target)


def build_loss(name: str = "dice", smooth: float = 1.0, bce_weight: float = 0.5) -> nn.Module:
    """Loss from config: ``name`` is "dice" or "bce_dice"."""
    if name == "dice":
        return DiceLoss(smooth)
    if name == "bce_dice":
        return BCEDiceLoss(smooth, bce_weight)
    raise ValueError(f"loss.name must be one of {LOSSES}, got {name!r}")
