"""Hard segmentation metrics per image, with the Dice definition of lumenseg.losses.

``pred`` is a binary mask or probabilities (thresholded at ``threshold`` = 0.5); ``target`` is
{0, 1}. DSC = 2TP / (2TP + FP + FN); empty target and empty prediction: DSC = 1; empty target
with any predicted pixel: DSC = 0. IoU follows the same rule. Precision with no predicted pixel
is 1 if the target is empty else 0; recall with an empty target is 1 if the prediction is empty
else 0.

Shapes: a 4-D input [N, 1, H, W] gives one value per image (array/tensor [N]); anything else is
one image and gives a float. numpy in -> numpy out, torch in -> torch out.
"""

from __future__ import annotations

import numpy as np
import torch

Array = np.ndarray | torch.Tensor


def _counts(pred: Array, target: Array, threshold: float):
    if tuple(pred.shape) != tuple(target.shape):
        raise ValueError(f"pred shape {tuple(pred.shape)} != target shape {tuple(target.shape)}")
    batched = pred.ndim == 4
    if isinstance(pred, torch.Tensor) or isinstance(target, torch.Tensor):
        p = torch.as_tensor(pred).float() >= threshold
        t = torch.as_tensor(target).float() >= 0.5
        p = p.reshape(p.shape[0], -1) if batched else p.reshape(1, -1)
        t = t.reshape(t.shape[0], -1) if batched else t.reshape(1, -1)
        tp = (p & t).sum(1).double()
        fp = (p & ~t).sum(1).double()
        fn = (~p & t).sum(1).double()
    else:
        p = np.asarray(pred, dtype=np.float64) >= threshold
        t = np.asarray(target, dtype=np.float64) >= 0.5
        p = p.reshape(p.shape[0], -1) if batched else p.reshape(1, -1)
        t = t.reshape(t.shape[0], -1) if batched else t.reshape(1, -1)
        tp = (p & t).sum(1).astype(np.float64)
        fp = (p & ~t).sum(1).astype(np.float64)
        fn = (~p & t).sum(1).astype(np.float64)
    return tp, fp, fn, batched


def _ratio(num, den, empty_value):
    if isinstance(num, torch.Tensor):
        return torch.where(den > 0, num / den.clamp_min(1), empty_value)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > 0, num / np.maximum(den, 1), empty_value)


def _out(v, batched: bool):
    return v if batched else float(v[0])


def dice_score(pred: Array, target: Array, threshold: float = 0.5):
    """Hard DSC per image (see module docstring for shapes and the empty-mask rule)."""
    tp, fp, fn, b = _counts(pred, target, threshold)
    return _out(_ratio(2 * tp, 2 * tp + fp + fn, (fp + fn == 0) * 1.0), b)


def iou_score(pred: Array, target: Array, threshold: float = 0.5):
    """Hard IoU = TP / (TP + FP + FN) per image, 1 when both masks are empty."""
    tp, fp, fn, b = _counts(pred, target, threshold)
    return _out(_ratio(tp, tp + fp + fn, (fp + fn == 0) * 1.0), b)


def segmentation_scores(pred: Array, target: Array, threshold: float = 0.5) -> dict:
    """dict(dsc, iou, precision, recall), each per image as in :func:`dice_score`."""
    tp, fp, fn, b = _counts(pred, target, threshold)
    both_empty = (tp + fp + fn == 0) * 1.0
    return {
        "dsc": _out(_ratio(2 * tp, 2 * tp + fp + fn, both_empty), b),
        "iou": _out(_ratio(tp, tp + fp + fn, both_empty), b),
        "precision": _out(_ratio(tp, tp + fp, (tp + fn == 0) * 1.0), b),
        "recall": _out(_ratio(tp, tp + fn, (tp + fp == 0) * 1.0), b),
    }
