"""Real dataset windows for export checks, PyTorch-vs-ONNX parity, and DSC of an ONNX model.

Windows are built exactly as the rig builds them: frames read from the dataset (BGR uint8) go
through ``deploy.preprocess.preprocess_window`` in the training order [t-T+1, ..., t].
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import onnxruntime as ort
import torch

from deploy.preprocess import preprocess_window, resize_mask
from deploy.sessions import make_session
from deploy.sources import read_image
from lumenseg.data.dataset import window_indices
from lumenseg.data.format import DatasetError, DatasetInfo, load_dataset, read_mask
from lumenseg.data.splits import load_splits, split_items
from lumenseg.metrics import dice_score


class ParityError(RuntimeError):
    """The exported graph disagrees with PyTorch beyond the tolerance."""


@dataclass
class Windows:
    """N model inputs [N, T, 3, H, W] float32, their masks [N, 1, H, W] {0,1}, and their source."""

    x: np.ndarray
    masks: np.ndarray
    items: list[tuple[str, int]]
    source: str


def find_dataset(data_root: str | None, meta: dict) -> DatasetInfo:
    """The dataset of ``data_root`` (cfg.data.root) or else of the checkpoint's meta.dataset."""
    root = data_root or meta.get("dataset")
    if not root:
        raise DatasetError("export checks need real dataset frames: set data.root=PATH (the "
                           "checkpoint's meta has no 'dataset')")
    if isinstance(root, dict):  # tolerate meta.dataset = {"root": ..., ...}
        root = root.get("root")
    return load_dataset(root)


def choose_items(ds: DatasetInfo, meta: dict, run_dir: Path | None, n: int,
                 seed: int = 0) -> tuple[list[tuple[str, int]], str]:
    """Up to ``n`` (case, frame) targets: the run's validation frames when its splits.json is
    found (run_dir/../../splits.json), else frames spread over every case."""
    items: list[tuple[str, int]] = []
    source = "all frames"
    split = meta.get("split")
    if run_dir is not None and split and split != "test":
        for cand in (run_dir.parent.parent / "splits.json", run_dir.parent / "splits.json"):
            if cand.is_file():
                try:
                    items = split_items(load_splits(cand), ds, str(split))[1]
                    source = f"{split} validation frames of {cand}"
                except (DatasetError, ValueError, KeyError):
                    items = []
                break
    if not items:
        items = [(c.case_id, f) for c in ds.cases for f in c.frames]
    if len(items) > n:
        rng = np.random.default_rng(seed)
        items = [items[i] for i in sorted(rng.choice(len(items), n, replace=False))]
    return items, source


def load_windows(ds: DatasetInfo, items: list[tuple[str, int]], T: int, size: tuple[int, int],
                 source: str = "") -> Windows:
    """Windows of the targets ``items`` through deploy.preprocess (frames repeat frame 0)."""
    xs, ms = [], []
    for cid, f in items:
        case = ds.case(cid)
        idx = window_indices(case.frames, case.frames.index(f), T)
        xs.append(preprocess_window([read_image(case.image_path(j), DatasetError) for j in idx], size)[0])
        ms.append(resize_mask(read_mask(case.mask_path(f)), size)[None])
    return Windows(np.stack(xs).astype(np.float32), np.stack(ms).astype(np.float32),
                   list(items), source)


def torch_probs(model: torch.nn.Module, x: np.ndarray, batch: int = 8) -> np.ndarray:
    """Probabilities [N, 1, H, W] of a probability-output torch module (eval, no grad)."""
    out = []
    with torch.inference_mode():
        for i in range(0, len(x), batch):
            out.append(model(torch.from_numpy(x[i:i + batch])).float().numpy())
    return np.concatenate(out)


def onnx_probs(session: ort.InferenceSession | str | Path, x: np.ndarray,
               batch: int = 8) -> np.ndarray:
    """Probabilities [N, 1, H, W] of an exported model (session or .onnx path)."""
    s = session if isinstance(session, ort.InferenceSession) else make_session(session, 1)
    name = s.get_inputs()[0].name
    return np.concatenate([s.run(None, {name: x[i:i + batch]})[0].astype(np.float32)
                           for i in range(0, len(x), batch)])


def parity(model: torch.nn.Module, onnx_path: str | Path, w: Windows, threshold: float = 0.5,
           max_abs: float = 1e-4, min_agreement: float = 0.999) -> dict:
    """Compare torch and ONNX probabilities on ``w``; report dict with ``passed``."""
    pt = torch_probs(model, w.x)
    ox = onnx_probs(onnx_path, w.x)
    finite = bool(np.isfinite(ox).all())
    diff = float(np.abs(pt - ox).max()) if finite else float("inf")
    agree = float(((pt >= threshold) == (ox >= threshold)).mean())
    return {"frames": len(w.x), "source": w.source, "max_abs_diff": diff,
            "mask_agreement": agree, "max_abs_tolerance": max_abs,
            "min_agreement": min_agreement, "finite": finite,
            "passed": finite and diff <= max_abs and agree >= min_agreement}


def median_dsc(probs: np.ndarray, masks: np.ndarray, threshold: float = 0.5) -> float:
    """Median per-frame hard DSC (lumenseg.metrics.dice_score)."""
    return float(np.median(dice_score(probs, masks, threshold)))
