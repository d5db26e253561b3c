"""LumenDetector: camera frame (BGR uint8) -> lumen mask and centre (onnxruntime or OpenVINO)."""

from __future__ import annotations

import os
import time
from dataclasses import dataclass

import cv2
import numpy as np

from deploy import backends
from deploy.centre import CentreFilter, mask_centre, remove_small_components
from deploy.decision import DecisionRule, decide
from deploy.fov import make_fov_tracker
from deploy.manifest import ManifestError, check_io, check_metadata, load_model_manifest
from deploy.preprocess import check_frame, preprocess_frame
from deploy.reference import resolve_model_path
from deploy.window import FrameWindow


@dataclass(frozen=True)
class Detection:
    """One detection. Pixels are camera pixels (x right, y down); never NaN.

    found: a lumen was segmented and passed deploy.decision's rule; center: filtered centre
    (moving average) or None; raw_center: this frame's centre or None (None when not found);
    mask: uint8 {0,1} HxW (camera size, also when rejected); area: mask fraction of the image in
    [0, 1]; latency_s: wall time of update() in s; reason: "ok" or why no lumen
    (deploy.decision.REASONS: "empty", "too_large", "non_finite", "low_confidence").
    """

    found: bool
    center: tuple[float, float] | None
    raw_center: tuple[float, float] | None
    mask: np.ndarray
    area: float
    latency_s: float
    reason: str = "ok"


class LumenDetector:
    """Finds the lumen centre in camera frames with an exported model folder (model.onnx +
    manifest.json).

    threads: onnxruntime intra-op threads (None -> 1, leaving a core to the controller);
    threshold: probability threshold (None -> the manifest's); min_area: drop mask components
    smaller than this fraction of the image (0 = keep all); window/method: centre smoothing over
    the last ``window`` found centres ("mean" as in the paper, or "median"); decision: the
    "no lumen" rule (deploy.decision.DecisionRule or a mapping of its keys; None = defaults);
    fov: the field of view, outside which nothing is lumen ("auto": detected per video, see
    deploy.fov; a camera config entry {"kind": "circle"|"octagon", "cx", "cy", "r"}; None: off).
    ``model_path`` may be ``"reference"`` (the shipped model under models/reference/).
    backend: auto | onnxruntime | openvino; precision: auto | fp32 | bf16 | int8 (see
    deploy.backends). Only runtimes whose parity check passed at export (the manifest's
    ``checks``) are used; ``auto`` takes the fastest of them this machine runs, falling back
    (logged on the ``deploy`` logger) when one fails to load. ``runtime`` says which was picked.
    """

    def __init__(self, model_path: str | os.PathLike, threads: int | None = None,
                 threshold: float | None = None, min_area: float = 0.0, window: int = 4,
                 method: str = "mean", providers: list[str] | None = None,
                 decision: DecisionRule | dict | None = None,
                 fov: str | dict | None = "auto",
                 backend: str = "auto", precision: str = "auto") -> None:
        self.rule = decision if isinstance(decision, DecisionRule) else DecisionRule.from_dict(decision)
        self.onnx_path, self.manifest = load_model_manifest(resolve_model_path(model_path))
        m = self.manifest
        self.threads = 1 if threads is None else int(threads)
        if self.threads < 1:
            raise ValueError(f"LumenDetector: threads = {threads}, expected >= 1")
        self.session, self.choice = self._open(backend, precision, providers)
        self.T = m["T"]
        self.size = (m["height"], m["width"])
        self.threshold = float(m["threshold"] if threshold is None else threshold)
        if not 0.0 < self.threshold < 1.0:
            raise ValueError(f"LumenDetector: threshold {self.threshold}, expected in (0, 1)")
        if not 0.0 <= min_area < 1.0:
            raise ValueError(f"LumenDetector: min_area {min_area}, expected a fraction in [0, 1)")
        self.min_area = float(min_area)
        self._window = FrameWindow(self.T, (3, *self.size))
        self._filter = CentreFilter(window, method)
        self._fov = make_fov_tracker(fov)
        self._warm_up()

    def _open(self, backend: str, precision: str,
              providers: list[str] | None) -> tuple[backends.Session, backends.Choice]:
        """The session of the fastest usable runtime (see deploy.backends), checked against the
        manifest (sha256 of a variant file, graph inputs/outputs, ONNX metadata)."""
        m, folder = self.manifest, self.onnx_path.parent
        rows = backends.candidates(m, folder, backend, precision)
        checks = backends.manifest_checks(m)
        errors = []
        for k, path, _ in rows:
            b, p = k.split("/")
            where = str(path)
            try:
                if path.resolve() != self.onnx_path.resolve():
                    backends.verify_file(path, checks[k], str(self.onnx_path.parent))
                s = backends.open_session(path, b, p, self.threads, providers)
                check_io(s.inputs(), s.outputs(), m, where)
                check_metadata(s.metadata(), dict(m, precision=checks[k].get(
                    "file_precision", m["precision"])), where)
            except ManifestError as e:
                if backend != "auto" and precision != "auto" or len(rows) == 1:
                    raise
                errors.append(f"{k}: {e}")
                backends.log.warning("LumenDetector: %s unusable (%s); trying the next", k, e)
                continue
            auto = "auto" in (backend, precision)
            why = (f"fastest passed runtime here (backend={backend}, precision={precision})"
                   if auto else "requested") + (f"; skipped {errors}" if errors else "")
            backends.log.info("LumenDetector: %s (%s)", k, why)
            return s, backends.Choice(b, p, path, why)
        raise ManifestError(f"{folder}: no runtime could be opened: {errors}")

    @property
    def runtime(self) -> str:
        """The runtime in use, 'backend/precision' (e.g. 'openvino/bf16')."""
        return self.choice.name

    def _warm_up(self) -> None:
        x = np.zeros((1, self.T, 3, *self.size), dtype=np.float32)
        for _ in range(2):
            self.session.run(x)

    def reset(self) -> None:
        """Forget the frame window and the centre history (e.g. at the start of a new video)."""
        self._window.reset()
        self._filter.reset()
        self._fov.reset()

    def predict(self, window: np.ndarray) -> np.ndarray:
        """Run the network on a float32 [N, T, 3, H, W] window -> probabilities [N, 1, H, W]."""
        return self.session.run(window)

    def update(self, frame_bgr: np.ndarray) -> Detection:
        """Push one camera frame (BGR uint8 HxWx3, any size) and detect the lumen in it."""
        t0 = time.perf_counter()
        try:
            check_frame(frame_bgr, "LumenDetector.update frame")
        except ValueError as e:
            raise ValueError(f"{e} (OpenCV BGR uint8 image expected)") from None
        frame_bgr = np.ascontiguousarray(frame_bgr)  # e.g. an RGB->BGR [..., ::-1] view
        h, w = frame_bgr.shape[:2]
        x = self._window.push(preprocess_frame(frame_bgr, self.size))
        prob = self.predict(x)[0, 0]
        if not np.all(np.isfinite(prob)):
            mask = np.zeros((h, w), dtype=np.uint8)
        else:
            if prob.shape != (h, w):
                prob = cv2.resize(prob.astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR)
            mask = (prob >= self.threshold).astype(np.uint8)
            if self.min_area > 0.0:
                mask = remove_small_components(mask, int(round(self.min_area * h * w)))
        mask = self._fov.apply(frame_bgr, mask)  # the black border around the FOV is never lumen
        dec = decide(mask, prob, self.rule)  # the "no lumen" rule (deploy/decision.py)
        raw = mask_centre(mask) if dec.found else None
        centre = self._filter.update(raw)
        return Detection(found=raw is not None, center=centre, raw_center=raw, mask=mask,
                         area=dec.area, latency_s=time.perf_counter() - t0,
                         reason=dec.reason if raw is not None or not dec.found else "empty")
