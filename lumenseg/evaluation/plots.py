"""Figures of the evaluation: the DSC box plot (the paper's Fig. 7) and an overlay montage."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import cv2
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from deploy.plumbing.fileio import atomic_path

LABELS = {"sf": "SF", "mf": "MF", "ensemble": "Ensemble (SF+MF, joint)",
          "average": "Average (SF+MF, untrained)"}
# overlay colours (BGR): ground truth green, prediction magenta
GT_BGR = (0, 200, 0)
PRED_BGR = (255, 0, 255)


def _save(fig, path: Path) -> Path:
    path = Path(path)
    try:
        with atomic_path(path, suffix=".png") as tmp:
            fig.savefig(tmp, dpi=120, bbox_inches="tight")
    finally:
        plt.close(fig)
    return path


def dsc_boxplot(dsc: Mapping[str, Sequence[float]], path: Path, title: str = "") -> Path:
    """Box plot of per-frame DSC per model (median line, IQR box, 1.5 IQR whiskers, outliers)."""
    names = list(dsc)
    fig, ax = plt.subplots(figsize=(1.6 + 1.5 * len(names), 4))
    data = [np.asarray(dsc[k], dtype=float) for k in names]
    ax.boxplot(data, showfliers=True, widths=0.5, medianprops={"color": "C3", "lw": 2})
    ax.set_xticks(range(1, len(names) + 1), [LABELS.get(k, k) for k in names])
    for i, d in enumerate(data, start=1):
        if d.size:
            ax.annotate(f"{np.median(d):.3f}", (i + 0.27, np.median(d)), fontsize=8, va="center")
    ax.set_ylabel("DSC (per test frame)")
    ax.set_ylim(min(0.0, *(float(d.min()) for d in data if d.size)) - 0.02, 1.02)
    ax.grid(axis="y", alpha=0.3)
    if title:
        ax.set_title(title, fontsize=9)
    return _save(fig, path)


def overlay(frame_bgr: np.ndarray, mask: np.ndarray, colour: tuple[int, int, int]) -> np.ndarray:
    """Frame with the mask tinted (30 %) and its contour drawn in ``colour`` (BGR) -> RGB."""
    img = frame_bgr.copy()
    m = np.asarray(mask) > 0
    tint = np.zeros_like(img)
    tint[:] = colour
    img[m] = (0.7 * img[m] + 0.3 * tint[m]).astype(np.uint8)
    contours, _ = cv2.findContours(m.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    cv2.drawContours(img, contours, -1, colour, max(1, img.shape[1] // 160))
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def overlay_montage(samples: Sequence[Mapping], path: Path) -> Path:
    """Rows of test frames: image | ground truth | one column per model (prediction + DSC).

    Each sample: {"title": str, "image": BGR uint8, "gt": mask, "preds": {model: (mask, dsc)}}.
    """
    if not samples:
        raise ValueError("overlay_montage: no samples")
    models = list(samples[0]["preds"])
    ncol = 2 + len(models)
    fig, axes = plt.subplots(len(samples), ncol, figsize=(2.2 * ncol, 2.0 * len(samples)),
                             squeeze=False)
    for r, s in enumerate(samples):
        panels = [(cv2.cvtColor(s["image"], cv2.COLOR_BGR2RGB), s["title"]),
                  (overlay(s["image"], s["gt"], GT_BGR), "ground truth")]
        for k in models:
            m, d = s["preds"][k]
            panels.append((overlay(s["image"], m, PRED_BGR), f"{LABELS.get(k, k)} DSC {d:.2f}"))
        for c, (img, t) in enumerate(panels):
            ax = axes[r, c]
            ax.imshow(img)
            ax.set_title(t, fontsize=7)
            ax.axis("off")
    fig.tight_layout()
    return _save(fig, path)
