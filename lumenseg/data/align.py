"""Appearance alignment of renders to unlabelled real frames (ours; used by ``lumenseg-synth``
``align.*``, configs/synth.yaml): the image changes, the lumen label does not.

- ``fda``: Fourier-domain adaptation (Yang & Soatto, CVPR 2020): the low-frequency amplitude
  spectrum of the render (a centred square of half-size ``beta`` x min(H, W) px per channel) is
  replaced by the real frame's, the phase is kept: global colour, brightness gradients and haze
  of the real camera, the render's structure.
- ``colour``: colour-statistics matching (Reinhard et al. 2001) in CIE L*a*b*: per-channel mean
  and std of the render's field of view set to those of the real frame's field of view (pixels
  brighter than the FOV rule's dark level).

Only real frames of the TUNING split of the real-frame set may be given (never held-out ones);
every frame used is listed in the dataset's ``align.frames`` (dataset.json) for provenance.
"""

from __future__ import annotations

import glob
from pathlib import Path

import cv2
import numpy as np

METHODS = ("none", "fda", "colour")
DARK = 24  # grey: pixels at or below are not tissue (ours; the renderer's border is <= 20)


def fda(src_rgb: np.ndarray, ref_rgb: np.ndarray, beta: float) -> np.ndarray:
    """``src_rgb`` (uint8 HxWx3) with the low-frequency amplitude of ``ref_rgb`` (resized to it)."""
    h, w = src_rgb.shape[:2]
    if not 0.0 < beta < 0.5:
        raise ValueError(f"fda: beta must be in (0, 0.5), got {beta}")
    ref = cv2.resize(ref_rgb, (w, h), interpolation=cv2.INTER_AREA).astype(np.float32)
    src = src_rgb.astype(np.float32)
    fs = np.fft.fftshift(np.fft.fft2(src, axes=(0, 1)), axes=(0, 1))
    fr = np.fft.fftshift(np.fft.fft2(ref, axes=(0, 1)), axes=(0, 1))
    b = max(1, int(beta * min(h, w)))
    cy, cx = h // 2, w // 2
    sl = (slice(cy - b, cy + b + 1), slice(cx - b, cx + b + 1))
    amp, pha = np.abs(fs), np.angle(fs)
    amp[sl] = np.abs(fr)[sl]
    out = np.fft.ifft2(np.fft.ifftshift(amp * np.exp(1j * pha), axes=(0, 1)), axes=(0, 1)).real
    return np.clip(out, 0, 255).astype(np.uint8)


def colour_match(src_rgb: np.ndarray, ref_rgb: np.ndarray) -> np.ndarray:
    """``src_rgb`` with the L*a*b* mean and std of ``ref_rgb`` (both over their tissue pixels)."""
    s = cv2.cvtColor(src_rgb, cv2.COLOR_RGB2LAB).astype(np.float32)
    r = cv2.cvtColor(ref_rgb, cv2.COLOR_RGB2LAB).astype(np.float32)
    sv = src_rgb.max(axis=2) > DARK
    rv = ref_rgb.max(axis=2) > DARK
    if sv.sum() < 16 or rv.sum() < 16:
        return src_rgb.copy()
    ms, ss = s[sv].mean(0), s[sv].std(0) + 1e-3
    mr, sr = r[rv].mean(0), r[rv].std(0) + 1e-3
    out = (s - ms) * (sr / ss) + mr
    return cv2.cvtColor(np.clip(out, 0, 255).astype(np.uint8), cv2.COLOR_LAB2RGB)


def real_frames(pattern: str) -> list[str]:
    """The real frames (sorted paths) of a glob; a one-line error if none."""
    paths = sorted(p for p in glob.glob(str(pattern), recursive=True)
                   if Path(p).suffix.lower() in (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff"))
    if not paths:
        raise ValueError(f"align.frames: no image matches {pattern!r}")
    return paths


def read_rgb(path: str) -> np.ndarray:
    """An RGB uint8 image; a one-line error naming the file if unreadable."""
    img = cv2.imread(path, cv2.IMREAD_COLOR)
    if img is None:
        raise ValueError(f"align.frames: cannot read {path}")
    return np.ascontiguousarray(img[..., ::-1])


def align(src_rgb: np.ndarray, ref_rgb: np.ndarray, method: str, beta: float = 0.01,
          keep: np.ndarray | None = None) -> np.ndarray:
    """One frame aligned to a real frame by ``method`` (none | fda | colour); pixels where
    ``keep`` (bool HxW, e.g. outside the field of view) is True stay as they were."""
    if method not in METHODS:
        raise ValueError(f"align.method: expected one of {list(METHODS)}, got {method!r}")
    if method == "none":
        return src_rgb
    out = fda(src_rgb, ref_rgb, beta) if method == "fda" else colour_match(src_rgb, ref_rgb)
    if keep is not None:
        out[keep] = src_rgb[keep]
    return out
