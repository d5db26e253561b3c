"""Lumen centre from a binary mask (image moments) and its smoothing over the last detections."""

from __future__ import annotations

import math
from collections import deque

import cv2
import numpy as np

FILTER_METHODS = ("mean", "median")


def mask_center(mask: np.ndarray, values01: bool = False) -> tuple[float, float] | None:
    """Centre (x, y) px of a binary mask from its moments (m10/m00, m01/m00); None if empty.

    Camera frame: x to the right (column), y down (row); pixel (r, c) is at (x=c, y=r).
    Every non-zero pixel counts as 1. ``values01``: the caller guarantees a uint8 mask of 0s and
    1s only (a thresholded map), so the moments are taken from its column and row counts
    without OpenCV's binarising pass: the same integers, so the same centre as cv2.moments,
    about 4x cheaper at 640x480; a bool mask is such a mask.
    """
    m = np.asarray(mask)
    if m.ndim != 2:
        raise ValueError(f"mask_center: expected a 2-D mask, got shape {m.shape}")
    if m.dtype == np.bool_:
        m, values01 = m.view(np.uint8), True
    elif m.dtype != np.uint8:
        m, values01 = (m > 0).astype(np.uint8), True
    m = np.ascontiguousarray(m)
    if values01:  # the moments from the column / row counts: the same integers, ~4x cheaper
        cols = cv2.reduce(m, 0, cv2.REDUCE_SUM, dtype=cv2.CV_32S).ravel()
        rows = cv2.reduce(m, 1, cv2.REDUCE_SUM, dtype=cv2.CV_32S).ravel()
        m00 = float(cols.sum(dtype=np.int64))
        if not m00 > 0:
            return None
        x = float(cols @ np.arange(cols.size, dtype=np.float64)) / m00
        y = float(rows @ np.arange(rows.size, dtype=np.float64)) / m00
    else:
        mom = cv2.moments(m, binaryImage=True)
        m00 = mom["m00"]
        if not m00 > 0:
            return None
        x, y = mom["m10"] / m00, mom["m01"] / m00
    if not (math.isfinite(x) and math.isfinite(y)):
        return None
    return float(x), float(y)


def remove_small_components(mask: np.ndarray, min_area_px: int) -> np.ndarray:
    """Drop 8-connected components smaller than ``min_area_px`` pixels from a {0,1} uint8 mask."""
    if min_area_px <= 1:
        return mask
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    if n <= 1:
        return mask
    keep = np.zeros(n, dtype=np.uint8)
    keep[1:] = stats[1:, cv2.CC_STAT_AREA] >= min_area_px
    return keep[labels]


class CenterFilter:
    """Moving average (or median) of the last ``window`` found centres (the paper: mean of 4).

    ``update(None)`` (no lumen) leaves the history untouched and returns None, so a missed frame
    never drags the average towards a fake point.
    """

    def __init__(self, window: int = 4, method: str = "mean") -> None:
        if window < 1:
            raise ValueError(f"CenterFilter: window {window}, expected >= 1")
        if method not in FILTER_METHODS:
            raise ValueError(f"CenterFilter: method {method!r}, expected one of {FILTER_METHODS}")
        self.window = window
        self.method = method
        self._points: deque[tuple[float, float]] = deque(maxlen=window)

    def reset(self) -> None:
        self._points.clear()

    def __len__(self) -> int:
        return len(self._points)

    def update(self, point: tuple[float, float] | None) -> tuple[float, float] | None:
        """Add a centre (px) and return the smoothed one; None in -> None out, history kept."""
        if point is None:
            return None
        x, y = float(point[0]), float(point[1])
        if not (math.isfinite(x) and math.isfinite(y)):
            return None
        self._points.append((x, y))
        pts = np.asarray(self._points, dtype=np.float64)
        c = np.median(pts, axis=0) if self.method == "median" else pts.mean(axis=0)
        return float(c[0]), float(c[1])
