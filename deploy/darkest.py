"""``detector=darkest``: the classical dark-region lumen detector, as a baseline beside the network.

The textbook method (ours, not the paper's): the lumen is the darkest part of an endoscopic frame
because the light at the tip falls off with distance. Per frame (BGR uint8, any size):

1. grey level, downscaled to ``work_width`` px wide and Gaussian-blurred (sigma = ``blur`` x width)
   so texture, vessels and noise do not make dark specks;
2. the field of view (``deploy.fov``, eroded by ``margin`` x the work width so the dark rim at
   its edge is not the darkest part): pixels in the black border are never candidates, and a
   frame with no tissue in view is no lumen (``no_fov``);
3. threshold ``lo + level * (median - lo)`` inside the FOV (lo = the 0.5th percentile), so the
   cut adapts to the frame's exposure;
4. the 8-connected region that holds the darkest FOV pixel is the lumen; its mask, upscaled to the
   frame, gives the centre by moments (m10/m00, m01/m00) and the paper's 4-point moving average.

No lumen when the FOV shows too little contrast (``median - lo < min_contrast`` grey levels: a
uniformly lit wall) or when the region is larger than ``max_area`` of the FOV. Torch-free.
"""

from __future__ import annotations

import time

import cv2
import numpy as np

from deploy.center import CenterFilter, mask_center
from deploy.detector import Detection
from deploy.fov.detect import no_tissue
from deploy.fov.tracker import make_fov_tracker


def darkest_region(frame_bgr: np.ndarray, fov: np.ndarray | None = None, work_width: int = 160,
                   blur: float = 0.03, level: float = 0.3, min_contrast: float = 12.0,
                   max_area: float = 0.5, margin: float = 0.03) -> tuple[np.ndarray, str]:
    """The dark-region lumen mask (uint8 {0,1}, frame size) and a reason ("" when found)."""
    h, w = frame_bgr.shape[:2]
    grey = cv2.cvtColor(frame_bgr, cv2.COLOR_BGR2GRAY) if frame_bgr.ndim == 3 else frame_bgr
    scale = min(1.0, work_width / w)
    sw, sh = max(8, int(round(w * scale))), max(8, int(round(h * scale)))
    g = cv2.resize(grey, (sw, sh), interpolation=cv2.INTER_AREA).astype(np.float32)
    g = cv2.GaussianBlur(g, (0, 0), max(0.5, blur * sw))
    inside = np.ones((sh, sw), bool)
    if fov is not None:
        small = cv2.resize(fov.astype(np.uint8), (sw, sh), interpolation=cv2.INTER_NEAREST)
        k = 2 * int(round(margin * sw)) + 1
        inside = (cv2.erode(small, np.ones((k, k), np.uint8)) if k > 1 else small) > 0
    empty = np.zeros((h, w), np.uint8)
    vals = g[inside]
    if vals.size < 16:
        return empty, "no_fov"
    lo, med = float(np.percentile(vals, 0.5)), float(np.median(vals))
    if med - lo < min_contrast:
        return empty, "no dark region (low contrast)"
    cand = ((g <= lo + level * (med - lo)) & inside).astype(np.uint8)
    n, labels = cv2.connectedComponents(cand, connectivity=8)
    if n <= 1:
        return empty, "no dark region"
    gg = np.where(inside & (cand > 0), g, np.inf)
    r, c = np.unravel_index(int(np.argmin(gg)), gg.shape)
    region = (labels == labels[r, c]).astype(np.uint8)
    if region.sum() > max_area * inside.sum():
        return empty, "dark region too large"
    full = cv2.resize(region, (w, h), interpolation=cv2.INTER_NEAREST)
    return (full if fov is None else full & (fov > 0)).astype(np.uint8), ""


class DarkestRegionDetector:
    """Same interface as ``deploy.LumenDetector`` (``update(frame_bgr) -> Detection``, ``reset``),
    with no model: see the module docstring. ``fov``: "auto" (detect per video), None (off), or a
    camera-config entry ``{"kind": "circle"|"octagon", "cx", "cy", "r"}``."""

    def __init__(self, window: int = 4, method: str = "mean", fov: str | dict | None = "auto",
                 **params: float) -> None:
        self._filter = CenterFilter(window, method)
        self._fov = make_fov_tracker(fov)
        self.params = params
        darkest_region(np.full((16, 16, 3), 128, np.uint8), **params)  # unknown keys fail here

    def reset(self) -> None:
        self._filter.reset()
        self._fov.reset()

    def update(self, frame_bgr: np.ndarray) -> object:
        t0 = time.perf_counter()
        frame_bgr = np.ascontiguousarray(frame_bgr)
        if frame_bgr.dtype != np.uint8 or frame_bgr.ndim != 3 or frame_bgr.shape[2] != 3:
            raise ValueError(f"DarkestRegionDetector.update: expected a BGR uint8 HxWx3 frame, got "
                             f"{frame_bgr.dtype} {frame_bgr.shape}")
        fov = self._fov.update(frame_bgr)
        if no_tissue(frame_bgr, fov, self._fov.lit):
            mask, reason = np.zeros(frame_bgr.shape[:2], np.uint8), "no_fov"
        else:
            mask, reason = darkest_region(frame_bgr, fov, **self.params)
        raw = mask_center(mask) if not reason else None
        center = self._filter.update(raw)
        return Detection(found=raw is not None, reason=reason or "ok", center=center,
                         raw_center=raw, mask=mask, area=float(mask.mean()) if raw else 0.0,
                         latency_s=time.perf_counter() - t0)
