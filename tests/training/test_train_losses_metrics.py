"""Table-driven Dice loss / DSC tests with hand-computed values."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from lumenseg.losses import BCEDiceLoss, DiceLoss, build_loss, soft_dice
from lumenseg.metrics import dice_score, iou_score, segmentation_scores

Z = np.zeros((4, 4))
ONE = np.ones((4, 4))
TOP = np.zeros((4, 4))
TOP[:2] = 1  # 8 px
LEFT = np.zeros((4, 4))
LEFT[:, :2] = 1  # 8 px, overlap with TOP = 4 px

HARD = [  # pred, target, dsc, iou, precision, recall
    (Z, Z, 1.0, 1.0, 1.0, 1.0),           # empty / empty
    (ONE, Z, 0.0, 0.0, 0.0, 0.0),           # empty target with prediction
    (Z, ONE, 0.0, 0.0, 0.0, 0.0),           # missed everything
    (ONE, ONE, 1.0, 1.0, 1.0, 1.0),           # all ones
    (TOP, ONE, 2 * 8 / (16 + 8), 0.5, 1.0, 0.5),   # half of the target predicted
    (TOP, LEFT, 2 * 4 / 16, 4 / 12, 0.5, 0.5),   # half overlap
]


@pytest.mark.parametrize("pred,target,dsc,iou,prec,rec", HARD)
def test_hard_metrics(pred, target, dsc, iou, prec, rec) -> None:
    assert dice_score(pred, target) == pytest.approx(dsc)
    assert iou_score(pred, target) == pytest.approx(iou)
    s = segmentation_scores(pred, target)
    assert (s["dsc"], s["iou"], s["precision"], s["recall"]) == pytest.approx((dsc, iou, prec, rec))
    # torch, probabilities and batching agree with numpy
    tp = torch.tensor(pred * 0.9 + 0.05)[None, None].repeat(3, 1, 1, 1)
    tt = torch.tensor(target)[None, None].repeat(3, 1, 1, 1)
    out = dice_score(tp, tt)
    assert out.shape == (3,) and torch.allclose(out, torch.full((3,), dsc, dtype=out.dtype))


def test_shape_mismatch() -> None:
    with pytest.raises(ValueError, match="shape"):
        dice_score(np.zeros((4, 4)), np.zeros((4, 5)))


SOFT = [  # prob, target, smooth, expected soft DSC
    (Z, Z, 1.0, 1.0),
    (Z, Z, 0.0, 1.0),                      # empty/empty rule without smoothing
    (ONE, Z, 0.0, 0.0),
    (ONE, ONE, 0.0, 1.0),
    (TOP, LEFT, 0.0, 0.5),
    (TOP, LEFT, 1.0, 9 / 17),              # (2*4 + 1) / (16 + 1)
    (np.full((4, 4), 0.5), ONE, 0.0, 16 / 24),  # 2*8 / (8 + 16)
]


@pytest.mark.parametrize("prob,target,smooth,expected", SOFT)
def test_soft_dice(prob, target, smooth, expected) -> None:
    p = torch.tensor(prob)[None, None]
    t = torch.tensor(target)[None, None]
    assert soft_dice(p, t, smooth).item() == pytest.approx(expected)


def test_dice_loss_per_image_mean_and_gradient() -> None:
    logits = torch.tensor([[[[10.0, -10.0]]], [[[10.0, 10.0]]]], requires_grad=True)
    target = torch.tensor([[[[1.0, 0.0]]], [[[0.0, 0.0]]]])
    loss = DiceLoss(smooth=0.0)(logits, target)
    # image 0: DSC ~ 1; image 1: empty target with prediction -> DSC 0; mean loss 0.5
    assert loss.item() == pytest.approx(0.5, abs=1e-3)
    loss.backward()
    assert torch.isfinite(logits.grad).all()


def test_bce_dice_and_builder() -> None:
    x = torch.zeros(1, 1, 2, 2)
    t = torch.ones(1, 1, 2, 2)
    bce = BCEDiceLoss(smooth=0.0, bce_weight=1.0)(x, t).item()
    assert bce == pytest.approx(np.log(2))
    assert isinstance(build_loss("dice"), DiceLoss)
    with pytest.raises(ValueError, match="loss.name"):
        build_loss("focal")
    with pytest.raises(ValueError, match="loss.smooth"):
        DiceLoss(-1)
