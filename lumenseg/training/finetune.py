"""Fine-tuning: ``train.init_from`` (start from trained weights) and encoder freezing.

``train.init_from`` takes a checkpoint file, a run folder (its ``checkpoint_final.pt``), a run
root ``runs/<name>`` (its ``<kind>/final/``), a published model folder (``weights.pt``, a plain
state dict, + ``weights.json``, as ``python -m lumenseg.export.model_card`` writes), or ``reference`` /
``models/reference`` (the shipped reference detector's weights). Loading is strict: every parameter and buffer of the model must be
in the source with the same shape, and nothing else; an SF or MF model may start from the matching
branch of an ensemble checkpoint (so an ablation can start every model from one reference).
Optimizer, scheduler and epoch counters start fresh: it is a new run, not a resume.
"""

from __future__ import annotations

import json
from pathlib import Path

from torch import nn

from deploy.plumbing.config import REPO_ROOT

from .checkpoint import (
    CheckpointError,
    checkpoint_path,
    clean_state_dict,
    model_from_meta,
    read_checkpoint,
)

REFERENCE_DIR = REPO_ROOT / "models" / "reference"
ENCODER_KEYS = ("encoder.", "stem.")  # the ResUNet encoder levels and the MF Conv3D stem


class InitFromError(ValueError):
    """``train.init_from`` names no usable weights, or weights that do not fit the model."""


def resolve_init_path(spec: str | Path, kind: str) -> Path:
    """The checkpoint file ``train.init_from=spec`` means for a model of ``kind``."""
    s = str(spec)
    p = REFERENCE_DIR if s in ("reference", "models/reference") else Path(s)
    if not p.is_absolute() and not p.exists() and (REPO_ROOT / p).exists():
        p = REPO_ROOT / p
    if p.is_file():
        return p
    if (p / "weights.pt").is_file() and (p / "weights.json").is_file():
        return p / "weights.pt"
    if not p.is_dir():
        what = ("the reference model has not been built yet (models/reference/ is missing); "
                "use a run folder or a checkpoint" if p == REFERENCE_DIR else "no such file or folder")
        raise InitFromError(f"train.init_from={s}: {what}")
    for cand in (checkpoint_path(p, "final"), checkpoint_path(p / kind / "final", "final"),
                 checkpoint_path(p / "ensemble" / "final", "final")):
        if cand.is_file():
            return cand
    pts = sorted(p.glob("*.pt"))
    if len(pts) == 1:
        return pts[0]
    raise InitFromError(f"train.init_from={s}: {p} holds no checkpoint_final.pt (nor {kind}/final/ "
                        f"or a single *.pt file; found {[q.name for q in pts]})")


def read_weights(path: str | Path) -> dict:
    """A checkpoint file as ``{"model", "meta"}``; a published ``weights.pt`` (plain state dict)
    with ``weights.json`` beside it gets its meta from that file (build + meta keys)."""
    path = Path(path)
    wj = path.with_name("weights.json")
    if path.name == "weights.pt" and wj.is_file():
        import torch

        try:
            info = json.loads(wj.read_text())
            sd = torch.load(path, map_location="cpu", weights_only=True)
            meta = {**dict(info.get("meta") or {}), **dict(info["build"])}
        except Exception as e:  # unreadable or foreign files
            raise CheckpointError(f"{path}: not readable with {wj.name} ({e})") from None
        if isinstance(sd, dict) and "model" in sd and "meta" in sd:  # a full checkpoint
            return {**sd, "meta": {**meta, **sd["meta"]}}
        meta.setdefault("n_frames", 3)
        missing = [k for k in ("kind", "filters") if k not in meta]
        if missing or not isinstance(sd, dict):
            raise CheckpointError(f"{wj}: 'build' lacks {missing}" if missing else
                                  f"{path}: not a state dict")
        # the published file may be float16 (model_card): training starts from fp32 tensors
        sd = {k: v.float() if v.is_floating_point() else v for k, v in sd.items()}
        return {"model": sd, "meta": meta}
    return read_checkpoint(path)


def load_weights_model(spec: str | Path) -> tuple[nn.Module, dict]:
    """(model.eval(), meta) from anything ``train.init_from`` accepts (the ensemble first in a
    run root); for evaluation scripts that need the torch model of a published folder."""
    path = resolve_init_path(spec, "ensemble")
    try:
        ck = read_weights(path)
    except CheckpointError as e:
        raise InitFromError(f"{spec}: {e}") from None
    model = model_from_meta(ck["meta"])
    model.load_state_dict(clean_state_dict(ck["model"]))
    return model.eval(), dict(ck["meta"], path=str(path))


def _source_state(sd: dict, kind: str, src_kind: str) -> dict:
    """The part of a source state dict that matches the target (a branch of an ensemble)."""
    if src_kind == "ensemble" and kind in ("sf", "mf"):
        pre = f"{kind}."
        return {k[len(pre):]: v for k, v in sd.items() if k.startswith(pre)}
    return sd


def load_init_weights(model: nn.Module, spec: str | Path, kind: str) -> dict:
    """Load ``train.init_from`` weights into ``model`` (strict on names and shapes).

    Returns {"path", "source_kind", "tensors"}; raises InitFromError naming what does not fit.
    """
    path = resolve_init_path(spec, kind)
    try:
        ck = read_weights(path)
    except CheckpointError as e:
        raise InitFromError(f"train.init_from={spec}: {e}") from None
    src_kind = str(ck["meta"].get("kind"))
    target = model.state_dict()
    src = _source_state(clean_state_dict(ck["model"]), kind, src_kind)
    missing = sorted(set(target) - set(src))
    extra = sorted(set(src) - set(target))
    shapes = [f"{k} {tuple(src[k].shape)} vs {tuple(v.shape)}" for k, v in target.items()
              if k in src and tuple(src[k].shape) != tuple(v.shape)]
    if missing or extra or shapes:
        parts = []
        if shapes:
            parts.append(f"{len(shapes)} shape mismatch(es) (checkpoint vs model), e.g. {shapes[:3]}")
        if missing:
            parts.append(f"{len(missing)} tensor(s) missing, e.g. {missing[:3]}")
        if extra:
            parts.append(f"{len(extra)} unexpected, e.g. {extra[:3]}")
        raise InitFromError(
            f"train.init_from={spec}: {path} ({src_kind}, filters {ck['meta'].get('filters')}) does "
            f"not fit this {kind} model: {'; '.join(parts)}. Use the same model.filters / "
            f"model.mf_stem / data.n_frames as the source")
    model.load_state_dict({k: src[k] for k in target}, strict=True)
    return {"path": str(path), "source_kind": src_kind, "tensors": len(target)}


def is_encoder_param(name: str) -> bool:
    """True for the encoder's parameters (ResUNet encoder levels, MF stem), any prefix."""
    return any(name.startswith(k) or f".{k}" in name for k in ENCODER_KEYS)


def set_encoder_frozen(model: nn.Module, frozen: bool) -> int:
    """Freeze (requires_grad=False) or unfreeze the encoder; returns how many tensors changed.

    BatchNorm running statistics still adapt to the new data while frozen (train mode).
    """
    n = 0
    for name, p in model.named_parameters():
        if is_encoder_param(name) and p.requires_grad == frozen:
            p.requires_grad_(not frozen)
            n += 1
    return n


def frozen_this_epoch(epoch: int, freeze_epochs: int) -> bool:
    """The encoder is frozen for 0-based epochs ``0 .. freeze_epochs - 1``."""
    return epoch < int(freeze_epochs)


def apply_init_from(model: nn.Module, tc, kind: str, meta: dict, distributed: bool) -> None:
    """The training loop's hook: ``train.init_from`` and ``train.freeze_encoder_epochs``."""
    freeze = int(tc.get("freeze_encoder_epochs") or 0)
    if freeze < 0:
        raise InitFromError(f"train.freeze_encoder_epochs={freeze}: expected >= 0")
    if freeze and distributed:
        raise InitFromError("train.freeze_encoder_epochs > 0 is not supported with torchrun (DDP "
                            "needs a fixed set of trained parameters); use 0")
    if tc.get("init_from"):
        meta["init_from"] = load_init_weights(model, str(tc.init_from), kind)["path"]
    meta["freeze_encoder_epochs"] = freeze
