"""Metrics of a hardware/HIL trial: the tracker record (``telemetry/<trial>.tracker.csv``),
wall contacts from a 0/1 column, the low-pass of the EM samples, and ``rig_trial_metrics``
(used by the rig experiments and by ``task=report``)."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from deploy.plumbing.fileio import atomic_path
from servo.analysis.report_inputs import read_csv_columns
from servo.loop.types import State

#: Columns of the rig's tracker record: t (s), tracker frame (mm), registered mould frame (mm).
TRACKER_COLUMNS = ["t", "x_trk", "y_trk", "z_trk", "x", "y", "z"]


def read_tracker_csv(path: Path) -> dict[str, np.ndarray]:
    """A tracker record (TRACKER_COLUMNS, all numbers); ValueError naming the file and line."""
    tel = read_csv_columns(Path(path), required=tuple(TRACKER_COLUMNS), text=(), min_rows=0)
    return {k: np.asarray(v, dtype=float) for k, v in tel.items()}


def write_tracker_csv(path: Path, samples: list, t0: float, entry: dict | None) -> None:
    rows = []
    for t, x, y, z in samples:
        p = np.array([x, y, z])
        m = p if entry is None else np.asarray(entry["R"]) @ p + np.asarray(entry["t"])
        rows.append([f"{t - t0:.6g}", *(f"{v:.6g}" for v in p), *(f"{v:.6g}" for v in m)])
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(TRACKER_COLUMNS)
        w.writerows(rows)


def count_contacts(contact, dt: float) -> dict:
    """Wall contacts (rising edges) and contact time (s) from a 0/1 column at the control rate."""
    c = np.asarray(contact, dtype=float)
    c = c[np.isfinite(c)] > 0.5
    if c.size == 0:
        return {}
    return {"contacts": int(np.sum(c[1:] & ~c[:-1]) + (1 if c[0] else 0)),
            "contact_time_s": float(np.sum(c) * dt)}


def lowpass(t: np.ndarray, p: np.ndarray, cutoff_hz: float | None) -> np.ndarray:
    """Zero-phase 2nd-order Butterworth low-pass (scipy filtfilt) of positions (N, 3) sampled at t."""
    if cutoff_hz is None or len(t) < 16:
        return p
    from scipy.signal import butter, filtfilt

    fs = 1.0 / float(np.median(np.diff(t)))
    if not cutoff_hz < fs / 2:
        return p
    b, a = butter(2, cutoff_hz / (fs / 2))
    return filtfilt(b, a, p, axis=0)


def rig_trial_metrics(task: str, tel: dict, trk: dict | None, centerline: np.ndarray | None,
                      lowpass_hz: float | None = 2.0) -> dict:
    """Metrics of one hardware/HIL trial from its telemetry (and tracker samples, navigation).

    Centring: as in sim, from the detected centre (servo.analysis.trial_metrics.centering_metrics).
    Navigation: from the registered tracker samples (mould frame) between the loop's first and
    last row, low-passed at ``lowpass_hz`` (rig_metrics.lowpass_hz; ours: the raw EM noise of
    0.28 mm at 40 Hz would dominate the speed profile): servo.analysis.metrics.navigation_metrics against the
    path model; success = DONE by the
    goal; contacts from the telemetry's ``contact`` column when the rig has one (HIL only).
    """
    from servo.analysis.metrics import navigation_metrics
    from servo.analysis.trial_metrics import centering_metrics

    states = tel["state"]
    out: dict = {}
    if task == "centering":
        out.update(centering_metrics(tel))
        return out
    ev = str(tel.get("event", [""])[-1])
    out["success"] = states[-1] == State.DONE.value and ev == "end: goal reached"
    if trk is None or centerline is None:
        raise ValueError("navigation metrics need the tracker samples and the registered path")
    t_end = float(tel["t"][-1])
    sel = (trk["t"] >= 0.0) & (trk["t"] <= t_end + 1e-9)
    p = np.stack([trk["x"], trk["y"], trk["z"]], axis=1)[sel]
    p = lowpass(trk["t"][sel], p, lowpass_hz)
    out.update(navigation_metrics(trk["t"][sel], p, centerline))
    if "contact" in tel:
        t = np.asarray(tel["t"], float)
        dt = float(np.median(np.diff(t))) if t.size > 1 else 0.1
        out.update(count_contacts(tel["contact"][:-1], dt))
    return out
