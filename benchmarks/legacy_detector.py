"""The detector's update() as it was before the speed work (issue 23), for same-run speed ratios
(benchmarks/detector.py) and the parity test of the fast paths
(tests/export/test_export_detector_paths.py): the probability map resized to the camera size,
thresholded, small components removed, the FOV applied, then deploy.decision's rule and the
centre at camera resolution, with fresh arrays every frame. No rule 0 (no_fov, uniform): the
frame always reaches the network. Not a deployment path: deploy.LumenDetector has "camera" and
"network" only."""

from __future__ import annotations

import time

import cv2
import numpy as np

from deploy import LumenDetector
from deploy.center import mask_center, remove_small_components
from deploy.decision import decide
from deploy.detector import Detection
from deploy.preprocess import check_frame, preprocess_frame


class LegacyDetector(LumenDetector):
    """deploy.LumenDetector with the original update(); ``runtime_label`` says post=legacy."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.postprocess = "legacy"

    def update(self, frame_bgr: np.ndarray) -> Detection:
        """Push one camera frame (BGR uint8 HxWx3) and detect the lumen in it, the old way."""
        t0 = time.perf_counter()
        check_frame(frame_bgr, "LegacyDetector.update frame")
        frame_bgr = np.ascontiguousarray(frame_bgr)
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
        dec = decide(mask, prob, self.rule)
        raw = mask_center(mask) if dec.found else None
        center = self._filter.update(raw)
        return Detection(found=raw is not None, center=center, raw_center=raw, mask=mask,
                         area=dec.area, latency_s=time.perf_counter() - t0,
                         reason=dec.reason if raw is not None or not dec.found else "empty")


def make_detector(folder, postprocess: str = "camera", **kwargs) -> LumenDetector:
    """A LumenDetector, or the LegacyDetector for ``postprocess="legacy"``."""
    if postprocess == "legacy":
        return LegacyDetector(folder, **kwargs)
    return LumenDetector(folder, postprocess=postprocess, **kwargs)
