"""The one navigation-metric pipeline of a tracker record (sim, HIL and hardware alike).

The registered tip (``x``, ``y``, ``z`` of servo.rigs.tracker_record) between the trial's start
(t = 0) and its last telemetry row, low-passed (zero-phase Butterworth of order 2 at
``tracker_metrics.lowpass_hz``, 2 Hz; ours: the EM noise of 0.28 mm per axis at 40 Hz would
dominate the speed profile), then servo.analysis.metrics.navigation_metrics against the path's
centreline: e_z, MAE, MaxAE, CT, both LDLJ readings, SPARC and both NP readings. The sim and the
rigs call this one function with the same arguments, so the same record gives the same metrics.
"""

from __future__ import annotations

import numpy as np

from servo.analysis.metrics import navigation_metrics

#: Fewer samples than this are used raw (filtfilt needs a run-in of 3 x the filter order).
MIN_FILTER_SAMPLES = 16


def lowpass(t: np.ndarray, p: np.ndarray, cutoff_hz: float | None) -> np.ndarray:
    """Zero-phase 2nd-order Butterworth low-pass (scipy filtfilt) of positions (N, 3) sampled at
    t (s); ``cutoff_hz`` None: the raw samples. A cut-off at or above the Nyquist rate is an
    error (servo.loop.validate refuses it before a run)."""
    if cutoff_hz is None or len(t) < MIN_FILTER_SAMPLES:
        return p
    from scipy.signal import butter, filtfilt

    fs = 1.0 / float(np.median(np.diff(t)))
    if not 0 < cutoff_hz < fs / 2 * (1 - 1e-6):      # (fs from float sample times)
        raise ValueError(f"tracker_metrics.lowpass_hz={cutoff_hz}: expected a value in (0, "
                         f"{fs / 2:g}) Hz, below the Nyquist rate of the {fs:g} Hz record")
    b, a = butter(2, cutoff_hz / (fs / 2))
    return filtfilt(b, a, p, axis=0)


def tracked_navigation_metrics(trk: dict, t_end: float, centerline: np.ndarray,
                               lowpass_hz: float | None) -> dict:
    """navigation_metrics of the registered tip of the record ``trk`` (servo.rigs.tracker_record
    .read_record) for t in [0, t_end] s, low-passed at ``lowpass_hz``; adds ``lowpass_hz`` and
    ``tracker_samples``."""
    t = np.asarray(trk["t"], dtype=float)
    sel = (t >= 0.0) & (t <= float(t_end) + 1e-9)
    p = np.stack([trk["x"], trk["y"], trk["z"]], axis=1)[sel]
    p = lowpass(t[sel], p, lowpass_hz)
    out = navigation_metrics(t[sel], p, centerline)
    out.update(lowpass_hz=lowpass_hz, tracker_samples=int(np.sum(sel)))
    return out
