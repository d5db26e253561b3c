"""Single-frame (SF) model: the residual U-Net on the last frame I(t) of the window."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from .resunet import ResUNet, check_window


class SingleFrameNet(nn.Module):
    """[N, T, 3, H, W] -> logits [N, 1, H, W], looking only at frame T-1 (= I(t))."""

    kind = "sf"

    def __init__(self, filters: Sequence[int] = (16, 32, 48, 64), n_frames: int = 3) -> None:
        super().__init__()
        self.n_frames = int(n_frames)
        self.unet = ResUNet(3, filters)
        self.stride = self.unet.stride
        self.filters = self.unet.filters

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        check_window(x, self.n_frames, self.stride, "SingleFrameNet")
        return self.unet(x[:, -1])
