"""Per-trial metrics of the simulated experiments, from the trial's files alone: the loop
telemetry (``telemetry/<trial>.csv``) and the 40 Hz tracker record (``<trial>.tracker.csv``,
servo.rigs.tracker_record, with the sim's ground truth), plus the phantom's geometry. ``servo.experiments.bench`` (the runs) and ``servo.analysis.report``
(``task=report``) both use them, so a report reproduces the experiment's rows exactly."""

from __future__ import annotations

import numpy as np

from servo.analysis.metrics import navigation_metrics, step_response
from servo.analysis.tracked_metrics import tracked_navigation_metrics
from servo.loop.types import State
from servo.rigs.simulated import WORLD_COUNTERS
from servo.world.phantom import paper_phantom
from servo.world.robot import RobotParams

#: Tolerance (mm) of the wall bound e <= radius - robot_radius + indentation.
BOUND_TOL_MM = 0.05

#: Per-trial metrics summarised in the tables (centring, navigation).
CENTERING_KEYS = ("sse", "rt", "st", "os_x", "os_y", "os_x_rho", "os_y_rho")
NAVIGATION_KEYS = ("ct", "mae", "maxae", "ldlj", "ldlj_paper", "sparc", "np_count", "np_per_m",
                   "contacts", "contact_time_s", "max_indent_mm", "max_force_n")


def wall_check(track: dict | None, tel: dict, radius: float, robot_radius: float) -> dict:
    """Worst row of the wall bound e <= radius - robot_radius + indent over the tracker record
    (if any) and the telemetry rows with the tip in the phantom (z >= 0); in front of the face
    the tracker's bound_mm is the face penetration beyond the indentation."""
    b = np.asarray((track or {}).get("bound_mm", []), dtype=float)
    b = b[np.isfinite(b)]
    worst = float(np.max(b)) if b.size else float("nan")
    z = np.asarray(tel.get("tip_z", []), dtype=float)
    e = np.asarray(tel.get("e_mm", []), dtype=float)
    ind = np.asarray(tel.get("indent_mm", np.zeros_like(e)), dtype=float)
    inside = np.isfinite(e) & np.isfinite(z) & (z >= 0)
    if inside.any():
        w_tel = float(np.max(e[inside] - (radius - robot_radius + ind[inside])))
        worst = w_tel if not np.isfinite(worst) else max(worst, w_tel)
    return {"worst_bound_mm": worst, "bound_ok": bool(worst <= BOUND_TOL_MM)}


def wall_bound_summary(rows: list[dict]) -> dict:
    """results.json ``wall_bound``: the worst row over the trials and whether the bound holds."""
    finite = [r["worst_bound_mm"] for r in rows  # null: a results.json value that was NaN
              if isinstance(r.get("worst_bound_mm"), (int, float))
              and np.isfinite(r["worst_bound_mm"])]
    worst = max(finite) if finite else float("nan")
    return {"worst_mm": worst,
            "trial": next((r["trial"] for r in rows if r.get("worst_bound_mm") == worst), None),
            "tol_mm": BOUND_TOL_MM, "ok": bool(worst <= BOUND_TOL_MM)}


def centering_metrics(tel: dict) -> dict:
    keep = np.array([s not in ("CALIBRATE",) for s in tel["state"]]) & np.isfinite(tel["rho"])
    if not keep.any():  # the lumen never detected after calibration (e.g. lost at the start)
        raise ValueError("centring metrics: no row with a detected centre after calibration")
    t = np.asarray(tel["t"], dtype=float)[keep]
    m = step_response(t - t[0], np.asarray(tel["rx"])[keep], np.asarray(tel["ry"])[keep],
                      np.asarray(tel["rho"])[keep])
    m["rho0_px"] = float(np.asarray(tel["rho"])[keep][0])
    return m


def sim_geometry(rig_cfg: dict, path: str) -> dict:
    """The phantom geometry ``trial_metrics`` needs for a sim trial on ``path``, from the rig
    config alone (as servo.rigs.simulated.build_sim_rig builds it): the centreline (400 points, the
    opening to the goal plane), the lumen radius and the robot radius (mm)."""
    goal = rig_cfg.get("goal_mm", 130.0)
    ph = paper_phantom(str(path))
    return {"centerline": ph.centerline_points(400, 0.0, 130.0 if goal is None else float(goal)),
            "radius_mm": float(ph.radius_mm),
            "robot_radius_mm": float(RobotParams.from_dict(dict(rig_cfg.get("robot") or {}))
                                     .robot_radius_mm)}


def _track_counts(track: dict) -> dict:
    """The world counters as far as the 40 Hz tracker record shows them (for trials recorded
    before the telemetry carried the world's own counts)."""
    t = np.asarray(track["t"], dtype=float)
    c = np.asarray(track["contact"], dtype=float) > 0.5
    dt = float(np.median(np.diff(t))) if t.size > 1 else 0.0
    return {"contacts": int(np.sum(c[1:] & ~c[:-1]) + (1 if c.size and c[0] else 0)),
            "contact_time_s": float(np.sum(c) * dt),
            "max_indent_mm": float(np.nanmax(track["indent_mm"])) if t.size else float("nan"),
            "max_force_n": float(np.nanmax(track["contact_force_n"])) if t.size else float("nan")}


def trial_metrics(task: str, tel: dict, track: dict | None, *, centerline, radius_mm: float,
                  robot_radius_mm: float, lowpass_hz: float | None) -> dict:
    """The metrics of one sim trial, from its files alone: ``tel`` (read_telemetry of
    telemetry/<trial>.csv) and ``track`` (servo.rigs.tracker_record.read_record of
    <trial>.tracker.csv, or None), plus the phantom geometry (``sim_geometry``) and the
    low-pass of the record (tracker_metrics.lowpass_hz). The one recipe of run_trial and
    task=report.

    - world counters (servo.rigs.simulated.WORLD_COUNTERS: contacts, contact_time_s, max_indent_mm,
      max_force_n, stall_steps): the telemetry's last row, i.e. the world's own counts at the
      physics step; for files recorded before the telemetry carried them, from the tracker
      record (40 Hz), listed in ``counts_from_track``;
    - the wall bound (``wall_check``): worst_bound_mm, bound_ok;
    - centring: ``centering_metrics`` of the loop rows;
    - navigation: the measured tip of the tracker record through the rigs' own pipeline
      (servo.analysis.tracked_metrics.tracked_navigation_metrics, low-passed; ``tip_source``
      "track"; a trial without one: the loop rows' true tip, "telemetry") against
      ``centerline``, and success (the last row DONE with ``end: goal reached``).
    A metric that cannot be computed gives ``metrics_error`` (the rest of the row stays)."""
    out: dict = {}
    for k in WORLD_COUNTERS:
        v = tel.get(k) or [float("nan")]
        if isinstance(v[-1], float) and np.isfinite(v[-1]):
            out[k] = int(v[-1]) if k in ("contacts", "stall_steps") else float(v[-1])
    have_track = track is not None and len(track["t"]) > 0
    missing = [k for k in WORLD_COUNTERS if k not in out]
    if missing and have_track:
        from_track = {k: v for k, v in _track_counts(track).items() if k in missing}
        out.update(from_track)
        if from_track:
            out["counts_from_track"] = sorted(from_track)
    out.update(wall_check(track, tel, radius_mm, robot_radius_mm))
    try:
        if task == "centering":
            out.update(centering_metrics(tel))
        else:
            if have_track:
                m = tracked_navigation_metrics(track, float(tel["t"][-1]), centerline, lowpass_hz)
                out["tip_source"] = "track"
            else:
                tip = np.stack([tel["tip_x"], tel["tip_y"], tel["tip_z"]], axis=1)[:-1]
                m = navigation_metrics(tel["t"][:-1], tip, centerline, tel["state"][:-1],
                                       tel["contact"][:-1])
                out["tip_source"] = "telemetry"
            for k in ("contacts", "contact_time_s"):   # the world counts them (above)
                if k in out:
                    m.pop(k, None)
            out.update(m)
            out["success"] = (str(tel["state"][-1]) == State.DONE.value
                              and str(tel["event"][-1]) == "end: goal reached")
    except ValueError as e:
        out["metrics_error"] = str(e)
    return out


def summarise(rows: list[dict], keys) -> dict:
    out = {"n": len(rows)}
    if rows and "success" in rows[0]:
        out["success"] = float(np.mean([bool(r.get("success")) for r in rows]))
    for k in keys:
        v = np.array([r.get(k, np.nan) for r in rows], dtype=float)
        v = v[np.isfinite(v)]
        out[k] = {"mean": float(v.mean()) if v.size else None,
                  "std": float(v.std(ddof=1)) if v.size > 1 else (0.0 if v.size else None),
                  "n": int(v.size)}
    return out
