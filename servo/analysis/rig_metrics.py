"""Metrics of a hardware/HIL trial: wall contacts from a 0/1 telemetry column and
``rig_trial_metrics`` (used by the rig experiments and by ``task=report``); the navigation
metrics are the one pipeline of the tracker record (servo.analysis.tracked_metrics), as in sim."""

from __future__ import annotations

import numpy as np

from servo.analysis.tracked_metrics import tracked_navigation_metrics
from servo.analysis.trial_metrics import centering_metrics
from servo.loop.types import State


def count_contacts(contact, dt: float) -> dict:
    """Wall contacts (rising edges) and contact time (s) from a 0/1 column at the control rate."""
    c = np.asarray(contact, dtype=float)
    c = c[np.isfinite(c)] > 0.5
    if c.size == 0:
        return {}
    return {"contacts": int(np.sum(c[1:] & ~c[:-1]) + (1 if c[0] else 0)),
            "contact_time_s": float(np.sum(c) * dt)}


def rig_trial_metrics(task: str, tel: dict, trk: dict | None, centerline: np.ndarray | None,
                      lowpass_hz: float | None = 2.0) -> dict:
    """Metrics of one hardware/HIL trial from its telemetry (and tracker samples, navigation).

    Centring: as in sim, from the detected centre (servo.analysis.trial_metrics.centering_metrics).
    Navigation: the tracker record ``trk`` (servo.rigs.tracker_record.read_record) through
    servo.analysis.tracked_metrics.tracked_navigation_metrics (low-passed at ``lowpass_hz``,
    tracker_metrics.lowpass_hz) against the path model, as in sim; success = DONE by the goal;
    contacts from the telemetry's ``contact`` column when the rig has one (HIL only).
    """
    states = tel["state"]
    out: dict = {}
    if task == "centering":
        out.update(centering_metrics(tel))
        return out
    ev = str(tel.get("event", [""])[-1])
    out["success"] = states[-1] == State.DONE.value and ev == "end: goal reached"
    if trk is None or centerline is None:
        raise ValueError("navigation metrics need the tracker samples and the registered path")
    out.update(tracked_navigation_metrics(trk, float(tel["t"][-1]), centerline, lowpass_hz))
    if "contact" in tel:
        t = np.asarray(tel["t"], float)
        dt = float(np.median(np.diff(t))) if t.size > 1 else 0.1
        out.update(count_contacts(tel["contact"][:-1], dt))
    return out
