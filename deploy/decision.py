"""The detector's "no lumen" decision: one rule, used by deploy.LumenDetector, the oracle and the
servo loop (torch-free, numpy only).

A segmentation is accepted as a lumen only if all of these hold, checked in this order; the first
that fails is the ``reason``:

0. ``no_fov`` and ``uniform`` (camera frames only, checked by deploy.LumenDetector and
   deploy.darkest before anything else): ``no_fov`` when the frame shows no tissue (its field of
   view is empty, e.g. all black, or nothing inside it is lit above the border's level:
   deploy.fov.detect.no_tissue); ``uniform`` unless the
   frame has contrast, i.e. the largest per-channel standard deviation of its pixels inside the
   field of view is at least ``min_contrast`` grey levels (0-255). A uniform frame (a lens cap, a
   dark or saturated camera, a wall filling the view evenly) shows no dark opening, whatever the
   network makes of it;
1. ``non_finite``: every probability is finite (a NaN/inf output is a broken model or input);
2. ``empty``: the mask (probability >= threshold, small components removed) has a pixel;
3. ``too_large``: the mask covers at most ``max_area`` of the frame (a wall seen close up that the
   network marks as lumen has its centroid at the image centre, i.e. a confident zero error);
4. ``low_confidence`` (only where probabilities are given, not for ground-truth masks):
   ``mean(prob | mask) >= min_confidence`` and the margin
   ``mean(prob | mask) - mean(prob | not mask) >= min_margin``. A network that is unsure
   everywhere (e.g. a uniform wall frame, where the output is nearly flat around the threshold)
   fails the margin even when a part of the frame crosses the threshold.

This rule is ours (the paper thresholds the ensemble's output at 0.5 and takes the centroid).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from deploy.plumbing.settings import bounded, check_fields, settings_from_dict

REASONS = ("ok", "no_fov", "uniform", "non_finite", "empty", "too_large", "low_confidence")


@dataclass(frozen=True)
class DecisionRule:
    """Thresholds of the rule (fractions of the frame; probabilities in [0, 1])."""

    max_area: float = bounded(0.5, 0.0, 1.0, lo_open=True)  # a larger mask is a miss (fraction of the frame)
    min_confidence: float = bounded(0.65, 0.0, 1.0)         # mean probability inside the mask
    min_margin: float = bounded(0.3, -1.0, 1.0)             # mean probability inside minus outside the mask
    min_contrast: float = bounded(4.0, 0.0, 255.0)          # grey levels: a frame with a smaller std (per channel) is uniform

    def __post_init__(self) -> None:
        check_fields(self, "decision")

    @classmethod
    def from_dict(cls, d: dict | None) -> DecisionRule:
        """Build from a config mapping; an unknown key or a value out of bounds names it."""
        return settings_from_dict(cls, d, "decision")

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class Decision:
    """found, why (one of REASONS), mask area (fraction of the frame) and confidence
    (mean probability inside the mask; 1.0 for a ground-truth mask, 0.0 when empty)."""

    found: bool
    reason: str
    area: float
    confidence: float
    margin: float


def decide(mask: np.ndarray, prob: np.ndarray | None = None,
           rule: DecisionRule | None = None) -> Decision:
    """Apply the rule to a {0,1} mask (HxW) and, if given, the probabilities it came from (HxW,
    same size). Without ``prob`` (ground truth, the oracle) only rules 2 and 3 apply."""
    rule = rule or DecisionRule()
    if prob is not None:
        prob = np.asarray(prob, dtype=np.float32)
        if not np.all(np.isfinite(prob)):
            return Decision(False, "non_finite", 0.0, 0.0, 0.0)
    sel = np.asarray(mask) > 0
    n = int(sel.sum())
    if n == 0 or prob is None:
        return decide_stats(n, sel.size, None if prob is None else 0.0, 0.0, rule)
    if prob.shape != sel.shape:
        raise ValueError(f"decide: prob shape {prob.shape} != mask shape {sel.shape}")
    inside = float(prob[sel].mean())
    outside = float(prob[~sel].mean()) if n < sel.size else 0.0
    return decide_stats(n, sel.size, inside, outside, rule)


def decide_stats(n: int, size: int, inside: float | None, outside: float,
                 rule: DecisionRule | None = None) -> Decision:
    """Rules 2-4 from the mask's pixel count ``n`` of ``size`` and the mean probability
    ``inside`` / ``outside`` the mask (``inside=None``: a ground-truth mask, area rules only).
    ``decide`` computes these with numpy; deploy.LumenDetector with OpenCV's sums. The caller
    has checked rule 1 (finite probabilities)."""
    rule = rule or DecisionRule()
    area = n / size if size else 0.0
    if n == 0:
        return Decision(False, "empty", 0.0, 0.0, 0.0)
    if area > rule.max_area:
        return Decision(False, "too_large", area, 1.0 if inside is None else float(inside), 0.0)
    if inside is None:
        return Decision(True, "ok", area, 1.0, 1.0)
    inside = float(inside)
    margin = inside - float(outside)
    ok = inside >= rule.min_confidence and margin >= rule.min_margin
    return Decision(ok, "ok" if ok else "low_confidence", area, inside, margin)


def is_uniform(channel_std: np.ndarray | list[float], rule: DecisionRule | None = None) -> bool:
    """Rule 0: True when every channel's standard deviation (grey levels) is under
    ``min_contrast``."""
    rule = rule or DecisionRule()
    return float(np.max(np.asarray(channel_std, dtype=float))) < rule.min_contrast


def accepted(det, max_area: float) -> bool:
    """The servo loop's check of any detection object (deploy.Detection, servo's oracle, or a
    third-party detector without a ``reason``): found, with a centre, and not over ``max_area``
    (the same area rule as ``decide``, for detectors that do not apply it themselves)."""
    if det is None or not bool(getattr(det, "found", False)) or det.center is None:
        return False
    area = float(getattr(det, "area", 0.0))
    return math.isfinite(area) and area <= max_area
