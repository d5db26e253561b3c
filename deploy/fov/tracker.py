"""The per-video field of view of a stream of frames (``FovTracker``: detected, then held) and
the tracker a detector option asks for (``make_fov_tracker``: auto, a spec, or off)."""

from __future__ import annotations

import numpy as np

from deploy.fov.detect import FovRule, fov_from_work, work_grey
from deploy.fov.shapes import fov_from_spec


class FovTracker:
    """Per-video FOV for a stream of frames: detected on the running per-pixel maximum of the
    work grey images until ``rule.frames`` frames showed tissue (frames with nothing lit, e.g.
    a covered lens at the start, do not count), then held; ``reset()`` at a new video or a
    new frame size. A fixed ``spec`` (camera config / manifest) or ``mask`` skips detection.
    ``lit`` is the grey level above which a pixel shows tissue (None: no border, or given).
    """

    def __init__(self, rule: FovRule | None = None, spec: dict | None = None,
                 mask: np.ndarray | None = None) -> None:
        self.rule, self.spec = rule or FovRule(), spec
        self._fixed = None if mask is None else (np.asarray(mask) > 0).astype(np.uint8)
        self.reset()

    def reset(self) -> None:
        self._max: np.ndarray | None = None
        self._seen = 0
        self.fov: np.ndarray | None = self._fixed
        self.lit: float | None = None

    @property
    def held(self) -> bool:
        """True once the estimate is fixed (learnt from enough lit frames, or given)."""
        return self._fixed is not None or self.spec is not None or self._seen >= self.rule.frames

    def update(self, frame_bgr: np.ndarray) -> np.ndarray:
        """Take one frame into the estimate (while still learning) and return the FOV mask."""
        h, w = frame_bgr.shape[:2]
        if self._fixed is not None and self._fixed.shape == (h, w):
            return self._fixed
        if self.spec is not None:
            if self.fov is None or self.fov.shape != (h, w):
                self.fov = fov_from_spec(self.spec, (h, w))
            return self.fov
        if self.fov is not None and self.fov.shape != (h, w):
            self.reset()
        if self._seen < self.rule.frames:
            g = work_grey(frame_bgr, self.rule)
            self._max = g if self._max is None else np.maximum(self._max, g)
            est = fov_from_work(self._max, (h, w), self.rule)
            self.fov, self.lit = est.mask, est.lit
            if est.mask.any():  # a frame with nothing lit teaches nothing
                self._seen += 1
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

    lit = None

    def reset(self) -> None:
        pass

    def update(self, frame_bgr: np.ndarray) -> np.ndarray:
        return np.ones(frame_bgr.shape[:2], np.uint8)

    def current(self, frame_bgr: np.ndarray) -> None:
        return None

    def apply(self, frame_bgr: np.ndarray, mask: np.ndarray) -> np.ndarray:
        return mask


def make_fov_tracker(fov: str | dict | None = "auto") -> FovTracker | _NoFov:
    """``"auto"`` (detect per video with the default FovRule), ``{"kind": "auto", ...}`` (with
    FovRule keys), a spec dict (camera config / manifest / case.json), or None (off)."""
    if fov is None or fov == "none" or fov is False:
        return _NoFov()
    if fov == "auto":
        return FovTracker()
    if isinstance(fov, dict):
        if fov.get("kind") == "auto":
            return FovTracker(FovRule.from_dict(fov))
        if fov.get("kind") == "none":
            return _NoFov()
        fov_from_spec(fov, (int(fov.get("height", 8)), int(fov.get("width", 8))))  # fails here
        return FovTracker(spec=dict(fov))
    raise ValueError(f"fov={fov!r}: expected 'auto', None or a dict with 'kind'")
