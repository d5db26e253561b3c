"""Given fields of view: circle, octagon and polygon masks (px), the spec of a mask and the mask
of a spec (``{"kind": "circle"|"octagon"|"polygon"|"none", ...}``: camera config, manifest,
case.json), and the synthetic scope border of the renderer and the augmentation."""

from __future__ import annotations

import cv2
import numpy as np


def circle_fov(shape: tuple[int, int], cx: float, cy: float, r: float) -> np.ndarray:
    """A circular FOV mask (uint8 {0,1}, HxW) centred at (cx, cy) px with radius r px."""
    h, w = shape
    yy, xx = np.mgrid[0:h, 0:w]
    return (((xx - cx) ** 2 + (yy - cy) ** 2) <= r * r).astype(np.uint8)


def octagon_fov(shape: tuple[int, int], cx: float, cy: float, r: float,
                cut: float = 0.75) -> np.ndarray:
    """An octagonal FOV: the disc of radius r clipped by a square of half-side r and the
    diagonals at ``cut * sqrt(2) * r`` (corners cut as on many video endoscopes)."""
    h, w = shape
    yy, xx = np.mgrid[0:h, 0:w]
    dx, dy = np.abs(xx - cx), np.abs(yy - cy)
    inside = (dx <= r) & (dy <= r) & (dx + dy <= cut * 2.0 * r)
    return inside.astype(np.uint8)


def polygon_fov(shape: tuple[int, int], points, size: tuple[int, int] | None = None) -> np.ndarray:
    """A FOV mask from a polygon (``[[x, y], ...]`` px, boundary pixels inside) given at frame
    ``size`` = (height, width) (None: this shape); scaled to ``shape`` when they differ."""
    h, w = shape
    pts = np.asarray(points, np.float64).reshape(-1, 2)
    if len(pts) < 3:
        raise ValueError(f"fov polygon: {len(pts)} points, expected >= 3")
    if size is not None and tuple(size) != (h, w):  # pixel centres: x' = (x + 0.5) s - 0.5
        pts = (pts + 0.5) * np.array([w / size[1], h / size[0]]) - 0.5
    fov = np.zeros((h, w), np.uint8)
    cv2.fillPoly(fov, [np.round(pts * 16).astype(np.int32)], 1, lineType=cv2.LINE_8, shift=4)
    return fov


def fov_to_spec(fov: np.ndarray) -> dict:
    """The spec of a FOV mask, for case.json / a camera config: ``{"kind": "none"}`` when every
    pixel is inside, else ``{"kind": "polygon", "points", "height", "width", "fraction"}`` (the
    outline of its largest region; ``fov_from_spec`` gives the mask back, exactly for a convex
    FOV at the same size)."""
    m = (np.asarray(fov) > 0).astype(np.uint8)
    h, w = m.shape
    if m.all():
        return {"kind": "none", "fraction": 1.0}
    contours, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    if not contours:
        raise ValueError("fov_to_spec: empty field of view")
    c = max(contours, key=cv2.contourArea).reshape(-1, 2)
    return {"kind": "polygon", "points": c.astype(int).tolist(), "height": h, "width": w,
            "fraction": round(float(m.mean()), 4)}


def fov_from_spec(spec: dict, shape: tuple[int, int]) -> np.ndarray:
    """A FOV mask from a camera-config / manifest / case.json entry ``{"kind": "circle"|"octagon"
    |"polygon"|"none", ...}``: circle/octagon ``cx, cy, r`` (px at this frame size; missing
    centre = image centre), polygon ``points`` (px at ``height`` x ``width``, scaled)."""
    h, w = shape
    kind = spec.get("kind", "circle")
    if kind == "none":
        return np.ones((h, w), np.uint8)
    if kind == "polygon":
        size = (int(spec["height"]), int(spec["width"])) if "height" in spec else None
        return polygon_fov(shape, spec.get("points", []), size)
    cx, cy = float(spec.get("cx", (w - 1) / 2)), float(spec.get("cy", (h - 1) / 2))
    r = float(spec.get("r", min(h, w) / 2))
    if kind == "circle":
        return circle_fov(shape, cx, cy, r)
    if kind == "octagon":
        return octagon_fov(shape, cx, cy, r, float(spec.get("cut", 0.75)))
    raise ValueError(f"fov kind {kind!r}: expected 'circle', 'octagon', 'polygon' or 'none'")


def scope_border(shape: tuple[int, int], kind: str, radius: float) -> np.ndarray:
    """Pixels (bool HxW) outside a centred circle/octagon FOV whose size is ``radius`` x half the
    image diagonal (an octagon at 0.85 of that, so its cut corners stay inside the frame's corners);
    the synthetic border of the renderer and of the augmentation."""
    h, w = shape
    r = radius * 0.5 * float(np.hypot(w, h)) * (0.85 if kind == "octagon" else 1.0)
    return fov_from_spec({"kind": kind, "r": r}, shape) == 0
