"""SF, MF and ensemble residual U-Nets; every model maps [N, T=3, 3, H, W] to logits [N, 1, H, W]."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from torch import nn

from .ensemble import Ensemble
from .mf import MF_STEMS, MultiFrameNet
from .resunet import ResidualBlock, ResUNet, check_divisible, count_parameters
from .sf import SingleFrameNet

MODEL_KINDS = ("sf", "mf", "ensemble")

__all__ = [
    "MF_STEMS", "MODEL_KINDS", "Ensemble", "MultiFrameNet", "ResUNet", "ResidualBlock",
    "SingleFrameNet", "build_model", "check_divisible", "count_parameters",
]


def build_model(
    kind: str,
    filters: Sequence[int] = (16, 32, 48, 64),
    mf_stem: str = "conv3d",
    n_frames: int = 3,
    member_filters: Mapping[str, Sequence[int]] | None = None,
    **_: object,
) -> nn.Module:
    """Build an untrained model of ``kind`` ("sf" | "mf" | "ensemble").

    ``member_filters`` ({"sf": [...], "mf": [...]}) lets ensemble members differ from ``filters``.
    Extra keyword arguments (other config keys) are ignored.
    """
    filters = [int(f) for f in filters]
    if kind == "sf":
        return SingleFrameNet(filters, n_frames=n_frames)
    if kind == "mf":
        return MultiFrameNet(filters, stem=mf_stem, n_frames=n_frames)
    if kind == "ensemble":
        mfl = dict(member_filters or {})
        return Ensemble(
            SingleFrameNet(mfl.get("sf", filters), n_frames=n_frames),
            MultiFrameNet(mfl.get("mf", filters), stem=mf_stem, n_frames=n_frames),
        )
    raise ValueError(f"model.kind must be one of {MODEL_KINDS}, got {kind!r}")
