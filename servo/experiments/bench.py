"""The paper's experiments on the simulated rig: ``task=centering`` and ``task=navigation``.

Centring (the paper's protocol): path A, the tip at the opening (in front of the mould face, a
random gap of ``start_gap_mm``) with the steerable segment in free space, random initial bends
whose detected centre starts at least ``start_offset_px`` (320 px at 640 px width, scaled) from
the image centre, the lumen covering at least ``start_min_area`` of the frame (ours); every start pose is checked against the contact model (free of the wall);
no insertion; SSE, RT, ST, OS_x, OS_y per trial. Navigation: paths A-D, the tip at the opening
(z = 0) with a random orientation (bend up to ``nav_bend_rev``), inserted perpendicular to the
opening up to the goal plane; CT, MAE, MaxAE, LDLJ, SPARC, NP (count and per mm), wall contacts,
contact time, indentation and force per trial, all from the tip pose recorded at the tracker's
rate (``rig.tracker_hz``, 40 Hz, with ``rig.tracker_noise_mm`` of EM noise) through the rigs'
metric pipeline (low-pass ``tracker_metrics.lowpass_hz``); every trial reports its worst wall-bound row. J_hat is
calibrated once per path at the straight pose at the opening (the paper's model-less estimate)
and kept for that path's trials. Every
(detector, controller variant, path) group gets the same seeds. Outputs: results.json, table.md,
response.png | paths.png, telemetry/<trial>.csv and telemetry/<trial>.tracker.csv under
runs/<name>/servo/<task>/. A trial's metrics are ``trial_metrics`` of those two files (and the
phantom's geometry, ``sim_geometry``) alone, so ``task=report`` (servo.analysis.report) recomputes
the same rows.

Shards (servo.experiments.shards): a table's trials split by trial range into independent jobs
(``-m experiments.first_trial=0,5 experiments.shard_trials=5``, through any Hydra launcher) that
share the output folder; every trial's row is saved as it ends (``rows/<trial>.json``, with the
config's digest), so a job that is run again skips what it has; each job ends by merging every
row of the folder into results.json and table.md, which are byte for byte those of one run.
"""

from __future__ import annotations

import copy
import time
from pathlib import Path

import numpy as np

from deploy.plumbing.config import CONFIG_DIR, plain_config
from deploy.plumbing.fileio import write_text_atomic
from servo.analysis.tables import write_figures
from servo.analysis.trial_metrics import (
    BOUND_TOL_MM,
    CENTERING_KEYS,
    NAVIGATION_KEYS,
    sim_geometry,
    summarise,
    trial_metrics,
    wall_bound_summary,
)
from servo.control.law import scaled_px
from servo.experiments.shards import (
    calibration_name,
    config_digest,
    load_calibration,
    load_row,
    merge_rows,
    save_calibration,
    save_row,
    trial_range,
)
from servo.experiments.workers import experiment_workers, run_groups_parallel
from servo.loop.detection import make_detector, rig_fov, runtime_of
from servo.loop.run import build_rig, log, run_loop
from servo.loop.signals import stop_requested
from servo.loop.telemetry import read_telemetry
from servo.loop.types import State
from servo.rigs.tracker_record import read_record, record_path
from servo.view.live import live_view
from servo.view.recorder import make_view, video_on
from servo.world.world import ImpossiblePose

PAPER_TRIALS = {"centering": {"A": 10}, "navigation": {"A": 5, "B": 15, "C": 15, "D": 15}}

#: Controller variants: the files of configs/controller/ (``controller=<name>`` for one run).
VARIANT_DIR = CONFIG_DIR / "controller"
BASE_VARIANT = "paper"  # the file the others start from (their defaults list)


def variants() -> list[str]:
    """The controller variants: one per file of configs/controller/."""
    return sorted(p.stem for p in VARIANT_DIR.glob("*.yaml"))


def variant_overlay(variant: str) -> dict:
    """What a variant changes: the keys of configs/controller/<variant>.yaml beside its
    ``defaults`` (the base variant, paper, changes nothing)."""
    if variant not in variants():
        raise ValueError(f"experiments.variants: unknown variant {variant!r}; "
                         f"expected some of {variants()} (the files of configs/controller/)")
    if variant == BASE_VARIANT:
        return {}
    from omegaconf import OmegaConf

    d = OmegaConf.to_container(OmegaConf.load(VARIANT_DIR / f"{variant}.yaml"), resolve=True)
    d.pop("defaults", None)
    return d


def with_variant(plain: dict, variant: str) -> dict:
    """A copy of the config with the controller variant's overlay applied."""
    out = copy.deepcopy(plain)
    for k, v in variant_overlay(variant).items():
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

    exit_code = 3  # deploy/plumbing/commands.py: an ABORT


def opening_q3(plain: dict) -> float:
    """Stage position (mm) that puts the straight robot's tip at the opening z = 0."""
    return 0.0


def _q3_tip_at(plain: dict, theta: float, z_tip: float) -> float:
    """Stage position (mm) that puts the tip of a segment bent by ``theta`` rad at z = z_tip."""
    L = float(plain["rig"]["robot"]["segment_length_mm"])
    b = np.sin(theta) / theta if theta > 1e-6 else 1.0
    return opening_q3(plain) + z_tip + L * (1.0 - b)


def calibrate(plain: dict, path: str, seed: int, out: Path, digest: str | None = None,
              first_trial: int = 0) -> tuple[np.ndarray, dict]:
    """J_hat (px/rev) of ``path`` at the straight pose with the tip at the opening; saved beside
    the rows (and taken from there when a job of the same config has it: the same seeds give
    the same J_hat)."""
    if digest is not None:
        done = load_calibration(out, path, digest)
        if done is not None:
            return np.asarray(done["J"]), done["calibration"]
    rig = build_rig(plain, path, seed, q0=[0.0, 0.0, opening_q3(plain)])
    cfg = dict(plain, J=None)
    res = run_loop(cfg, rig, out / "telemetry" / calibration_name(path, first_trial), seed,
                   overrides={"calibrate_only": True, "insertion": False, "max_time_s": 60.0})
    if res.state != State.DONE:
        raise CalibrationFailed(f"calibration on path {path} failed: {res.reason}")
    if digest is not None:
        save_calibration(out, path, digest, np.asarray(res.J).tolist(), res.calibration)
    return np.asarray(res.J), res.calibration


def _bend_q(plain: dict, theta: float, phi: float) -> tuple[float, float]:
    """Motor positions (rev) whose tendon bend plus gravity sag is theta in direction phi."""
    rp = plain["rig"]["robot"]
    k = 2.0 * np.pi * float(rp["pulley_radius_mm"]) / float(rp["tendon_offset_mm"])
    sag = float(rp["sag_rad"])
    return float(theta * np.cos(phi) / k), float((theta * np.sin(phi) - sag) / k)


def centering_start(plain: dict, seed: int, exp: dict, detector=None) -> tuple[list[float], float]:
    """The paper's centring start: the tip at the opening (a random gap in front of the mould
    face), the segment in free space, bent at random so that the detected centre (``detector``,
    or the ground-truth mask centre) is at least start_offset_px (at 640 px width, scaled) from
    the image centre, with the lumen covering at least ``start_min_area`` of the frame (ours: a
    sliver of a few pixels in a corner is a centre only the ground truth can see; the paper's
    start was its network's detection). Every candidate is checked against the contact model
    (no wall contact). Raises ValueError when no such pose is found."""
    rng = np.random.default_rng([seed, 17])
    rig = build_rig(plain, "A", seed)
    w, h = rig.frame_wh
    c = np.array([(w - 1) / 2.0, (h - 1) / 2.0])
    thr = scaled_px(float(exp["start_offset_px"]), w)
    lo, hi = exp["start_bend_rad"]
    glo, ghi = exp["start_gap_mm"]
    tries = int(exp["start_tries"])
    min_area = float(exp["start_min_area"])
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
        gt = rig.ground_truth_mask()
        if gt is None or float(np.mean(gt > 0)) < min_area:
            continue
        center = rig.gt_center
        if detector is not None:
            if hasattr(detector, "reset"):
                detector.reset()
            d = detector.update(frame)
            center = d.raw_center if d.found else None
        if center is None:
            continue
        rho = float(np.linalg.norm(np.asarray(center) - c))
        if rho >= thr:
            return q, rho
    raise ValueError(f"centring: no start pose with the detected centre >= {thr:.0f} px from the "
                     f"image centre and the lumen on >= {min_area:g} of the frame in {tries} tries "
                     f"(experiments.start_bend_rad={[lo, hi]}, start_gap_mm={[glo, ghi]}, "
                     f"start_min_area={min_area:g})")


def navigation_start(plain: dict, seed: int, exp: dict) -> list[float]:
    """The paper's navigation start: the tip at the opening (z = 0) with a random orientation
    (bend up to nav_bend_rev in a random direction)."""
    rng = np.random.default_rng([seed, 23])
    a, phi = rng.uniform(0.0, exp["nav_bend_rev"]), rng.uniform(0, 2 * np.pi)
    q1, q2 = float(a * np.cos(phi)), float(a * np.sin(phi))
    rp = plain["rig"]["robot"]
    k = 2.0 * np.pi * float(rp["pulley_radius_mm"]) / float(rp["tendon_offset_mm"])
    theta = float(np.hypot(q1 * k, q2 * k + float(rp["sag_rad"])))
    return [q1, q2, _q3_tip_at(plain, theta, 0.0)]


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
    view = make_view(plain, rig, tel_path.with_suffix(".mp4") if video_on(plain, False) else None,
                     live_view(plain, log))  # view.video=auto: no MP4 for the bench's many trials
    try:
        res = run_loop(plain, rig, tel_path, seed, detector=detector, overrides=ov, view=view)
    finally:
        if view is not None:
            view.close()
    wall = time.perf_counter() - t0
    track_path = record_path(tel_path)
    rig.write_track(track_path)
    row = {"outcome": res.state.value, "reason": res.reason, "sim_time_s": res.t_end,
           "wall_time_s": wall, "q0": list(q0), "telemetry": str(tel_path.name),
           "track": track_path.name, "jacobian_updates": res.jacobian_updates,
           "fs_hz": rig.tracker_hz}
    # from the files just written, as task=report reads them
    row.update(trial_metrics(task, read_telemetry(tel_path), read_record(track_path),
                             **sim_geometry(plain["rig"], path),
                             lowpass_hz=plain["tracker_metrics"]["lowpass_hz"]))
    return row


def _check_detectors(detectors: list[str], models: dict) -> None:
    for d in detectors:
        if d not in ("oracle", "onnx", "darkest") and d not in models:
            raise ValueError(f"experiments.detectors: {d!r} is neither oracle, onnx nor a key of "
                             f"experiments.models ({sorted(models)})")


def _detector_config(plain: dict, det_kind: str, models: dict):
    """(config, shared detector or None) for one entry of ``experiments.detectors``."""
    base = dict(plain, detector=det_kind if det_kind in ("oracle", "darkest") else "onnx")
    if det_kind in ("oracle", "darkest"):
        return base, None
    path = models.get(det_kind, base.get("model_path"))
    base["model_path"] = path
    return base, make_detector("onnx", path, None, base.get("threads"),
                               tta=str(base.get("tta") or "none"), fov=rig_fov(base.get("rig")),
                               **runtime_of(base))


def _trial_start(task: str, vcfg: dict, s: int, exp: dict):
    """(q0, rho0_px or None): the start pose of one trial."""
    if task == "centering":
        # the same start for every detector (chosen on the ground-truth centre, the oracle's
        # detection); each trial records its detector's rho0_px
        return centering_start(vcfg, s, exp)
    return navigation_start(vcfg, s, exp), None


def _run_path_trials(vcfg: dict, task: str, path: str, n: int, seed: int, exp: dict, out: Path,
                     detector, det_kind: str, variant: str, digest: str) -> list[dict]:
    """This job's trials of one (detector, variant, path) group of ``n`` (``trial_range``); a
    trial whose row a job of the same config saved (``rows/<trial>.json``) is not run again."""
    rows = []
    for k in trial_range(exp, n):
        s = seed * 10000 + "ABCD".index(path) * 100 + k
        trial = f"{det_kind}_{variant}_{path}_{k:02d}"
        done = load_row(out, trial, digest)
        if done is not None:
            rows.append(done)
            log(f"{task} {trial}: done before (rows/{trial}.json), not run again")
            continue
        q0, rho0 = _trial_start(task, vcfg, s, exp)
        row = run_trial(vcfg, task, path, s, q0, out / "telemetry" / f"{trial}.csv", detector)
        row.update(trial=trial, detector=det_kind, variant=variant, path=path, seed=s)
        if rho0 is not None:
            row["start_rho_px"] = rho0
        wall = row.pop("wall_time_s")
        if stop_requested():     # stopped by a signal: not this trial's result, never resumed from
            rows.append(row)
            log(f"{task} {trial}: stopped ({row['reason']}); its row is not saved")
            break
        rows.append(save_row(out, trial, digest, row, wall))
        log(f"{task} {trial}: {row['outcome']} ({row['reason']}), "
            f"{row['sim_time_s']:.1f} s sim in {wall:.1f} s")
    return rows


def _run_group(plain: dict, task: str, det_kind: str, variant: str, path: str, n: int, J: list,
               seed: int, exp: dict, out: str, models: dict) -> list[dict]:
    """One (detector, variant, path) group in a worker process, with its own detector."""
    base, shared = _detector_config(plain, det_kind, models)
    vcfg = dict(with_variant(base, variant), J=J)
    return _run_path_trials(vcfg, task, path, n, seed, exp, Path(out), shared, det_kind, variant,
                            config_digest(plain))


def _summarise_groups(rows: list[dict], detectors: list[str], variants: list[str], paths,
                      keys) -> list[dict]:
    """One summary per (detector, variant, path), in the order they ran."""
    groups = []
    for det_kind in detectors:
        for variant in variants:
            for path in paths:
                sel = [r for r in rows
                       if (r["detector"], r["variant"], r["path"]) == (det_kind, variant, path)]
                groups.append({"detector": det_kind, "variant": variant, "path": path,
                               **summarise(sel, keys)})
    return groups


def run_task(cfg) -> dict:
    """Run the centring or navigation experiment described by the config; write its outputs."""
    plain = plain_config(cfg)
    task = plain["task"]
    if plain["rig"]["kind"] != "sim":
        raise ValueError("task=centering|navigation run on the simulated rig (rig=sim)")
    exp = plain.get("experiments") or {}
    n_workers = experiment_workers(exp, plain.get("threads"))  # bad input before any writing
    if (plain.get("view") or {}).get("live") and n_workers > 1:
        log(f"view.live=true: the trials run one after another (experiments.workers={n_workers} -> 1)")
        n_workers = 1  # one live page per run, fed by this process
    out = Path(plain["out_dir"])
    (out / "telemetry").mkdir(parents=True, exist_ok=True)
    write_text_atomic(out / "config.yaml", __import__("yaml").safe_dump(plain, sort_keys=False))
    seed = int(plain["seed"])
    counts = trials_per_path(task, exp)
    detectors = list(exp.get("detectors") or [plain["detector"]])
    variants = list(exp.get("variants") or ["paper"])
    for v in variants:
        with_variant(plain, v)  # validate names before running anything
    models = dict(exp.get("models") or {})
    _check_detectors(detectors, models)
    digest = config_digest(plain)
    k0 = int(exp.get("first_trial") or 0)
    mine = {p: n for p, n in counts.items() if trial_range(exp, n)}   # this job's paths
    calib = {p: calibrate(plain, p, seed, out, digest, k0) for p in mine}
    rows: list[dict] = []
    t_start = time.perf_counter()
    groups_todo = [(d, v, p, n) for d in detectors for v in variants for p, n in mine.items()]
    workers = min(n_workers, len(groups_todo))
    if workers > 1:
        log(f"{task}: {len(groups_todo)} (detector, variant, path) groups, {workers} at once "
            "(experiments.workers)")
        J = {p: calib[p][0].tolist() for p in counts}
        rows = run_groups_parallel(_run_group, plain, task, groups_todo, J, seed, exp, out,
                                   models, workers)
    else:
        for det_kind in detectors:
            base, shared = _detector_config(plain, det_kind, models)
            for variant in variants:
                vcfg = with_variant(base, variant)
                for path, n in mine.items():
                    rows += _run_path_trials(dict(vcfg, J=calib[path][0].tolist()), task, path,
                                             n, seed, exp, out, shared, det_kind, variant, digest)
    log(f"{task}: this job's {len(rows)} trials in {time.perf_counter() - t_start:.1f} s")
    keys = CENTERING_KEYS if task == "centering" else NAVIGATION_KEYS

    def build(all_rows: list[dict], calibration: dict) -> dict:
        """results.json of every row of the folder (this job's and other shards')."""
        return {"task": task, "seed": seed, "trials": all_rows,
                "groups": [g for g in _summarise_groups(all_rows, detectors, variants, counts, keys)
                           if g["n"]],
                "wall_bound": wall_bound_summary(all_rows), "calibration": calibration,
                "frame_wh": list(build_rig(plain, "A", seed).frame_wh)}

    results = merge_rows(out, digest, [(d, v, p) for d in detectors for v in variants
                                       for p in counts], list(counts), build)
    write_figures(results, out, plain)
    wb = results["wall_bound"]
    log(f"{task}: {len(results['trials'])} trials in {out} (this job: {len(rows)}); worst "
        f"wall-bound row {wb['worst_mm']:+.3f} mm ({wb['trial']}; <= {BOUND_TOL_MM} mm holds: "
        f"{wb['worst_mm'] <= BOUND_TOL_MM})")
    return results
