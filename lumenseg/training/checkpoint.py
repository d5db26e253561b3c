"""Checkpoints: atomic save, weights_only load, RNG state capture, and ``load_model``.

A checkpoint is a dict of plain types and tensors (loadable with ``torch.load(weights_only=True)``):
    model, optimizer, scheduler, scaler   state dicts ({} where not used)
    epoch                                 number of finished epochs
    rng                                   {"torch": ByteTensor, "numpy": {...}, "python": [...], "cuda": [...]}
    meta                                  {kind, image_size [H, W], n_frames, filters, mf_stem,
                                           normalization, threshold, members, split, dataset, commit, ...}
    state                                 training progress (best_val_dsc, best_epoch, bad_epochs, history)
"""

from __future__ import annotations

import random
from pathlib import Path

import numpy as np
import torch
from torch import nn

from deploy.plumbing.fileio import atomic_path
from lumenseg.models import build_model

CHECKPOINT_NAMES = ("latest", "best", "final")
REQUIRED_META = ("kind", "image_size", "n_frames", "filters")


class CheckpointError(ValueError):
    """A checkpoint file that is missing, unreadable or not a lumenseg checkpoint."""


def checkpoint_path(run_dir: str | Path, which: str = "final") -> Path:
    """``<run_dir>/checkpoint_<which>.pt`` (which: latest | best | final)."""
    if which not in CHECKPOINT_NAMES:
        raise ValueError(f"checkpoint must be one of {CHECKPOINT_NAMES}, got {which!r}")
    return Path(run_dir) / f"checkpoint_{which}.pt"


def save_checkpoint(path: str | Path, ckpt: dict) -> Path:
    """Write ``ckpt`` with torch.save to a temporary file in the same folder, then rename."""
    path = Path(path)
    with atomic_path(path) as tmp:
        torch.save(ckpt, tmp)
    return path


def read_checkpoint(path: str | Path, map_location: str | torch.device = "cpu") -> dict:
    """Load a checkpoint file (weights_only=True); CheckpointError if missing or foreign."""
    path = Path(path)
    if path.is_dir():
        path = checkpoint_path(path, "final")
    if not path.is_file():
        raise CheckpointError(
            f"{path}: no such checkpoint (expected a run folder with checkpoint_final.pt "
            f"or a checkpoint_*.pt file)"
        )
    try:
        ckpt = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as e:  # any unpickling failure is a foreign/broken file
        raise CheckpointError(f"{path}: not a readable lumenseg checkpoint ({e})") from e
    meta = ckpt.get("meta") if isinstance(ckpt, dict) else None
    if not isinstance(meta, dict) or "model" not in ckpt:
        raise CheckpointError(f"{path}: not a lumenseg checkpoint (no 'model' and 'meta' entries)")
    missing = [k for k in REQUIRED_META if k not in meta]
    if missing:
        raise CheckpointError(f"{path}: checkpoint meta lacks {missing}")
    return ckpt


def model_from_meta(meta: dict) -> nn.Module:
    """Build the (untrained) model a checkpoint's meta describes."""
    return build_model(
        meta["kind"],
        filters=meta["filters"],
        mf_stem=meta.get("mf_stem", "conv3d"),
        n_frames=int(meta.get("n_frames", 3)),
        member_filters=meta.get("member_filters"),
    )


def clean_state_dict(sd: dict) -> dict:
    """Strip DDP ('module.') and torch.compile ('_orig_mod.') prefixes."""
    out = {}
    for k, v in sd.items():
        for pre in ("module.", "_orig_mod."):
            if k.startswith(pre):
                k = k[len(pre):]
        out[k] = v
    return out


def load_model(
    path: str | Path, map_location: str | torch.device = "cpu"
) -> tuple[nn.Module, dict]:
    """Load a checkpoint file or run folder (-> checkpoint_final.pt) as (model.eval(), meta)."""
    ckpt = read_checkpoint(path, map_location)
    meta = dict(ckpt["meta"])
    model = model_from_meta(meta)
    try:
        model.load_state_dict(clean_state_dict(ckpt["model"]))
    except RuntimeError as e:
        raise CheckpointError(f"{path}: weights do not match meta {meta.get('kind')!r}: {e}") from e
    model.to(map_location)
    model.eval()
    return model, meta


def get_rng_state() -> dict:
    """RNG states of torch, numpy, python (and CUDA) as weights_only-safe types."""
    name, keys, pos, has_gauss, cached = np.random.get_state()
    py = random.getstate()
    state = {
        "torch": torch.get_rng_state(),
        "numpy": {"name": str(name), "keys": torch.from_numpy(keys.astype(np.int64)),
                  "pos": int(pos), "has_gauss": int(has_gauss), "cached": float(cached)},
        "python": [int(py[0]), [int(v) for v in py[1]], py[2]],
        "cuda": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else [],
    }
    return state


def set_rng_state(state: dict) -> None:
    """Restore the states returned by :func:`get_rng_state`."""
    torch.set_rng_state(state["torch"].cpu())
    n = state["numpy"]
    np.random.set_state((n["name"], n["keys"].numpy().astype(np.uint32), n["pos"],
                         n["has_gauss"], n["cached"]))
    py = state["python"]
    random.setstate((py[0], tuple(py[1]), py[2]))
    if state.get("cuda") and torch.cuda.is_available():
        torch.cuda.set_rng_state_all([s.cpu() for s in state["cuda"]])
