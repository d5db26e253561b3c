"""Checks of a training config and its data before anything is written (bad input: exit 2).

Every numeric key is checked for type, finiteness and range with a message that names the key;
the dataset passes ``lumenseg.data.check`` (cached by the dataset's fingerprint).
"""

from __future__ import annotations

import math
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from deploy.preprocess import image_hw
from lumenseg.data.check import require_valid
from lumenseg.data.dataset import MASK_RESIZE


def _number(key: str, value: object, integer: bool = False, minimum: float | None = None,
            exclusive: bool = False) -> float:
    """``value`` as a finite number >= (or >) ``minimum``; ValueError naming ``key`` otherwise."""
    want = "an integer" if integer else "a number"
    if isinstance(value, bool) or value is None:
        raise ValueError(f"{key}={value!r}: expected {want}")
    try:
        x = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ValueError(f"{key}={value!r}: expected {want}") from None
    if not math.isfinite(x) or (integer and x != int(x)):
        raise ValueError(f"{key}={value!r}: expected a finite {want[2:] if integer else 'number'}")
    if minimum is not None and (x <= minimum if exclusive else x < minimum):
        raise ValueError(f"{key}={value!r}: expected {'>' if exclusive else '>='} {minimum:g}")
    return x


def image_size_of(cfg: DictConfig) -> list[int]:
    """data.image_size as [H, W] after checking it (positive integers, multiples of the stride)."""
    raw = cfg.data.image_size
    raw = OmegaConf.to_object(raw) if OmegaConf.is_config(raw) else raw
    hw = list(image_hw(raw, "data.image_size",
                       lambda v: int(_number("data.image_size", v, integer=True, minimum=1))))
    assembled = cfg.model.kind == "ensemble" and not cfg.model.get("train_end_to_end", False)
    filters = [] if assembled else list(cfg.model.get("filters") or [])  # members decide
    stride = 2 ** len(filters) if filters else 1
    bad = [v for v in hw if v % stride]
    if bad:
        near = [max(stride, round(v / stride) * stride) for v in hw]
        raise ValueError(f"data.image_size={raw!r}: H and W must be multiples of {stride} px "
                         f"for {len(filters)} levels (model.filters); e.g. {near}")
    return hw


def _check_compile(value: object, device: str) -> None:
    """train.compile: a bool; on a CPU, torch.compile's inductor needs a C++ compiler."""
    if not isinstance(value, bool):
        raise ValueError(f"train.compile={value!r}: expected true or false")
    if value and not device.startswith("cuda"):
        import shutil

        if not any(shutil.which(c) for c in ("g++", "c++", "clang++")):
            raise ValueError("train.compile=true: torch.compile on the CPU needs a C++ compiler "
                             "(g++, c++ or clang++ on PATH), none found; use train.compile=false")


def check_train_config(cfg: DictConfig) -> None:
    """Raise ValueError naming the first bad key of a training config."""
    tc = cfg.train
    _number("train.lr", tc.lr, minimum=0, exclusive=True)
    _number("train.batch_size", tc.batch_size, integer=True, minimum=1)
    _number("train.max_epochs", tc.max_epochs, integer=True, minimum=1)
    _number("train.early_stopping_patience", tc.early_stopping_patience, integer=True, minimum=1)
    _number("train.grad_clip", tc.grad_clip, minimum=0)
    _number("data.n_frames", cfg.data.n_frames, integer=True, minimum=1)
    _number("data.workers", cfg.data.workers, integer=True, minimum=0)
    mr = cfg.data.get("mask_resize", "nearest")
    if mr not in MASK_RESIZE:
        raise ValueError(f"data.mask_resize={mr!r}: expected one of {', '.join(MASK_RESIZE)}")
    _check_compile(tc.get("compile", False), str(cfg.get("device", "auto")))
    schedule = cfg.optim.get("schedule", "plateau")
    if schedule not in ("plateau", "cosine"):
        raise ValueError(f"optim.schedule={schedule!r}: expected plateau or cosine")
    if schedule == "cosine":
        _number("optim.cosine.min_lr", cfg.optim.cosine.min_lr, minimum=0)
        _number("optim.cosine.warmup_epochs", cfg.optim.cosine.warmup_epochs, integer=True,
                minimum=0)
    image_size_of(cfg)


def data_check_frames(kinds) -> int:
    """The window length the dataset check must require: 3 when an MF-type model is involved."""
    return 3 if any(str(k) in ("mf", "ensemble") for k in kinds) else 1


def check_data(cfg: DictConfig, kinds) -> None:
    """The dataset check on ``cfg.data.root`` (cached under ``runs_dir/.cache/datacheck``)."""
    n = int(cfg.data.n_frames) if data_check_frames(kinds) > 1 else 1
    require_valid(cfg.data.root, n, Path(str(cfg.runs_dir)) / ".cache" / "datacheck")
