"""Multi-frame (MF) model: a temporal stem over [I(t-2), I(t-1), I(t)] feeding the residual U-Net.

``stem="conv3d"`` (the paper's): one Conv3d(3 -> 16, kernel 3x3x3, no temporal padding, spatial
padding 1) + BatchNorm + ReLU collapses the three frames into 16 channels of H x W. A 3x3x3
kernel over exactly 3 frames without temporal padding has one output frame, so it is computed as
the same convolution in 2-D over the 9 stacked (channel, frame) planes (:class:`TemporalConv`:
the Conv3d's own weight, reshaped; same state dict). Measured 2026-12-14 on this CPU: bf16
training of the stem 12.5 vs 19.0 ms per batch of 8 at 128 px (the Conv3d ran in FP32, see
``lumenseg.training.precision.FP32Conv3d``), and no Conv3d layout reorders in the exported graph.
``stem="stack"``: the frames are stacked along the channels (9 input channels) instead.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import nn

from .resunet import ResUNet, check_window

MF_STEMS = ("conv3d", "stack")


class TemporalConv(nn.Conv3d):
    """A Conv3d whose kernel spans all T input frames (no temporal padding, stride 1):
    [N, C, T, H, W] -> [N, O, H', W'], computed as a 2-D convolution of the C*T stacked planes
    with the 3-D weight reshaped to [O, C*T, kh, kw] (the same sums; parameters and state dict
    are the Conv3d's)."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        n, c, t, h, w = x.shape
        o, _, kt, kh, kw = self.weight.shape
        if t != kt or self.padding[0] != 0 or self.stride[0] != 1:
            raise ValueError(f"TemporalConv needs T = {kt} frames, no temporal padding, got "
                             f"{list(x.shape)}")
        return F.conv2d(x.reshape(n, c * t, h, w), self.weight.reshape(o, c * kt, kh, kw),
                        self.bias, self.stride[1:], self.padding[1:], self.dilation[1:],
                        self.groups)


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
            self.stem = nn.Sequential(  # indices and shapes as Conv3d + BatchNorm3d + ReLU
                TemporalConv(3, stem_channels, (3, 3, 3), padding=(0, 1, 1), bias=False),
                nn.BatchNorm2d(stem_channels),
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
            z = self.stem(x.transpose(1, 2))  # [N, 3, T, H, W] -> [N, 16, H, W]
        else:
            z = x.reshape(n, t * c, h, w)
        return self.unet(z)
