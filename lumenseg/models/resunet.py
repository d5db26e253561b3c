"""The residual U-Net shared by the SF and MF models (docs/training.md, "The models").

Encoder: a residual block per level (``filters[i]`` channels) followed by MaxPool 2x2; a bridge
block (``bridge`` channels, default ``filters[-1]``) at the lowest resolution; decoder: fixed x2
(nearest) upsampling, concatenation with the encoder skip and a residual block per level; a 1x1
convolution head gives one logit per pixel.

With ``k = len(filters)`` levels the network pools ``k`` times, so H and W must be divisible by
``stride = 2**k`` px (16 for the default four levels; 128 and 256 px inputs are valid).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn


def check_divisible(h: int, w: int, stride: int) -> None:
    """Raise ValueError unless H and W (px) are multiples of ``stride``; suggest the nearest size."""
    bad = [(name, v) for name, v in (("H", h), ("W", w)) if v % stride or v <= 0]
    if bad:
        def nearest(v: int) -> int:
            return max(stride, int(v / stride + 0.5) * stride)  # halves round up
        sugg = ", ".join(f"{n}={v} -> {nearest(v)}" for n, v in bad)
        raise ValueError(
            f"input size {h}x{w} px is not divisible by the network stride {stride} "
            f"(nearest valid: {sugg}); set data.image_size to a multiple of {stride}"
        )


class ResidualBlock(nn.Module):
    """Two conv3x3 + BN + ReLU in sequence, added to the identity (1x1 projection if needed)."""

    def __init__(self, cin: int, cout: int) -> None:
        super().__init__()
        self.body = nn.Sequential(
            nn.Conv2d(cin, cout, 3, padding=1, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True),
            nn.Conv2d(cout, cout, 3, padding=1, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True),
        )
        self.skip = (
            nn.Identity() if cin == cout
            else nn.Sequential(nn.Conv2d(cin, cout, 1, bias=False), nn.BatchNorm2d(cout))
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.body(x) + self.skip(x)


class _NearestUp2x(torch.autograd.Function):
    """x2 nearest upsampling whose backward sums each 2x2 block of the gradient with
    ``avg_pool2d(g, 2) * 4`` (the same sums: *4 is exact in any float format). PyTorch's own
    ``upsample_nearest2d_backward`` is the slow part of a bf16 channels_last step on this CPU
    (about 10 % of an SF step at 128 px, 2026-12-20)."""

    @staticmethod
    def forward(ctx, x: torch.Tensor) -> torch.Tensor:
        return nn.functional.interpolate(x, scale_factor=2, mode="nearest")

    @staticmethod
    def backward(ctx, g: torch.Tensor) -> torch.Tensor:
        return nn.functional.avg_pool2d(g, 2) * 4


class Upsample2x(nn.Module):
    """Fixed x2 nearest upsampling (no parameters): ``nn.Upsample(scale_factor=2)`` in eval and
    export (the same ONNX Resize), :class:`_NearestUp2x` while training with autograd."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.training and torch.is_grad_enabled():
            return _NearestUp2x.apply(x)
        return nn.functional.interpolate(x, scale_factor=2, mode="nearest")


class ResUNet(nn.Module):
    """Residual U-Net: [N, in_channels, H, W] -> logits [N, 1, H, W]."""

    def __init__(
        self, in_channels: int, filters: Sequence[int] = (16, 32, 48, 64), bridge: int | None = None
    ) -> None:
        super().__init__()
        filters = [int(f) for f in filters]
        if len(filters) < 1 or any(f <= 0 for f in filters):
            raise ValueError(f"model.filters must list positive channel counts, got {filters}")
        self.in_channels = int(in_channels)
        self.filters = filters
        self.stride = 2 ** len(filters)
        enc, c = [], self.in_channels
        for f in filters:
            enc.append(ResidualBlock(c, f))
            c = f
        self.encoder = nn.ModuleList(enc)
        self.pool = nn.MaxPool2d(2)
        bridge = int(bridge) if bridge else filters[-1]
        self.bridge = ResidualBlock(c, bridge)
        self.up = Upsample2x()
        dec, c = [], bridge
        for f in reversed(filters):
            dec.append(ResidualBlock(c + f, f))
            c = f
        self.decoder = nn.ModuleList(dec)
        self.head = nn.Conv2d(c, 1, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.ndim != 4 or x.shape[1] != self.in_channels:
            raise ValueError(
                f"ResUNet expects [N, {self.in_channels}, H, W], got {list(x.shape)}"
            )
        check_divisible(int(x.shape[-2]), int(x.shape[-1]), self.stride)
        skips = []
        for block in self.encoder:
            x = block(x)
            skips.append(x)
            x = self.pool(x)
        x = self.bridge(x)
        for block, s in zip(self.decoder, reversed(skips), strict=True):
            x = block(torch.cat([self.up(x), s], dim=1))
        return self.head(x)


def count_parameters(model: nn.Module) -> int:
    """Number of trainable parameters."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)


def check_window(x: torch.Tensor, n_frames: int, stride: int, who: str) -> None:
    """Check a model input [N, T, 3, H, W]: T == n_frames, 3 channels, H, W multiples of stride."""
    if x.ndim != 5 or x.shape[1] != n_frames or x.shape[2] != 3:
        raise ValueError(
            f"{who} expects a window [N, T={n_frames}, 3, H, W] (frames oldest first), "
            f"got shape {list(x.shape)}"
        )
    check_divisible(int(x.shape[-2]), int(x.shape[-1]), stride)
