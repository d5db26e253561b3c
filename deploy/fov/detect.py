"""The field of view detected in a frame or a video (the given ones: deploy.fov.shapes).

Real endoscope frames show a black border around the image; a model trained on dark-is-lumen
would call it lumen. Pixels outside the FOV are never lumen: in imported training labels, in the
detector's mask and so in the centre (moments).

The FOV is either given (a spec ``{"kind": "circle"|"octagon"|"polygon"|"none", ...}`` in px, or
a mask) or detected (``fov_from_work``, thresholds in ``FovRule``; ours, not the paper's):

1. grey, area-averaged to about ``work_width`` (192) px wide, so sensor noise, dithering and
   JPEG/GIF blocks average out (frames under 384 px: their own size, 3x3 box filter);
2. the border's level ``b``: the 5th percentile of the frame's outer 2 px; ``b > black_max``
   (32) is no border. Lit is ``> b + max(min_step 12, noise_k 4 x its robust noise std,
   rel_step 0.2 x (95th percentile - b))``;
3. a border darkens two opposite sides of the frame (>= ``side_dark`` 60 % of their edge
   pixels not lit): left and right, or top and bottom, or three of its four corners (a quarter
   of a 4 % square not lit: a disc cut by all four sides, with text in a corner); else no border
   (all ones), so a dark lumen along one edge of a frame without a border is never taken for one;
4. the lit region is opened (``open_frac`` 3 % of the shorter side: overlay text and specks go),
   its largest component kept; less than ``min_fov`` (3 %) of the frame is no field of view
   (all zeros: nothing lit, e.g. a covered lens);
5. mirror symmetry (``symmetric``): the component is intersected with its mirror images about
   its centre (the median midpoint of its row / column runs that do not touch the frame's edge),
   which removes one-sided bulges (text, a logo, glare or fluid touching the FOV) and keeps a
   FOV cut symmetrically by the frame; then its convex hull;
6. eroded 1 work px (2 px at the frame's own size) so an edge pixel that is partly border is
   outside: the estimate lies inside the true FOV, 1-2 px (small frames) to ~1 % of the width
   (large frames) inside its edge.

A video (deploy.fov.tracker.FovTracker) takes the per-pixel maximum of the work images of its frames, lit where
any frame saw tissue, until ``frames`` (8) frames showed tissue, then holds it until ``reset()``
or a new frame size. Plain numpy + OpenCV (torch-free).
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from deploy.plumbing.settings import bounded, check_fields, settings_from_dict


@dataclass(frozen=True)
class FovRule:
    """How the FOV is detected (``fov={"kind": "auto", <key>: value, ...}`` sets any of these).

    Grey levels are 0..255 of the frame's grey image after the area-averaging resize to
    ``work_width`` px (which averages sensor noise, dithering and JPEG/GIF blocks away)."""

    work_width: int = bounded(192, 16, integer=True)   # px: detection runs at this width (never above the frame's)
    black_max: float = bounded(32.0, 0.0, 255.0)  # grey: a border is darker than this (5th percentile of the edge)
    min_step: float = bounded(12.0, 0.0, 255.0)   # grey above the border's level that is lit (at least) ...
    noise_k: float = bounded(4.0, 0.0)            # ... and at least this many times the border's noise (robust std)
    rel_step: float = bounded(0.2, 0.0, 1.0)      # ... and this share of (lit tissue level - border level)
    side_dark: float = bounded(0.6, 0.0, 1.0)     # a frame side is border when this share of its edge is dark
    min_fov: float = bounded(0.03, 0.0, 1.0)      # a lit region under this share of the frame: no field of view
    open_frac: float = bounded(0.03, 0.0, 1.0)    # opening (share of the shorter side): removes text, logos' strokes
    symmetric: bool = True     # the FOV is mirror-symmetric about its centre (see module doc)
    frames: int = bounded(8, 1, integer=True)     # video: lit frames whose maximum is learnt before the FOV is held

    def __post_init__(self) -> None:
        check_fields(self, "fov")

    @classmethod
    def from_dict(cls, d: dict | None) -> FovRule:
        """From a config mapping (``kind`` ignored); an unknown key or a value out of its bounds
        is a ValueError naming it."""
        return settings_from_dict(cls, {k: v for k, v in dict(d or {}).items() if k != "kind"}, "fov")


def work_grey(frame: np.ndarray, rule: FovRule = FovRule()) -> np.ndarray:
    """The grey image (uint8) the FOV is detected on: area-averaged by the integer factor
    ``f = width // work_width`` when it is at least 2 (noise, dither and compression blocks
    average out; the last ``width % f`` columns and ``height % f`` rows are left out), else at
    the frame's size, 3x3 box-filtered (which spreads light 1 px into the border;
    ``fov_from_work`` erodes it back)."""
    g = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY) if frame.ndim == 3 else np.asarray(frame)
    h, w = g.shape
    f = w // rule.work_width
    if f >= 2 and h >= 8 * f:
        sw, sh = w // f, h // f  # an integer factor: OpenCV's fast area average
        return cv2.resize(g[:sh * f, :sw * f], (sw, sh), interpolation=cv2.INTER_AREA)
    return cv2.blur(g, (3, 3))


class FovEstimate:
    """One FOV estimate: ``mask`` (uint8 {0,1} at the frame size: all ones = no border, all
    zeros = nothing lit, no field of view), ``border`` (grey level of the border, None when no
    border) and ``lit`` (the grey level above which a pixel is not border: the border's level
    plus its noise margin; None: no border)."""

    __slots__ = ("mask", "border", "lit")

    def __init__(self, mask: np.ndarray, border: float | None, lit: float | None) -> None:
        self.mask, self.border, self.lit = mask, border, lit


def _sides(g: np.ndarray) -> list[np.ndarray]:
    """The frame's four edges (2 px deep, their darker pixel): top, bottom, left, right."""
    return [g[:2].min(0), g[-2:].min(0), g[:, :2].min(1), g[:, -2:].min(1)]


def _mirror_centre(comp: np.ndarray, axis: int) -> float | None:
    """The centre of ``comp`` along columns (axis 1) or rows (axis 0): the median midpoint of
    its runs that touch neither frame edge; when every run touches one, the middle of its extent
    (None when it is empty)."""
    m = comp if axis == 1 else comp.T
    n = m.shape[1]
    has = m.any(axis=1)
    if not has.any():
        return None
    lo = np.argmax(m, axis=1)
    hi = n - 1 - np.argmax(m[:, ::-1], axis=1)
    ok = has & (lo > 0) & (hi < n - 1)
    if ok.sum() < 3:
        return (float(lo[has].min()) + float(hi[has].max())) / 2.0
    return float(np.median((lo[ok] + hi[ok]) / 2.0))


def _mirror_and(region: np.ndarray, c: float | None, axis: int) -> np.ndarray:
    """``region`` AND its mirror image about ``c`` (px along ``axis``); pixels whose mirror
    falls outside the frame are kept (nothing is known there)."""
    if c is None:
        return region
    n = region.shape[axis]
    idx = int(round(2 * c)) - np.arange(n)
    valid = (idx >= 0) & (idx < n)
    mir = np.ones_like(region)
    if axis == 1:
        mir[:, valid] = region[:, idx[valid]]
    else:
        mir[valid] = region[idx[valid]]
    return region & mir


def fov_from_work(g: np.ndarray, shape: tuple[int, int], rule: FovRule = FovRule()
                  ) -> FovEstimate:
    """The FOV (see the module docstring) from a ``work_grey`` image (one frame, or the
    per-pixel maximum over frames of one video), as a mask at the frame ``shape`` (h, w)."""
    h, w = shape
    sh, sw = g.shape
    sides = _sides(g)
    edge = np.concatenate(sides).astype(np.float32)
    b = float(np.percentile(edge, 5))
    if b > rule.black_max:
        return FovEstimate(np.ones((h, w), np.uint8), None, None)
    near = edge[edge <= b + 10]
    sigma = 1.4826 * float(np.median(np.abs(near - np.median(near))))
    top = float(np.percentile(g[::2, ::2], 95))
    floor = b + max(rule.min_step, rule.noise_k * sigma)  # above it a pixel is not border
    t = max(floor, b + rule.rel_step * max(0.0, top - b))
    dark = [float((s <= t).mean()) >= rule.side_dark for s in sides]
    c = max(2, int(round(0.04 * min(sh, sw))))
    corners = [g[:c, :c], g[:c, -c:], g[-c:, :c], g[-c:, -c:]]
    n_dark = sum(float((q <= t).mean()) >= 0.25 for q in corners)  # text leaves gaps
    if not ((dark[0] and dark[1]) or (dark[2] and dark[3]) or n_dark >= 3):
        # a border darkens two opposite sides, or the corners (a disc cut by all four sides);
        # a dark lumen along one edge does not
        return FovEstimate(np.ones((h, w), np.uint8), None, None)
    lit = (g > t).astype(np.uint8)
    k = max(3, int(round(rule.open_frac * min(sh, sw))) | 1)
    lit = cv2.morphologyEx(lit, cv2.MORPH_OPEN, cv2.getStructuringElement(cv2.MORPH_ELLIPSE,
                                                                         (k, k)))
    n, labels, stats, _ = cv2.connectedComponentsWithStats(lit, connectivity=8)
    empty = FovEstimate(np.zeros((h, w), np.uint8), b, floor)
    if n <= 1:
        return empty
    big = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    if stats[big, cv2.CC_STAT_AREA] < rule.min_fov * sh * sw:
        return empty
    comp = (labels == big).astype(np.uint8)
    if rule.symmetric:  # removes one-sided bulges: glare, fluid, text or a logo touching the FOV
        comp = _mirror_and(comp, _mirror_centre(comp, 1), 1)
        comp = _mirror_and(comp, _mirror_centre(comp, 0), 0)
        if not comp.any():
            return empty
    outline, _ = cv2.findContours(comp, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    region = np.zeros_like(comp)
    cv2.fillConvexPoly(region, cv2.convexHull(np.concatenate(outline)), 1)
    # a work pixel on the edge is partly border (and the box filter of a frame at its own size
    # spreads light 1 px further): 1 px (2 px) in keeps the estimate inside the FOV
    e = 3 if (sh, sw) != (h, w) else 5
    region = cv2.erode(region, np.ones((e, e), np.uint8),
                       borderType=cv2.BORDER_REPLICATE)
    contours, _ = cv2.findContours(region, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    if not contours:
        return empty
    hull = cv2.convexHull(max(contours, key=cv2.contourArea))  # convex: a few vertices
    region = np.zeros((h, w), np.uint8)
    if (sh, sw) != (h, w):
        f = w // sw  # work_grey's integer factor
        # work-pixel centres (a FOV cut by the frame's edge keeps f / 2 px off it: never wider)
        pts = (hull.reshape(-1, 2).astype(np.float64) + 0.5) * f - 0.5
        cv2.fillPoly(region, [np.round(pts * 16).astype(np.int32)], 1, cv2.LINE_8, shift=4)
        if f >= 4:  # the polygon's vertices are work-pixel centres: 1 px more inwards
            region = cv2.erode(region, np.ones((3, 3), np.uint8), borderType=cv2.BORDER_REPLICATE)
    else:
        cv2.fillConvexPoly(region, hull, 1)
    if not region.any():
        return empty
    return FovEstimate(region, b, floor)


def fov_of_frame(frame_bgr: np.ndarray, rule: FovRule = FovRule()) -> np.ndarray:
    """The FOV mask (uint8 {0,1}, frame size) of one still frame."""
    return fov_from_work(work_grey(np.asarray(frame_bgr), rule), frame_bgr.shape[:2], rule).mask


def detect_fov(frames_bgr, max_frames: int = 16, rule: FovRule = FovRule()) -> np.ndarray:
    """The FOV of one video from (up to ``max_frames`` of) its BGR uint8 frames: detected on
    the per-pixel maximum of their work grey images (lit wherever any frame saw tissue)."""
    acc, shape = None, None
    for i, f in enumerate(frames_bgr):
        if i >= max_frames:
            break
        f = np.asarray(f)
        if shape is not None and f.shape[:2] != shape:
            raise ValueError(f"detect_fov: frame {i} is {f.shape[1]}x{f.shape[0]} px, the "
                             f"first {shape[1]}x{shape[0]}")
        shape = f.shape[:2]
        g = work_grey(f, rule)
        acc = g if acc is None else np.maximum(acc, g)
    if acc is None:
        raise ValueError("detect_fov: no frames")
    return fov_from_work(acc, shape, rule).mask


def no_tissue(frame_bgr: np.ndarray, fov: np.ndarray | None, lit: float | None,
              mean_bgr=None) -> bool:
    """True when the frame shows no tissue: its FOV is empty, or (with a border whose lit level
    ``lit`` is known) every channel's mean inside the FOV is at or below ``lit``. ``mean_bgr``:
    the per-channel means inside the FOV when already computed."""
    if fov is not None and not fov.any():
        return True
    if lit is None:
        return False
    if mean_bgr is None:
        mean_bgr = cv2.mean(frame_bgr, None if fov is None else fov)[:3]
    return float(np.max(mean_bgr)) <= lit
