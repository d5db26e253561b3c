"""Multi-frame (MF) model: a temporal stem over [I(t-2), I(t-1), I(t)] feeding the residual U-Net.

``stem="conv3d"`` (the paper's): one Conv3d(3 -> 16, kernel 3x3x3, no temporal padding, spatial
padding 1) + BatchNorm + ReLU collapses the three frames into 16 channels of H x W.
``stem="stack"``: the frames are stacked along the channels (9 input channels) instead.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from .resunet import ResUNet, check_window

MF_STEMS = ("conv3d", "stack")


class MultiFrameNet(nn.Module):
    """[N, T=3, 3, H, W] (oldest first) -> logits [N, 1, H, W]."""

    kind = "mf"

    def __init__(
        self,
        filters: Sequence[int] = (16, 32, 48, 64),
        stem: str = "conv3d",
        n_frames: int = 3,
        stem_channels: int = 16,
    ) -> None:
        super().__init__()
        if stem not in MF_STEMS:
            raise ValueError(f"model.mf_stem must be one of {MF_STEMS}, got {stem!r}")
        self.n_frames = int(n_frames)
        self.stem_kind = stem
        if stem == "conv3d":
            if self.n_frames != 3:
                raise ValueError(f"the conv3d stem needs n_frames=3, got {self.n_frames}")
            self.stem = nn.Sequential(
                nn.Conv3d(3, stem_channels, (3, 3, 3), padding=(0, 1, 1), bias=False),
                nn.BatchNorm3d(stem_channels),
                nn.ReLU(inplace=True),
            )
            cin = stem_channels
        else:
            self.stem = nn.Identity()
            cin = 3 * self.n_frames
        self.unet = ResUNet(cin, filters)
        self.stride = self.unet.stride
        self.filters = self.unet.filters

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        check_window(x, self.n_frames, self.stride, "MultiFrameNet")
        n, t, c, h, w = x.shape
        if self.stem_kind == "conv3d":
            z = self.stem(x.transpose(1, 2))  # [N, 3, T, H, W] -> [N, 16, 1, H, W]
            z = z.squeeze(2)
        else:
            z = x.reshape(n, t * c, h, w)
        return self.unet(z)
