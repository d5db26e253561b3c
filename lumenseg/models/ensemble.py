"""Ensemble of an SF and an MF model: F(x) = sigmoid(mean(SF logits, MF logits)).

``forward`` returns the mean logit (so it trains, evaluates and exports like the branches; the
sigmoid and the 0.5 threshold are applied downstream, as for every model).
"""

from __future__ import annotations

import torch
from torch import nn

from .mf import MultiFrameNet
from .sf import SingleFrameNet


class Ensemble(nn.Module):
    """[N, 3, 3, H, W] -> mean of the members' logits [N, 1, H, W]."""

    kind = "ensemble"

    def __init__(self, sf: SingleFrameNet, mf: MultiFrameNet) -> None:
        super().__init__()
        self.sf = sf
        self.mf = mf
        self.n_frames = mf.n_frames
        self.stride = max(sf.stride, mf.stride)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return 0.5 * (self.sf(x) + self.mf(x))
