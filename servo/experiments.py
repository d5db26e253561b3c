"""The paper's experiments on the simulated rig: ``task=centering`` and ``task=navigation``.

Centring (the paper's protocol): path A, the tip at the opening (in front of the mould face, a
random gap of ``start_gap_mm``) with the steerable segment in free space, random initial bends
whose detected centre starts at least ``start_offset_px`` (320 px at 640 px width, scaled) from
the image centre; every start pose is checked against the contact model (free of the wall);
no insertion; SSE, RT, ST, OS_x, OS_y per trial. Navigation: paths A-D, the tip at the opening
(z = 0) with a random orientation (bend up to ``nav_bend_rev``), inserted perpendicular to the
opening up to the goal plane; CT, MAE, MaxAE, LDLJ, SPARC, NP (count and per mm), wall contacts,
contact time, indentation and force per trial, all from the tip pose recorded at the tracker's
rate (``rig.tracker_hz``, 40 Hz); every trial reports its worst wall-bound row. J_hat is
calibrated once per path at the straight pose at the opening (the paper's model-less estimate)
and kept for that path's trials. Every
(detector, controller variant, path) group gets the same seeds. Outputs: results.json, table.md,
response.png | paths.png, telemetry/<trial>.csv and telemetry/<trial>_track.csv under
runs/<name>/servo/<task>/. A trial's metrics are ``trial_metrics`` of those two files (and the
phantom's geometry, ``sim_geometry``) alone, so ``task=report`` (servo.report_runs) recomputes
the same rows.
"""

from __future__ import annotations

import copy
import time
from pathlib import Path

import numpy as np

from servo.control import scaled_px
from servo.fileio import write_json_atomic, write_text_atomic
from servo.loop import State
from servo.metrics import navigation_metrics, step_response
from servo.rigs.sim import read_track
from servo.run import build_rig, log, run_loop
from servo.telemetry import read_telemetry

#: Tolerance (mm) of the wall bound e <= radius - robot_radius + indentation.
BOUND_TOL_MM = 0.05

PAPER_TRIALS = {"centering": {"A": 10}, "navigation": {"A": 5, "B": 15, "C": 15, "D": 15}}

#: Controller variants compared against the paper's (overlays on the controller config).
VARIANTS = {
    "paper": {},                                   # the paper's loop, the config's potential
    "potential_huber": {"potential": "huber"},     # ours (default): continuous gradient
    "potential_paper": {"potential": "paper"},     # the paper's equations, integrated
    "online": {"jacobian_update": {"enabled": True}},
    "continuity": {"continuity_tau_s": 0.5},
    "anisotropic": {"gain_xy": [0.8, 1.0]},
    "extended": {"jacobian_update": {"enabled": True}, "continuity_tau_s": 0.5,
                 "gain_xy": [0.8, 1.0]},
}
CENTERING_KEYS = ("sse", "rt", "st", "os_x", "os_y", "os_x_rho", "os_y_rho")
NAVIGATION_KEYS = ("ct", "mae", "maxae", "ldlj", "sparc", "np_count", "np", "contacts",
                   "contact_time_s", "max_indent_mm", "max_force_n")


def _plain(cfg) -> dict:
    from omegaconf import OmegaConf

    return OmegaConf.to_container(cfg, resolve=True) if OmegaConf.is_config(cfg) else copy.deepcopy(cfg)


def with_variant(plain: dict, variant: str) -> dict:
    """A copy of the config with the controller variant's overlay applied."""
    if variant not in VARIANTS:
        raise ValueError(f"experiments.variants: unknown variant {variant!r}; "
                         f"expected some of {sorted(VARIANTS)}")
    out = copy.deepcopy(plain)
    for k, v in VARIANTS[variant].items():
        if isinstance(v, dict):
            out["controller"][k] = {**(out["controller"].get(k) or {}), **v}
        else:
            out["controller"][k] = v
    return out


def trials_per_path(task: str, exp: dict) -> dict[str, int]:
    paths = ["A"] if task == "centering" else list(exp.get("paths") or PAPER_TRIALS[task])
    n = exp.get("trials")
    for p in paths:
        if p not in PAPER_TRIALS["navigation"]:
            raise ValueError(f"experiments.paths: unknown path {p!r}; expected A, B, C or D")
    return {p: int(n) if n is not None else PAPER_TRIALS[task].get(p, 15) for p in paths}


class CalibrationFailed(RuntimeError):
    """The model-less Jacobian could not be estimated (e.g. no lumen in view)."""


def opening_q3(plain: dict) -> float:
    """Stage position (mm) that puts the straight robot's tip at the opening z = 0."""
    return 0.0


def _q3_tip_at(plain: dict, theta: float, z_tip: float) -> float:
    """Stage position (mm) that puts the tip of a segment bent by ``theta`` rad at z = z_tip."""
    L = float((plain["rig"].get("robot") or {}).get("segment_length_mm", 70.0))
    b = np.sin(theta) / theta if theta > 1e-6 else 1.0
    return opening_q3(plain) + z_tip + L * (1.0 - b)


def calibrate(plain: dict, path: str, seed: int, out: Path) -> tuple[np.ndarray, dict]:
    """J_hat (px/rev) of ``path`` at the straight pose with the tip at the opening."""
    rig = build_rig(plain, path, seed, q0=[0.0, 0.0, opening_q3(plain)])
    cfg = dict(plain, J=None)
    res = run_loop(cfg, rig, out / "telemetry" / f"calibration_{path}.csv", seed,
                   overrides={"calibrate_only": True, "insertion": False, "max_time_s": 60.0})
    if res.state != State.DONE:
        raise CalibrationFailed(f"calibration on path {path} failed: {res.reason}")
    return np.asarray(res.J), res.calibration


def _bend_q(plain: dict, theta: float, phi: float) -> tuple[float, float]:
    """Motor positions (rev) whose tendon bend plus gravity sag is theta in direction phi."""
    rp = plain["rig"].get("robot") or {}
    k = 2.0 * np.pi * float(rp.get("pulley_radius_mm", 2.0)) / float(rp.get("tendon_offset_mm", 4.0))
    sag = float(rp.get("sag_rad", 0.02))
    return float(theta * np.cos(phi) / k), float((theta * np.sin(phi) - sag) / k)


def centering_start(plain: dict, seed: int, exp: dict, detector=None) -> tuple[list[float], float]:
    """The paper's centring start: the tip at the opening (a random gap in front of the mould
    face), the segment in free space, bent at random so that the detected centre (``detector``,
    or the ground-truth mask centre) is at least start_offset_px (at 640 px width, scaled) from
    the image centre. Every candidate is checked against the contact model (no wall contact).
    Raises ValueError when no such pose is found."""
    from servo.sim.world import ImpossiblePose

    rng = np.random.default_rng([seed, 17])
    rig = build_rig(plain, "A", seed)
    w, h = rig.image_size
    c = np.array([(w - 1) / 2.0, (h - 1) / 2.0])
    thr = scaled_px(float(exp.get("start_offset_px", 320.0)), w)
    lo, hi = exp.get("start_bend_rad", [0.25, 0.6])
    glo, ghi = exp.get("start_gap_mm", [2.0, 20.0])
    tries = int(exp.get("start_tries", 200))
    for _ in range(tries):
        theta, phi = rng.uniform(lo, hi), rng.uniform(0.0, 2 * np.pi)
        gap = rng.uniform(glo, ghi)
        q1, q2 = _bend_q(plain, theta, phi)
        q = [q1, q2, _q3_tip_at(plain, theta, -gap)]
        try:
            rig.reset(q)
        except ImpossiblePose:
            continue
        if rig.world.in_contact:
            continue
        _, frame = rig.read_frame()
        centre = rig.gt_center
        if detector is not None:
            if hasattr(detector, "reset"):
                detector.reset()
            d = detector.update(frame)
            centre = d.raw_center if d.found else None
        if centre is None:
            continue
        rho = float(np.linalg.norm(np.asarray(centre) - c))
        if rho >= thr:
            return q, rho
    raise ValueError(f"centring: no start pose with the detected centre >= {thr:.0f} px from the "
                     f"image centre in {tries} tries (experiments.start_bend_rad={[lo, hi]}, "
                     f"start_gap_mm={[glo, ghi]})")


def navigation_start(plain: dict, seed: int, exp: dict) -> list[float]:
    """The paper's navigation start: the tip at the opening (z = 0) with a random orientation
    (bend up to nav_bend_rev in a random direction)."""
    rng = np.random.default_rng([seed, 23])
    a, phi = rng.uniform(0.0, exp.get("nav_bend_rev", 0.02)), rng.uniform(0, 2 * np.pi)
    q1, q2 = float(a * np.cos(phi)), float(a * np.sin(phi))
    rp = plain["rig"].get("robot") or {}
    k = 2.0 * np.pi * float(rp.get("pulley_radius_mm", 2.0)) / float(rp.get("tendon_offset_mm", 4.0))
    theta = float(np.hypot(q1 * k, q2 * k + float(rp.get("sag_rad", 0.02))))
    return [q1, q2, _q3_tip_at(plain, theta, 0.0)]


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
    finite = [r["worst_bound_mm"] for r in rows if np.isfinite(r.get("worst_bound_mm", np.nan))]
    worst = max(finite) if finite else float("nan")
    return {"worst_mm": worst,
            "trial": next((r["trial"] for r in rows if r.get("worst_bound_mm") == worst), None),
            "tol_mm": BOUND_TOL_MM, "ok": bool(worst <= BOUND_TOL_MM)}


def centering_metrics(tel: dict) -> dict:
    keep = np.array([s not in ("CALIBRATE",) for s in tel["state"]]) & np.isfinite(tel["rho"])
    t = np.asarray(tel["t"], dtype=float)[keep]
    m = step_response(t - t[0], np.asarray(tel["rx"])[keep], np.asarray(tel["ry"])[keep],
                      np.asarray(tel["rho"])[keep])
    m["rho0_px"] = float(np.asarray(tel["rho"])[keep][0])
    return m


def sim_geometry(rig_cfg: dict, path: str) -> dict:
    """The phantom geometry ``trial_metrics`` needs for a sim trial on ``path``, from the rig
    config alone (as servo.rigs.sim.build_sim_rig builds it): the centreline (400 points, the
    opening to the goal plane), the lumen radius and the robot radius (mm)."""
    from servo.sim.phantom import paper_phantom
    from servo.sim.robot import RobotParams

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
                  robot_radius_mm: float) -> dict:
    """The metrics of one sim trial, from its files alone: ``tel`` (read_telemetry of
    telemetry/<trial>.csv) and ``track`` (servo.rigs.sim.read_track of <trial>_track.csv, or
    None), plus the phantom geometry (``sim_geometry``). The one recipe of run_trial and
    task=report.

    - world counters (servo.rigs.sim.WORLD_COUNTERS: contacts, contact_time_s, max_indent_mm,
      max_force_n, stall_steps): the telemetry's last row, i.e. the world's own counts at the
      physics step; for files recorded before the telemetry carried them, from the tracker
      record (40 Hz), listed in ``counts_from_track``;
    - the wall bound (``wall_check``): worst_bound_mm, bound_ok;
    - centring: ``centering_metrics`` of the loop rows;
    - navigation: ``navigation_metrics`` of the tracker record (``tip_source`` "track"; a trial
      without one: the loop rows, "telemetry") against ``centerline``, and success (the last
      row DONE with ``end: goal reached``).
    A metric that cannot be computed gives ``metrics_error`` (the rest of the row stays)."""
    from servo.rigs.sim import WORLD_COUNTERS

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
                tip = np.stack([track["tip_x"], track["tip_y"], track["tip_z"]], axis=1)
                m = navigation_metrics(track["t"], tip, centerline, None, track["contact"])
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


def run_trial(plain: dict, task: str, path: str, seed: int, q0, tel_path: Path, detector) -> dict:
    rig = build_rig(plain, path, seed, q0=q0)
    exp = plain.get("experiments") or {}
    if task == "centering":
        ov = {"insertion": False, "on_timeout": "done", "max_time_s": exp.get("max_time_s") or 60.0}
    else:
        ov = {"insertion": True, "max_time_s": exp.get("max_time_s") or 400.0}
    if detector is not None and hasattr(detector, "reset"):
        detector.reset()
    t0 = time.perf_counter()
    res = run_loop(plain, rig, tel_path, seed, detector=detector, overrides=ov)
    wall = time.perf_counter() - t0
    track_path = tel_path.with_name(tel_path.stem + "_track.csv")
    rig.write_track(track_path)
    row = {"outcome": res.state.value, "reason": res.reason, "sim_time_s": res.t_end,
           "wall_time_s": wall, "q0": list(q0), "telemetry": str(tel_path.name),
           "track": track_path.name, "jacobian_updates": res.jacobian_updates,
           "fs_hz": rig.tracker_hz}
    # from the files just written, as task=report reads them
    row.update(trial_metrics(task, read_telemetry(tel_path), read_track(track_path),
                             **sim_geometry(plain["rig"], path)))
    return row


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


def run_task(cfg) -> dict:
    """Run the centring or navigation experiment described by the config; write its outputs."""
    from servo.detection import make_detector
    from servo.report import write_figures, write_table

    plain = _plain(cfg)
    task = plain["task"]
    if plain["rig"]["kind"] != "sim":
        raise ValueError("task=centering|navigation run on the simulated rig (rig=sim)")
    exp = plain.get("experiments") or {}
    out = Path(plain["out_dir"])
    (out / "telemetry").mkdir(parents=True, exist_ok=True)
    write_text_atomic(out / "config.yaml", __import__("yaml").safe_dump(plain, sort_keys=False))
    seed = int(plain.get("seed", 0))
    counts = trials_per_path(task, exp)
    detectors = list(exp.get("detectors") or [plain["detector"]])
    variants = list(exp.get("variants") or ["paper"])
    for v in variants:
        with_variant(plain, v)  # validate names before running anything
    calib = {p: calibrate(plain, p, seed, out) for p in counts}
    rows: list[dict] = []
    t_start = time.perf_counter()
    models = dict(exp.get("models") or {})
    for d in detectors:
        if d not in ("oracle", "onnx", "darkest") and d not in models:
            raise ValueError(f"experiments.detectors: {d!r} is neither oracle, onnx nor a key of "
                             f"experiments.models ({sorted(models)})")
    for det_kind in detectors:
        base = dict(plain, detector=det_kind if det_kind in ("oracle", "darkest") else "onnx")
        shared = None
        if det_kind not in ("oracle", "darkest"):
            path = models.get(det_kind, base.get("model_path"))
            base["model_path"] = path
            shared = make_detector("onnx", path, None, base.get("threads"))
        for variant in variants:
            vcfg = with_variant(base, variant)
            for path, n in counts.items():
                vcfg_p = dict(vcfg, J=calib[path][0].tolist())
                k0 = int(exp.get("first_trial") or 0)   # to split a protocol over processes
                for k in range(k0, k0 + n):
                    s = seed * 10000 + "ABCD".index(path) * 100 + k
                    if task == "centering":
                        # the same start for every detector (chosen on the ground-truth centre,
                        # the oracle's detection); each trial records its detector's rho0_px
                        q0, rho0 = centering_start(vcfg_p, s, exp)
                    else:
                        q0, rho0 = navigation_start(vcfg_p, s, exp), None
                    trial = f"{det_kind}_{variant}_{path}_{k:02d}"
                    row = run_trial(vcfg_p, task, path, s, q0, out / "telemetry" / f"{trial}.csv",
                                    shared)
                    row.update(trial=trial, detector=det_kind, variant=variant, path=path, seed=s)
                    if rho0 is not None:
                        row["start_rho_px"] = rho0
                    rows.append(row)
                    log(f"{task} {trial}: {row['outcome']} ({row['reason']}), "
                        f"{row['sim_time_s']:.1f} s sim in {row['wall_time_s']:.1f} s")
    keys = CENTERING_KEYS if task == "centering" else NAVIGATION_KEYS
    groups = []
    for det_kind in detectors:
        for variant in variants:
            for path in counts:
                sel = [r for r in rows if (r["detector"], r["variant"], r["path"]) == (det_kind, variant, path)]
                groups.append({"detector": det_kind, "variant": variant, "path": path,
                               **summarise(sel, keys)})
    wb = wall_bound_summary(rows)
    worst, worst_trial = wb["worst_mm"], wb["trial"]
    results = {"task": task, "seed": seed, "trials": rows, "groups": groups, "wall_bound": wb,
               "calibration": {p: c[1] for p, c in calib.items()},
               "image_size": list(build_rig(plain, "A", seed).image_size),
               "wall_time_s": time.perf_counter() - t_start}
    write_json_atomic(out / "results.json", results)
    write_table(results, out / "table.md")
    write_figures(results, out, plain)
    log(f"{task}: {len(rows)} trials -> {out}; worst wall-bound row {worst:+.3f} mm "
        f"({worst_trial}; <= {BOUND_TOL_MM} mm holds: {worst <= BOUND_TOL_MM})")
    return results


def merge_results(inputs: list[Path], out: Path) -> dict:
    """Merge the results.json of runs of one task (e.g. split with experiments.first_trial, or one
    run per controller variant) into ``out``/results.json and table.md, re-summarised."""
    from servo.report import write_table

    parts = [__import__("json").loads(Path(p).read_text()) for p in inputs]
    tasks = {r["task"] for r in parts}
    if len(tasks) != 1:
        raise ValueError(f"merge_results: the inputs mix tasks {sorted(tasks)}")
    task = tasks.pop()
    rows = [t for r in parts for t in r["trials"]]
    keys = CENTERING_KEYS if task == "centering" else NAVIGATION_KEYS
    order: list[tuple] = []
    for t in rows:
        g = (t["detector"], t["variant"], t["path"])
        if g not in order:
            order.append(g)
    groups = [{"detector": d, "variant": v, "path": p,
               **summarise([t for t in rows if (t["detector"], t["variant"], t["path"]) == (d, v, p)],
                           keys)} for d, v, p in order]
    res = {"task": task, "seed": parts[0].get("seed"), "trials": rows, "groups": groups,
           "wall_bound": wall_bound_summary(rows),
           "calibration": parts[0].get("calibration"), "image_size": parts[0].get("image_size"),
           "wall_time_s": float(sum(r.get("wall_time_s", 0.0) for r in parts)),
           "merged_from": [str(p) for p in inputs]}
    out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(out / "results.json", res)
    write_table(res, out / "table.md")
    return res


if __name__ == "__main__":  # python -m servo.experiments merge OUT_DIR RESULTS.json...
    import sys

    if len(sys.argv) < 4 or sys.argv[1] != "merge":
        print("usage: python -m servo.experiments merge OUT_DIR RESULTS.json [RESULTS.json ...]",
              file=sys.stderr)
        raise SystemExit(2)
    r = merge_results([Path(p) for p in sys.argv[3:]], Path(sys.argv[2]))
    print(f"merged {len(r['trials'])} trials -> {sys.argv[2]}")
