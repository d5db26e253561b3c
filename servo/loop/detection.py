"""Detections for the loop: the deploy.LumenDetector interface, and an oracle from ground truth.

A detection is a ``deploy.Detection`` (``found``, ``center`` (x, y) px filtered | None,
``raw_center``, ``mask`` (uint8 HxW), ``area`` (fraction of the image), ``latency_s``,
``reason``). Every detector decides "no lumen" with the one rule of deploy/decision.py and takes
the centre with deploy/center.py (moments, then the paper's 4-point moving average).
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from deploy import LumenDetector
from deploy.center import CenterFilter, mask_center
from deploy.darkest import DarkestRegionDetector
from deploy.decision import DecisionRule, decide
from deploy.detector import Detection


def rig_fov(rig_cfg) -> str | dict | None:
    """The field of view a rig config gives its detector: a hardware rig's ``camera.fov``
    (default ``auto``: detected per video); None on the simulated and HIL benches, whose renderer
    draws no sensor border (detecting one there could only take a dim wall or the lumen for it)."""
    kind = (rig_cfg or {}).get("kind")
    if kind in ("sim", "hil"):
        return None
    return ((rig_cfg or {}).get("camera") or {}).get("fov", "auto")


class OracleDetector:
    """Detector that reads the rig's ground-truth mask of the latest frame (sim and toy rigs).

    ``mask_source()`` returns the mask of the frame just read; ``noise_px`` adds Gaussian noise
    (px) to the raw centre, seeded.
    """

    def __init__(self, mask_source: Callable[[], np.ndarray | None], window: int = 4,
                 noise_px: float = 0.0, seed: int = 0, max_area: float | None = None):
        self.mask_source = mask_source
        self.rule = DecisionRule() if max_area is None else DecisionRule(max_area=float(max_area))
        self.filter = CenterFilter(window, "mean")  # as the network's detector filters
        self.noise_px = float(noise_px)
        self.rng = np.random.default_rng(seed)

    def reset(self) -> None:
        self.filter.reset()

    def update(self, frame_bgr: np.ndarray | None) -> Detection:
        t0 = time.perf_counter()
        mask = self.mask_source()
        if mask is None:
            return Detection(False, None, None, None, 0.0, time.perf_counter() - t0, "empty")
        mask = (np.asarray(mask) > 0).astype(np.uint8)
        dec = decide(mask, None, self.rule)  # area rules only: a ground-truth mask is certain
        raw = mask_center(mask) if dec.found else None
        if raw is not None and self.noise_px > 0:
            n = self.rng.normal(0.0, self.noise_px, 2)
            raw = (raw[0] + float(n[0]), raw[1] + float(n[1]))
        center = self.filter.update(raw)
        return Detection(raw is not None, center, raw, mask, dec.area, time.perf_counter() - t0,
                         dec.reason)


def make_detector(kind: str, model_path: str | None = None, rig=None, threads: int | None = None,
                  window: int = 4, noise_px: float = 0.0, seed: int = 0,
                  max_area: float | None = None, tta: str = "none", fov="auto",
                  backend: str = "auto", precision: str = "auto"):
    """Build ``onnx`` (deploy.LumenDetector, imported lazily), ``oracle`` (needs the rig's mask)
    or ``darkest`` (deploy.darkest, the dark-region baseline).
    ``max_area``: the "no lumen" area rule (fraction of the frame; None = deploy.decision's
    default); ``model_path`` may be ``reference`` (models/reference/); ``tta``: the onnx
    detector's flip test-time augmentation (none | hflip | hvflip); ``fov``: the onnx detector's
    field of view (``auto``, None or a circle/octagon dict in px; a hardware rig's rig.camera.fov);
    ``backend``/``precision``: the onnx detector's runtime (auto = the fastest that passed parity)."""
    if kind == "onnx":
        if not model_path:
            raise ValueError("detector=onnx needs model_path=PATH (an exported model.onnx or its folder)")

        rule = None if max_area is None else {"max_area": float(max_area)}
        return LumenDetector(str(model_path), threads=threads, decision=rule, tta=str(tta), fov=fov,
                             backend=str(backend), precision=str(precision))
    if kind == "darkest":  # the classical dark-region baseline (deploy.darkest), no model

        return DarkestRegionDetector(window=window)
    if kind == "oracle":
        source = getattr(rig, "ground_truth_mask", None)
        if source is None:
            raise ValueError(f"detector=oracle needs a rig with ground truth (rig={type(rig).__name__})")
        return OracleDetector(source, window=window, noise_px=noise_px, seed=seed,
                              max_area=max_area)
    raise ValueError(f"detector: expected 'onnx', 'oracle' or 'darkest', got {kind!r}")


def runtime_of(cfg) -> dict:
    """The onnx detector's ``backend`` and ``precision`` from a servo config (configs/servo.yaml)."""
    return {"backend": str(cfg.get("backend") or "auto"), "precision": str(cfg.get("precision") or "auto")}
