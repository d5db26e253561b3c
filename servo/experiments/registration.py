"""``task=register``: the EM tracker registered to the mould, as the paper does it.

The paper (System Validation): "Calibration of the EM tracking system was done before each
experiment by measuring the eight corners of the 3D-printed molds of which has known dimensions.
The orientation of the theoretical ground-truth path was then registered to the EM tracking system
reference frame using Iterative Closest Points algorithm."

Ours, step by step:
1. the operator touches the eight corners of the mould (configs/mould/<path>.yaml) with the
   tracked pointer, corner by corner; each corner is the mean of ``samples_per_corner`` tracker
   samples;
2. Kabsch/SVD (scipy Rotation.align_vectors) of the corners gives the initial mould-from-tracker
   transform;
3. points recorded along the lumen (the pointer traced along it) are fitted to the path model by
   ICP (scipy KDTree nearest neighbours on the model centreline, 0.1 mm apart). Our choice: the
   eight corner correspondences stay in every ICP fit (weight ``corner_weight`` each, default
   n_trace / 8 so corners and trace weigh the same), because a straight path alone does not fix the
   rotation about, or the translation along, its own axis;
4. a fit whose corner residual RMS exceeds ``max_corner_rms_mm`` or whose trace residual RMS
   exceeds ``max_trace_rms_mm`` is refused (exit 1, registration.refused.json written instead).

registration.json holds one entry per path (each mould is registered when it is mounted):
``paths.<P>`` = {R, t (x_mould = R x_tracker + t, mm), corners [{name, model_mm, measured_mm,
residual_mm}], corner_rms_mm, trace {n, rms_mm, iterations}, goal_mm, mould, time}.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import yaml

from deploy.plumbing.config import CONFIG_DIR
from deploy.plumbing.fileio import write_json_atomic
from servo.experiments.operator import make_operator
from servo.loop.run import build_rig
from servo.rigs.base import RigFault
from servo.world.phantom import paper_phantom


class RegistrationRefused(RuntimeError):
    """The fit is worse than the documented limits; nothing was written to registration.json."""

    exit_code = 1  # deploy/plumbing/commands.py


def load_mould(path_id: str, mould_file: str | None = None) -> dict:
    """Mould geometry {path, goal_mm, corners (8, 3) mm, names, file}; a clear error if malformed."""
    f = Path(mould_file) if mould_file else CONFIG_DIR / "mould" / f"{path_id}.yaml"
    if not f.is_file():
        raise FileNotFoundError(f"register.mould: no mould file {f} (expected a YAML with corners_mm)")
    d = yaml.safe_load(f.read_text()) or {}
    c = np.asarray(d.get("corners_mm", []), dtype=float)
    if c.shape != (8, 3) or not np.all(np.isfinite(c)):
        raise ValueError(f"{f}: corners_mm must be 8 rows of [x, y, z] mm, got shape {c.shape}")
    names = list(d.get("corner_names") or [f"corner {i + 1}" for i in range(8)])
    if len(names) != 8:
        raise ValueError(f"{f}: corner_names must have 8 names, got {len(names)}")
    return {"path": str(d.get("path", path_id)), "goal_mm": float(d.get("goal_mm", 130.0)),
            "corners": c, "names": names, "file": str(f)}


def path_model(path_id: str, goal_mm: float, spacing_mm: float = 0.1) -> np.ndarray:
    """The theoretical centreline (n, 3) mm in the mould frame, from the opening to the goal plane."""
    ph = paper_phantom(path_id)
    n = max(2, int(round(goal_mm / spacing_mm)) + 1)
    return ph.centerline_points(n, 0.0, goal_mm)


def kabsch(model: np.ndarray, measured: np.ndarray, weights=None) -> tuple[np.ndarray, np.ndarray]:
    """R, t minimising sum w |model - (R measured + t)|^2 (scipy Rotation.align_vectors)."""
    from scipy.spatial.transform import Rotation

    a, b = np.asarray(model, float), np.asarray(measured, float)
    w = np.ones(len(a)) if weights is None else np.asarray(weights, float)
    ca, cb = np.average(a, axis=0, weights=w), np.average(b, axis=0, weights=w)
    rot, _ = Rotation.align_vectors(a - ca, b - cb, weights=w)
    R = rot.as_matrix()
    return R, ca - R @ cb


def fit(corners_model, corners_meas, trace_meas, centerline, corner_weight: float | None = None,
        max_iter: int = 50, reject_mm: float = 5.0, tol_mm: float = 1e-5) -> dict:
    """Kabsch on the corners, then ICP of the trace to the centreline with the corners kept."""
    from scipy.spatial import KDTree

    cm, ce = np.asarray(corners_model, float), np.asarray(corners_meas, float)
    tr = np.asarray(trace_meas, float).reshape(-1, 3)
    R, t = kabsch(cm, ce)
    R0, t0 = R.copy(), t.copy()
    tree = KDTree(centerline)
    cw = float(corner_weight) if corner_weight is not None else max(1.0, len(tr) / 8.0)
    it, d, keep = 0, np.zeros(0), np.zeros(0, bool)
    while it < max_iter and len(tr):
        it += 1
        d, idx = tree.query(tr @ R.T + t)
        keep = d <= reject_mm
        A = np.vstack([cm, centerline[idx[keep]]])
        B = np.vstack([ce, tr[keep]])
        w = np.concatenate([np.full(len(cm), cw), np.ones(int(keep.sum()))])
        R1, t1 = kabsch(A, B, w)
        probe = np.vstack([cm, centerline[:: max(1, len(centerline) // 50)]])
        change = float(np.max(np.linalg.norm((probe - t1) @ R1 - (probe - t) @ R, axis=1)))
        R, t = R1, t1
        if change < tol_mm:
            break
    if len(tr):
        d, _ = tree.query(tr @ R.T + t)
        keep = d <= reject_mm
    res = np.linalg.norm(ce @ R.T + t - cm, axis=1)
    res0 = np.linalg.norm(ce @ R0.T + t0 - cm, axis=1)
    return {"R": R, "t": t, "corner_residuals_mm": res,
            "corner_rms_mm": float(np.sqrt(np.mean(res**2))),
            "kabsch_corner_rms_mm": float(np.sqrt(np.mean(res0**2))),
            "trace_rms_mm": float(np.sqrt(np.mean(d[keep] ** 2))) if keep.any() else float("nan"),
            "trace_n": int(keep.sum()), "trace_rejected": int((~keep).sum()) if len(tr) else 0,
            "iterations": it, "corner_weight": cw}


def transform_error_rms(R, t, R_true, t_true, points_model) -> float:
    """RMS (mm) over model points x of |T_est(T_true^-1 x) - x|: how well the fit maps the
    tracker frame to the mould frame, compared with the true mould-from-tracker transform."""
    x = np.asarray(points_model, float)
    x_tr = x @ np.asarray(R_true).T + np.asarray(t_true)    # the same points in the tracker frame
    err = x_tr @ np.asarray(R).T + np.asarray(t) - x
    return float(np.sqrt(np.mean(np.sum(err**2, axis=1))))


def _positions(tool, clock, n: int, rate_hz: float) -> list:
    """The tool's positions at ``n`` tracker periods from now, one per period (a period in which
    the tracker does not see the tool gives none)."""
    pts = []
    t0 = clock.now()
    for k in range(n):
        pose = tool.pose()
        if pose is not None:
            pts.append(pose[0])
        clock.sleep_until(t0 + (k + 1) / rate_hz)
    return pts


def _sample(tool, clock, n: int, rate_hz: float, what: str) -> np.ndarray:
    """``n`` tracker positions, one per tracker period, after one period of settling (a sample
    refreshed before the tool came to rest is never used)."""
    clock.sleep_until(clock.now() + 1.0 / rate_hz)
    pts = _positions(tool, clock, n, rate_hz)
    if len(pts) < max(1, n // 2):
        raise RigFault(f"the tracker saw the pointer in {len(pts)} of {n} samples at {what}: "
                       f"check the tool is in the field")
    return np.asarray(pts)


def pointer_tool(rig, plain: dict):
    """The tracker wrapper for the pointer tool (a copy of the rig's with another tool index)."""
    import copy

    if getattr(rig, "tracker", None) is None:
        raise ValueError("task=register needs the EM tracker: set rig.tracker.enabled=true")
    tool = copy.copy(rig.tracker)
    rcfg = plain["rig"].get("tracker") or {}
    tool.tool = int(plain.get("register", {}).get("tool") if plain.get("register", {}).get("tool")
                    is not None else rcfg.get("pointer_tool", rig.tracker.tool))
    return tool


def register(plain: dict, rig, operator, log=print) -> dict:
    """Run the procedure on an open rig; returns the entry for registration.json (not written)."""
    reg = dict(plain["register"])
    path_id = str(plain["phantom_id"]).upper()
    mould = load_mould(path_id, reg.get("mould"))
    rate = float(plain["rig"]["tracker"]["rate_hz"])
    n_corner = int(reg["samples_per_corner"])
    tool = pointer_tool(rig, plain)
    clock = rig.clock
    operator.confirm(f"Registration of path {path_id}: mould {mould['file']} mounted, the pointer "
                     f"tool {tool.tool} in the field; 8 corners, then a trace along the lumen")
    measured = []
    for i, (name, c) in enumerate(zip(mould["names"], mould["corners"], strict=True)):
        operator.touch(f"corner {i + 1}/8 ({name})", c)
        pts = _sample(tool, clock, n_corner, rate, f"corner {i + 1}")
        measured.append(pts.mean(axis=0))
        log(f"corner {i + 1}/8 ({name}): {np.round(measured[-1], 2).tolist()} mm (tracker), "
            f"spread {float(np.linalg.norm(pts.std(axis=0))):.2f} mm over {len(pts)} samples")
    measured = np.asarray(measured)
    model = path_model(mould["path"], mould["goal_mm"])
    trace = []
    if hasattr(operator, "trace_points"):
        for _ in operator.trace_points(model):
            trace.append(_sample(tool, clock, 1, rate, "the lumen trace")[0])
    else:
        trace_s = float(reg["trace_s"])
        operator.confirm(f"Trace the lumen: after Enter, move the pointer slowly along the lumen "
                         f"centre from the opening to the goal end ({trace_s:.0f} s of recording)")
        trace = _positions(tool, clock, int(trace_s * rate), rate)
    operator.release()
    f = fit(mould["corners"], measured, np.asarray(trace), model, reg["corner_weight"],
            int(reg["icp_max_iter"]), float(reg["icp_reject_mm"]))
    entry = {"path": path_id, "model_path": mould["path"], "mould": mould["file"],
             "goal_mm": mould["goal_mm"], "R": f["R"].tolist(), "t": f["t"].tolist(),
             "convention": "x_mould = R @ x_tracker + t (mm)",
             "corners": [{"name": n, "model_mm": m.tolist(), "measured_mm": e.tolist(),
                          "residual_mm": float(r)}
                         for n, m, e, r in zip(mould["names"], mould["corners"], measured,
                                               f["corner_residuals_mm"], strict=True)],
             "corner_rms_mm": f["corner_rms_mm"], "kabsch_corner_rms_mm": f["kabsch_corner_rms_mm"],
             "trace": {"n": f["trace_n"], "rejected": f["trace_rejected"],
                       "rms_mm": f["trace_rms_mm"], "iterations": f["iterations"],
                       "corner_weight": f["corner_weight"]},
             "limits": {"max_corner_rms_mm": float(reg["max_corner_rms_mm"]),
                        "max_trace_rms_mm": float(reg["max_trace_rms_mm"])},
             "time": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "rig": plain["rig"]["kind"]}
    bench = getattr(rig, "bench", None)
    if bench is not None:   # HIL: the hidden transform is known, so say how well it was recovered
        Rt, tt = bench["R_tracker_world"], bench["t_tracker_world"]
        probe = np.vstack([mould["corners"], model])
        entry["hil_check"] = {"transform_error_rms_mm": transform_error_rms(f["R"], f["t"], Rt, tt, probe),
                              "tracker_noise_mm": float(bench["tracker_device"].noise)}
    return entry


def accepted(entry: dict) -> tuple[bool, str]:
    lim = entry["limits"]
    if not entry["corner_rms_mm"] <= lim["max_corner_rms_mm"]:
        return False, (f"corner residual RMS {entry['corner_rms_mm']:.2f} mm > "
                       f"register.max_corner_rms_mm {lim['max_corner_rms_mm']}")
    tr = entry["trace"]["rms_mm"]
    if tr == tr and not tr <= lim["max_trace_rms_mm"]:
        return False, f"lumen trace RMS {tr:.2f} mm > register.max_trace_rms_mm {lim['max_trace_rms_mm']}"
    return True, "ok"


def read_registration(path: str | Path) -> dict:
    """registration.json as {"paths": {P: entry}}; {"paths": {}} when the file does not exist."""
    import json

    p = Path(path)
    if not p.is_file():
        return {"paths": {}}
    d = json.loads(p.read_text())
    if not isinstance(d.get("paths"), dict):
        raise ValueError(f"{p}: expected {{'paths': {{P: entry}}}} (written by task=register)")
    return d


def registration_for(plain: dict, path_id: str) -> dict:
    """The accepted registration of ``path_id`` from ``registration=``; a clear error if missing."""
    f = plain.get("registration")
    entry = read_registration(f)["paths"].get(path_id) if f else None
    if entry is None:
        raise ValueError(f"registration={f}: no registration of path {path_id}; run "
                         f"lumenseg-servo task=register phantom_id={path_id} rig={plain['rig']['kind']} first")
    return entry


def run_register(plain: dict, log=print) -> dict:
    """``task=register``: open the rig, run the procedure, write or refuse the fit."""
    if plain["rig"]["kind"] not in ("hardware", "hil"):
        raise ValueError(f"task=register needs rig=hardware or rig=hil (the EM tracker), got "
                         f"rig={plain['rig']['kind']}")
    path_id = str(plain["phantom_id"]).upper()
    load_mould(path_id, plain["register"]["mould"])   # bad input before opening
    out = Path(plain["registration"])
    out.parent.mkdir(parents=True, exist_ok=True)
    rig = build_rig(plain, path_id)
    try:
        if getattr(rig, "tracker", None) is None:
            raise ValueError("task=register needs the EM tracker: set rig.tracker.enabled=true")
        rig.stop()
        entry = register(plain, rig, make_operator(plain, rig, log), log)
    finally:
        close = getattr(rig, "close", None)
        if callable(close):
            close()
    ok, why = accepted(entry)
    log(f"path {path_id}: corner RMS {entry['corner_rms_mm']:.3f} mm, trace RMS "
        f"{entry['trace']['rms_mm']:.3f} mm ({entry['trace']['n']} points)"
        + (f", transform error {entry['hil_check']['transform_error_rms_mm']:.3f} mm RMS (HIL truth)"
           if "hil_check" in entry else ""))
    if not ok:
        write_json_atomic(out.with_name("registration.refused.json"), {"paths": {path_id: entry},
                                                                        "refused": why}, sort_keys=False)
        raise RegistrationRefused(f"registration of path {path_id} refused: {why}")
    doc = read_registration(out)
    doc["paths"][path_id] = entry
    write_json_atomic(out, doc, sort_keys=False)
    log(f"registration of path {path_id} -> {out}")
    return entry
