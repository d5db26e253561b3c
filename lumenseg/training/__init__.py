"""Training: the loop (``train``), checkpoints (``load_model``) and distributed helpers."""

from __future__ import annotations

from .checkpoint import CheckpointError, load_model

__all__ = ["CheckpointError", "load_model", "train"]


def train(cfg):  # thin lazy wrapper, see lumenseg.training.loop.train
    """Train (or assemble) the model described by ``cfg``; see :func:`lumenseg.training.loop.train`."""
    from .loop import train as _train

    return _train(cfg)
