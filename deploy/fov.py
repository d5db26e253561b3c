"""The endoscope's field of view (FOV): the lit disc or octagon inside the black sensor border.

Real endoscope frames show a black circular or octagonal border around the image; a model trained
on dark-is-lumen would call it lumen. Pixels outside the FOV are never lumen: in imported training
labels (``lumenseg.data`` importers), in the detector's mask and so in the centre (moments).

The FOV is either given (a circle ``{"kind": "circle", "cx", "cy", "r"}`` in px, or a mask) or
detected from frames of one video: the per-pixel maximum of the blurred grey level over the first
frames is bright wherever the scope sees tissue in any frame, while the border stays black in all
of them; the FOV is the convex hull of the largest bright region after an opening that removes
thin overlay text. Plain numpy + OpenCV (torch-free).
"""

from __future__ import annotations

import cv2
import numpy as np

DARK_LEVEL = 24  # grey level (0..255) at or below which a pixel may be the black border
MIN_BORDER_FRACTION = 0.01  # a border covering less of the frame is treated as "no border"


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


def _grey(frame_bgr: np.ndarray) -> np.ndarray:
    g = cv2.cvtColor(frame_bgr, cv2.COLOR_BGR2GRAY) if frame_bgr.ndim == 3 else frame_bgr
    return cv2.medianBlur(np.ascontiguousarray(g), 3)  # removes noise, keeps the FOV edge sharp


def fov_from_max_image(max_grey: np.ndarray, dark_level: int = DARK_LEVEL) -> np.ndarray:
    """The FOV mask (uint8 {0,1}) from the per-pixel max grey level of one video's frames.

    All ones when no black border is found: less than 1 % of the frame outside, a corner of the
    frame inside, or the image centre outside (a dark lumen at one edge is not a border).
    """
    h, w = max_grey.shape
    bright = (max_grey > dark_level).astype(np.uint8)
    k = max(3, int(round(0.02 * min(h, w))) | 1)  # removes overlay text and specks in the border
    bright = cv2.morphologyEx(bright, cv2.MORPH_OPEN, cv2.getStructuringElement(
        cv2.MORPH_ELLIPSE, (k, k)))
    n, labels, stats, _ = cv2.connectedComponentsWithStats(bright, connectivity=8)
    if n <= 1:
        return np.ones((h, w), np.uint8)
    biggest = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    pts = cv2.findNonZero((labels == biggest).astype(np.uint8))
    hull = cv2.convexHull(pts)
    fov = np.zeros((h, w), np.uint8)
    cv2.fillConvexPoly(fov, hull, 1)
    fov = cv2.erode(fov, np.ones((3, 3), np.uint8))  # a 1 px margin: the edge pixel is border
    c = max(2, int(round(0.03 * min(h, w))))
    corners = [fov[:c, :c], fov[:c, -c:], fov[-c:, :c], fov[-c:, -c:]]
    # a scope's border blackens all four corners; a dark lumen at one edge does not
    if 1.0 - fov.mean() < MIN_BORDER_FRACTION or any(q.mean() > 0.5 for q in corners) \
            or not fov[h // 2, w // 2]:
        return np.ones((h, w), np.uint8)
    return fov


def detect_fov(frames_bgr, max_frames: int = 16, dark_level: int = DARK_LEVEL) -> np.ndarray:
    """Detect the FOV of one video from (up to ``max_frames`` of) its BGR uint8 frames."""
    acc = None
    for i, f in enumerate(frames_bgr):
        if i >= max_frames:
            break
        g = _grey(np.asarray(f))
        acc = g if acc is None else np.maximum(acc, g)
    if acc is None:
        raise ValueError("detect_fov: no frames")
    return fov_from_max_image(acc, dark_level)


class FovTracker:
    """Per-video FOV for a stream of frames: refined over the first ``n_frames`` frames (running
    max of the grey level), then fixed; ``reset()`` at a new video. A fixed ``spec`` (camera
    config / manifest) or ``mask`` skips detection.
    """

    def __init__(self, n_frames: int = 8, spec: dict | None = None,
                 mask: np.ndarray | None = None, dark_level: int = DARK_LEVEL) -> None:
        self.n_frames, self.spec, self.dark_level = int(n_frames), spec, int(dark_level)
        self._fixed = None if mask is None else (np.asarray(mask) > 0).astype(np.uint8)
        self.reset()

    def reset(self) -> None:
        self._max: np.ndarray | None = None
        self._seen = 0
        self.fov: np.ndarray | None = self._fixed

    def update(self, frame_bgr: np.ndarray) -> np.ndarray:
        """Take one frame into the estimate (while still learning) and return the FOV mask."""
        h, w = frame_bgr.shape[:2]
        if self._fixed is not None and self._fixed.shape == (h, w):
            return self._fixed
        if self.spec is not None:
            if self.fov is None or self.fov.shape != (h, w):
                self.fov = fov_from_spec(self.spec, (h, w))
            return self.fov
        if self._max is not None and self._max.shape != (h, w):
            self.reset()
        if self._seen < self.n_frames:
            g = _grey(frame_bgr)
            self._max = g if self._max is None else np.maximum(self._max, g)
            self._seen += 1
            self.fov = fov_from_max_image(self._max, self.dark_level)
        return self.fov

    def current(self, frame_bgr: np.ndarray) -> np.ndarray | None:
        """``update(frame_bgr)``, or None when the FOV is the whole frame."""
        fov = self.update(frame_bgr)
        if fov is not getattr(self, "_checked", None):  # .all() once per new estimate
            self._checked, self._full = fov, bool(fov.all())
        return None if self._full else fov

    def apply(self, frame_bgr: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """``mask`` (uint8 {0,1}, camera size) with every pixel outside the FOV set to 0."""
        fov = self.current(frame_bgr)
        return mask if fov is None else (mask & fov).astype(np.uint8)


class _NoFov:
    """The FOV switched off: every pixel may be lumen."""

    def reset(self) -> None:
        pass

    def update(self, frame_bgr: np.ndarray) -> np.ndarray:
        return np.ones(frame_bgr.shape[:2], np.uint8)

    def current(self, frame_bgr: np.ndarray) -> None:
        return None

    def apply(self, frame_bgr: np.ndarray, mask: np.ndarray) -> np.ndarray:
        return mask


def make_fov_tracker(fov: str | dict | None = "auto") -> FovTracker | _NoFov:
    """``"auto"`` (detect per video), a spec dict (camera config / manifest), or None (off)."""
    if fov is None or fov == "none" or fov is False:
        return _NoFov()
    if fov == "auto":
        return FovTracker()
    if isinstance(fov, dict):
        fov_from_spec(fov, (int(fov.get("height", 8)), int(fov.get("width", 8))))  # fails here
        return FovTracker(spec=dict(fov))
    raise ValueError(f"fov={fov!r}: expected 'auto', None or a dict with 'kind'")
