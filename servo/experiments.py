"""The paper's experiments on the simulated rig: ``task=centering`` and ``task=navigation``.

Centring: path A, tip at the opening, random initial bends whose detected centre starts at least
``start_offset_px`` (at 640 px width, scaled) from the image centre; no insertion; SSE, RT, ST,
OS_x, OS_y per trial. Navigation: paths A-D from a small random initial bend to the goal plane;
CT, MAE, MaxAE, LDLJ, SPARC, NP, wall contacts per trial. J_hat is calibrated once per path at
the straight pose (the paper's model-less estimate) and kept for that path's trials. Every
(detector, controller variant, path) group gets the same seeds. Outputs: results.json, table.md,
response.png | paths.png, telemetry/<trial>.csv under runs/<name>/servo/<task>/.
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
from servo.run import build_rig, log, run_loop
from servo.telemetry import read_telemetry

PAPER_TRIALS = {"centering": {"A": 10}, "navigation": {"A": 5, "B": 15, "C": 15, "D": 15}}

#: Controller variants compared against the paper's (overlays on the controller config).
VARIANTS = {
    "paper": {},
    "online": {"jacobian_update": {"enabled": True}},
    "continuity": {"continuity_tau_s": 0.5},
    "anisotropic": {"gain_xy": [0.8, 1.0]},
    "extended": {"jacobian_update": {"enabled": True}, "continuity_tau_s": 0.5,
                 "gain_xy": [0.8, 1.0]},
}
CENTERING_KEYS = ("sse", "rt", "st", "os_x", "os_y")
NAVIGATION_KEYS = ("ct", "mae", "maxae", "ldlj", "sparc", "np", "contacts", "contact_time_s")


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


def calibrate(plain: dict, path: str, seed: int, out: Path) -> tuple[np.ndarray, dict]:
    """J_hat (px/rev) of ``path`` at the straight pose, with its quality record."""
    rig = build_rig(plain, path, seed, q0=[0.0, 0.0, 0.0])
    cfg = dict(plain, J=None)
    res = run_loop(cfg, rig, out / "telemetry" / f"calibration_{path}.csv", seed,
                   overrides={"calibrate_only": True, "insertion": False, "max_time_s": 60.0})
    if res.state != State.DONE:
        raise CalibrationFailed(f"calibration on path {path} failed: {res.reason}")
    return np.asarray(res.J), res.calibration


def centering_start(plain: dict, seed: int, exp: dict) -> tuple[list[float], float]:
    """A random initial bend [rev, rev, 0] whose lumen centre starts far from the image centre."""
    rng = np.random.default_rng([seed, 17])
    rig = build_rig(plain, "A", seed)
    w, h = rig.image_size
    c = np.array([(w - 1) / 2.0, (h - 1) / 2.0])
    thr = scaled_px(float(exp.get("start_offset_px", 200.0)), w)
    lo, hi = exp.get("start_bend_rev", [0.05, 0.12])
    best = ([0.0, 0.0, 0.0], -1.0)
    for _ in range(60):
        a, phi = rng.uniform(lo, hi), rng.uniform(0.0, 2 * np.pi)
        q = [float(a * np.cos(phi)), float(a * np.sin(phi)), 0.0]
        rig.world.reset(np.asarray(q))
        rig._poses.clear()
        rig._record()
        rig.read_frame()
        if rig.gt_center is None:
            continue
        rho = float(np.linalg.norm(np.asarray(rig.gt_center) - c))
        if rho >= thr:
            return q, rho
        if rho > best[1]:
            best = (q, rho)
    return best


def centering_metrics(tel: dict) -> dict:
    keep = np.array([s not in ("CALIBRATE",) for s in tel["state"]]) & np.isfinite(tel["rho"])
    t = np.asarray(tel["t"], dtype=float)[keep]
    m = step_response(t - t[0], np.asarray(tel["rx"])[keep], np.asarray(tel["ry"])[keep],
                      np.asarray(tel["rho"])[keep])
    m["rho0_px"] = float(np.asarray(tel["rho"])[keep][0])
    return m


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
    row = {"outcome": res.state.value, "reason": res.reason, "sim_time_s": res.t_end,
           "wall_time_s": wall, "q0": list(q0), "telemetry": str(tel_path.name),
           "jacobian_updates": res.jacobian_updates}
    tel = read_telemetry(tel_path)
    try:
        if task == "centering":
            row.update(centering_metrics(tel))
        else:
            tip = np.stack([tel["tip_x"], tel["tip_y"], tel["tip_z"]], axis=1)[:-1]
            row.update(navigation_metrics(tel["t"][:-1], tip, rig.centerline(), tel["state"][:-1],
                                          tel["contact"][:-1]))
            row["success"] = res.state == State.DONE and res.reason == "goal reached"
    except ValueError as e:
        row["metrics_error"] = str(e)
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
                for k in range(n):
                    s = seed * 10000 + "ABCD".index(path) * 100 + k
                    if task == "centering":
                        q0, _ = centering_start(vcfg_p, s, exp)
                    else:
                        rng = np.random.default_rng([s, 23])
                        a, phi = rng.uniform(0.0, exp.get("nav_bend_rev", 0.02)), rng.uniform(0, 2 * np.pi)
                        q0 = [float(a * np.cos(phi)), float(a * np.sin(phi)), 0.0]
                    trial = f"{det_kind}_{variant}_{path}_{k:02d}"
                    row = run_trial(vcfg_p, task, path, s, q0, out / "telemetry" / f"{trial}.csv",
                                    shared)
                    row.update(trial=trial, detector=det_kind, variant=variant, path=path, seed=s)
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
    results = {"task": task, "seed": seed, "trials": rows, "groups": groups,
               "calibration": {p: c[1] for p, c in calib.items()},
               "image_size": list(build_rig(plain, "A", seed).image_size),
               "wall_time_s": time.perf_counter() - t_start}
    write_json_atomic(out / "results.json", results)
    write_table(results, out / "table.md")
    write_figures(results, out, plain)
    log(f"{task}: {len(rows)} trials -> {out}")
    return results
