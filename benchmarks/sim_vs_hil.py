"""The same navigation trial on the simulated rig and on the HIL bench (issue 27's goal: "the
same result whether a trial ran in sim or on the HIL rig, MAE within 0.1 mm, LDJ/SPARC within
0.3 on the same seed").

    python benchmarks/sim_vs_hil.py [--paths A B C D] [--variants potential_paper extended] \
        [--noise-mm 0 0.28] [--tag PREFIX ...] [--runs-dir runs/sim_vs_hil] [--resume] \
        [--reuse-sim TAG] [--analyse-only] [--sim-with-hil-j] [--out benchmarks/results/sim_vs_hil.json]

Per path, trial 0 (seed ``seed * 10000 + path * 100``, the rig runner has no first_trial),
``detector=oracle``, 160x120 camera, the default 10 Hz loop, run through the project's own
command (``python -m servo.cli``): ``task=navigation rig=sim`` once, and ``task=register
rig=hil`` then ``task=navigation rig=hil`` once (the HIL runs in real time: its commands run
at ``nice -n -10``, the sim's at ``nice -n 10``; a path's sim and HIL trials run at the same
time, the paths one after another). ``--noise-mm`` is the tracker noise of both
rigs (``rig.tracker_noise_mm`` on sim, ``rig.tracker.noise_mm`` on the HIL; 0 = the clean
comparison of the two rigs' motion). Both trials' metrics are then computed by the one
pipeline (servo.analysis.tracked_metrics on each ``<trial>.tracker.csv``, read by
servo.rigs.tracker_record, low-passed at ``tracker_metrics.lowpass_hz``) against the same path
model (the registered path of servo.experiments.registration.path_model); the rows each runner
wrote are kept beside. For the HIL trial the same record is also put through the pipeline in the
bench's true world frame (the hidden tracker transform, HIL ground truth): the part of a
difference that is the registration's. Writes one JSON (temp file + rename) with the date,
commit, load averages, the exact commands and, per path and variant, both rigs' metrics and
their differences against the goal's tolerances. ``--sim-with-hil-j`` (noise 0 only) runs the
sim trial once more with the HIL's calibrated J_hat (servo.experiments.bench.run_trial), which
tells a calibration difference from a motion-model one; ``--reuse-sim TAG`` runs only the HIL and
links the (deterministic) sim trials of run-folder tag TAG. A measurement, not a test.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import yaml  # noqa: E402

from deploy.plumbing.fileio import write_json_atomic  # noqa: E402

#: The goal's tolerances |sim - hil| (issue 27): MAE in mm, LDJ (both readings) and SPARC.
TOLERANCES = {"mae": 0.1, "ldlj": 0.3, "ldlj_paper": 0.3, "sparc": 0.3}
#: Reported beside, without a tolerance in the goal.
OTHER_KEYS = ("maxae", "np_count", "np_per_m", "ct", "path_mm", "fs_hz", "tracker_samples")
PATHS = ("A", "B", "C", "D")
COMMON = ("detector=oracle", "rig.camera.width=160", "rig.camera.height=120",
          "experiments.max_time_s=250")


def compare(sim: dict, hil: dict, tolerances: dict = TOLERANCES,
            others=OTHER_KEYS) -> dict:
    """Per metric {sim, hil, diff (hil - sim), tol, ok}: ok = |diff| <= tol (None where the goal
    sets no tolerance, or a value is missing / not finite); ``all_ok`` over the toleranced ones
    (False when one of them is missing)."""
    out: dict = {}
    for k in (*tolerances, *others):
        a, b = sim.get(k), hil.get(k)
        finite = all(isinstance(v, int | float) and np.isfinite(v) for v in (a, b))
        d = float(b) - float(a) if finite else None
        tol = tolerances.get(k)
        out[k] = {"sim": a, "hil": b, "diff": d, "tol": tol,
                  "ok": None if tol is None else (finite and abs(d) <= tol)}
    out["all_ok"] = all(out[k]["ok"] is True for k in tolerances)
    return out


def record_metrics(record: dict, t_end: float, path: str, lowpass_hz) -> dict:
    """The one pipeline on a tracker record (read_record: its registered tip x, y, z) for
    t in [0, t_end] s, against path_model(path, the mould's goal plane)."""
    from servo.analysis.tracked_metrics import tracked_navigation_metrics
    from servo.experiments.registration import load_mould, path_model

    goal = load_mould(path)["goal_mm"]
    return tracked_navigation_metrics(record, t_end, path_model(path, goal), lowpass_hz)


def hil_true_frame(record: dict, tracker_seed: int, max_translation_mm: float) -> dict:
    """The HIL record with x, y, z replaced by the tracker samples mapped back through the bench's
    hidden tracker-from-world transform (servo.rigs.hil.random_rigid): the world frame, no
    registration error."""
    from servo.rigs.hil import random_rigid

    R, t = random_rigid(tracker_seed, max_translation_mm)
    p = np.stack([record["x_trk"], record["y_trk"], record["z_trk"]], axis=1)
    w = (p - t) @ R          # R^T (p - t), row-wise
    return {**record, "x": w[:, 0], "y": w[:, 1], "z": w[:, 2]}


def servo_command(nice: int, overrides: list[str]) -> list[str]:
    """``nice -n K python -m servo.cli overrides...`` (this interpreter), K such that the
    command runs at niceness ``nice`` whatever this process's own is (nice -n is relative)."""
    return ["nice", "-n", str(nice - os.nice(0)), sys.executable, "-m", "servo.cli", *overrides]


def trial_commands(path: str, variants: list[str], noise_mm: float, runs_dir: str, tag: str
                   ) -> dict[str, list[list[str]]]:
    """The commands of one path: {"sim": [navigation], "hil": [register, navigation]}."""
    var = f"experiments.variants=[{','.join(variants)}]"
    nav = ["task=navigation", f"experiments.paths=[{path}]", "experiments.trials=1", var,
           *COMMON, f"runs_dir={runs_dir}"]
    sim = servo_command(10, [*nav, "rig=sim", "experiments.first_trial=0", "experiments.workers=1",
                             f"rig.tracker_noise_mm={noise_mm:g}", f"name={tag}_sim_{path}"])
    hil_name = f"name={tag}_hil_{path}"
    hil_common = ["rig=hil", f"rig.tracker.noise_mm={noise_mm:g}", hil_name]
    reg = servo_command(-10, ["task=register", f"phantom_id={path}", *COMMON[:3],
                              f"runs_dir={runs_dir}", *hil_common])
    hil = servo_command(-10, [*nav, *hil_common, "operator_auto=true"])
    return {"sim": [sim], "hil": [reg, hil]}


def _uptime() -> str:
    return subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()


def _run_chain(cmds: list[list[str]], log_path: Path) -> subprocess.Popen:
    """Run the commands one after another (``&&``) in the background, output to ``log_path``."""
    line = " && ".join(shlex.join(c) for c in cmds)
    env = dict(os.environ, PYTHONPATH=str(ROOT), OMP_NUM_THREADS="1")
    return subprocess.Popen(["bash", "-c", line], cwd=ROOT, env=env,
                            stdout=open(log_path, "w"), stderr=subprocess.STDOUT)


def _trial_files(folder: Path, variant: str, path: str) -> tuple[Path, Path]:
    tel = folder / "telemetry" / f"oracle_{variant}_{path}_00.csv"
    return tel, tel.with_name(tel.stem + ".tracker.csv")


def analyse(runs_dir: Path, tag: str, path: str, variant: str, lowpass_hz) -> dict:
    """Both rigs' trial of (path, variant) through the one pipeline, and their comparison."""
    from servo.loop.telemetry import read_telemetry
    from servo.rigs.tracker_record import read_record

    out: dict = {}
    rec = {}
    for rig in ("sim", "hil"):
        folder = runs_dir / f"{tag}_{rig}_{path}" / "servo" / "navigation"
        res = json.loads((folder / "results.json").read_text())
        row = next(r for r in res["trials"] if r["variant"] == variant and r["path"] == path)
        tel_f, trk_f = _trial_files(folder, variant, path)
        tel = read_telemetry(tel_f)
        t_end = float(tel["t"][-1])
        rec[rig] = (read_record(trk_f), t_end)
        m = record_metrics(rec[rig][0], t_end, path, lowpass_hz)
        keep = ("outcome", "reason", "sim_time_s", "wall_time_s", "q0", "seed", "success",
                *TOLERANCES, *OTHER_KEYS)
        out[rig] = {"metrics": {k: m[k] for k in (*TOLERANCES, *OTHER_KEYS) if k in m},
                    "runner_row": {k: row.get(k) for k in keep if k in row},
                    "calibration_J": res.get("calibration", {}).get(path, {}).get("J"),
                    "files": [str(tel_f), str(trk_f)],
                    # where the trial started: the joints and the detected offset (px) at t = 0
                    "start": {"q": [float(tel[k][0]) for k in ("q1", "q2", "q3")],
                              "rho_px": float(tel["rho"][0])}}
        if rig == "hil":
            conf = yaml.safe_load((folder / "config.yaml").read_text())
            tc = conf["rig"]["tracker"]
            true = hil_true_frame(rec[rig][0], int(tc["seed"]), float(tc["max_translation_mm"]))
            mt = record_metrics(true, t_end, path, lowpass_hz)
            out["hil_world_frame"] = {k: mt[k] for k in (*TOLERANCES, *OTHER_KEYS) if k in mt}
            lags = np.asarray(tel.get("phys_lag_s", []), dtype=float)
            lags = lags[np.isfinite(lags)]
            out["hil"]["phys_lag_s"] = ({"median": float(np.median(lags)),
                                         "max": float(np.max(lags))} if lags.size else None)
    out["compare"] = compare(out["sim"]["metrics"], out["hil"]["metrics"])
    out["compare_hil_world_frame"] = compare(out["sim"]["metrics"], out["hil_world_frame"])
    return out


def sim_with_j(path: str, variant: str, J, noise_mm: float, out_dir: Path) -> dict:
    """Diagnosis: the sim's trial 0 of ``path`` again, with J_hat given (the HIL's calibration)
    instead of the sim's own, through the bench's own trial (servo.experiments.bench.run_trial,
    as ``task=navigation rig=sim`` runs it); its metrics by the one pipeline."""
    from hydra import compose, initialize_config_dir

    from deploy.plumbing.config import CONFIG_DIR, plain_config
    from servo.experiments.bench import navigation_start, run_trial, with_variant
    from servo.loop.telemetry import read_telemetry
    from servo.rigs.tracker_record import read_record, record_path

    over = ["task=navigation", "rig=sim", *COMMON, f"rig.tracker_noise_mm={noise_mm:g}",
            f"runs_dir={out_dir}"]
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        plain = plain_config(compose("servo", overrides=over))
    vcfg = dict(with_variant(plain, variant), J=[list(map(float, r)) for r in J])
    seed = int(plain["seed"]) * 10000 + "ABCD".index(path) * 100
    tel = out_dir / f"oracle_{variant}_{path}_00_hilJ.csv"
    tel.parent.mkdir(parents=True, exist_ok=True)
    done = tel.with_suffix(".row.json")      # a trial run before with this J_hat is not run again
    row = json.loads(done.read_text()) if done.is_file() else None
    if row is None or row.get("J") != vcfg["J"]:
        row = run_trial(vcfg, "navigation", path, seed,
                        navigation_start(vcfg, seed, plain["experiments"]), tel, None)
        row = {"J": vcfg["J"], "outcome": row["outcome"], "reason": row["reason"],
               "date_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
               "uptime_after": _uptime()}
        write_json_atomic(done, row)
    m = record_metrics(read_record(record_path(tel)), float(read_telemetry(tel)["t"][-1]), path,
                       plain["tracker_metrics"]["lowpass_hz"])
    return {**row, "metrics": {k: m[k] for k in (*TOLERANCES, *OTHER_KEYS) if k in m}}


def _commit() -> str:
    def git(*a):
        return subprocess.run(["git", *a], cwd=ROOT, capture_output=True, text=True).stdout.strip()
    dirty = git("status", "--porcelain", "--untracked-files=no")
    return git("rev-parse", "--short", "HEAD") + (" (with uncommitted changes)" if dirty else "")


def _check(a) -> None:
    for p in a.paths:
        if p not in PATHS:
            raise ValueError(f"--paths: unknown path {p!r}; expected some of {', '.join(PATHS)}")
    from servo.experiments.bench import variants as known
    for v in a.variants:
        if v not in known():
            raise ValueError(f"--variants: unknown variant {v!r}; expected some of {known()}")
    for n in a.noise_mm:
        if not (np.isfinite(n) and n >= 0):
            raise ValueError(f"--noise-mm={n}: expected a number >= 0 (mm per axis)")
    if a.out.suffix != ".json":
        raise ValueError(f"--out {a.out}: expected a .json file")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--paths", nargs="+", default=["A"])
    ap.add_argument("--variants", nargs="+", default=["potential_paper"])
    ap.add_argument("--noise-mm", type=float, nargs="+", default=[0.0, 0.28],
                    help="tracker noise levels (mm per axis), one run of every path each")
    ap.add_argument("--lowpass-hz", type=float, default=2.0)
    ap.add_argument("--runs-dir", type=Path, default=Path("runs/sim_vs_hil"))
    ap.add_argument("--tag", nargs="+", default=[""],
                    help="run-folder prefixes: folders <prefix>n<noise>_<rig>_<path>, one set each")
    ap.add_argument("--analyse-only", action="store_true",
                    help="re-read the run folders of an earlier call, run nothing")
    ap.add_argument("--sim-with-hil-j", action="store_true",
                    help="diagnosis (noise 0 only): also run the sim trial with the HIL's J_hat")
    ap.add_argument("--reuse-sim", metavar="TAG", default=None,
                    help="run only the HIL; the sim trials are those of run-folder tag TAG")
    ap.add_argument("--resume", action="store_true",
                    help="do not run a path again whose <tag>_<path>.run.json exists")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/sim_vs_hil.json")
    a = ap.parse_args(argv)
    try:
        _check(a)
    except ValueError as e:
        print(f"sim_vs_hil: {e}", file=sys.stderr)
        return 2
    runs_dir = a.runs_dir if a.runs_dir.is_absolute() else ROOT / a.runs_dir
    runs_dir.mkdir(parents=True, exist_ok=True)
    res = {"goal": "sim vs HIL on the same seed: |MAE| <= 0.1 mm, |LDJ|, |SPARC| <= 0.3 (issue 27)",
           "tolerances": TOLERANCES, "lowpass_hz": a.lowpass_hz, "trial": 0,
           "commit": _commit(), "date_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
           "uptime_start": _uptime(), "runs": {}}
    for prefix in a.tag:
        for noise in a.noise_mm:
            tag = prefix + f"n{noise:g}".replace(".", "p")
            res["runs"][tag] = level = {"noise_mm": noise, "tag": tag, "paths": {}}
            for path in a.paths:
                level["paths"][path] = _one_path(a, runs_dir, tag, path, noise)
    res["uptime_end"] = _uptime()
    res["date_end_utc"] = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    write_json_atomic(a.out, res)
    print(f"-> {a.out}")
    return 0


def _one_path(a, runs_dir: Path, tag: str, path: str, noise: float) -> dict:
    """Run (unless --analyse-only) and analyse one path at one noise level."""
    cmds = trial_commands(path, a.variants, noise, str(runs_dir), tag)
    link = runs_dir / f"{tag}_sim_{path}"
    if a.reuse_sim and not link.exists():   # the sim is deterministic: another tag's trial
        link.symlink_to(f"{a.reuse_sim}_sim_{path}")
    if link.is_symlink():
        cmds["sim"] = []
    entry = {"commands": {k: [shlex.join(c) for c in v] for k, v in cmds.items()}}
    if link.is_symlink():
        entry["sim_reused_from"] = os.readlink(link)
    info_f = runs_dir / f"{tag}_{path}.run.json"       # when and how loaded this path ran
    if not a.analyse_only and not (a.resume and info_f.is_file()):
        info = {"date_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                "uptime_before": _uptime(), "commit": _commit()}
        w0 = time.perf_counter()
        procs = {k: _run_chain(v, runs_dir / f"{tag}_{k}_{path}.log") for k, v in cmds.items()
                 if v}
        codes = {k: p.wait() for k, p in procs.items()}
        info.update(uptime_after=_uptime(), exit_codes=codes, wall_s=time.perf_counter() - w0)
        if any(codes.values()):
            print(f"sim_vs_hil: path {path}: exit codes {codes} (logs in {runs_dir})",
                  file=sys.stderr)
            return {**entry, **info}
        write_json_atomic(info_f, info)
    if info_f.is_file():
        entry.update(json.loads(info_f.read_text()))
    for v in a.variants:
        entry[v] = analyse(runs_dir, tag, path, v, a.lowpass_hz)
        if a.sim_with_hil_j and noise == 0:
            d = sim_with_j(path, v, entry[v]["hil"]["calibration_J"], noise,
                           runs_dir / f"{tag}_simhilJ_{path}")
            d["compare_to_hil"] = compare(d["metrics"], entry[v]["hil"]["metrics"])
            d["compare_to_sim"] = compare(entry[v]["sim"]["metrics"], d["metrics"])
            entry[v]["sim_with_hil_J"] = d
            print(f"noise {noise:g} {path} {v}: sim with the HIL's J_hat vs HIL: all within "
                  f"{d['compare_to_hil']['all_ok']}", flush=True)
        c = entry[v]["compare"]
        print(f"noise {noise:g} {path} {v}: " + ", ".join(
            f"{k} {c[k]['sim']:.3f}/{c[k]['hil']:.3f} ({'ok' if c[k]['ok'] else 'NOT'})"
            for k in TOLERANCES) + f"; all within: {c['all_ok']}", flush=True)
    return entry


if __name__ == "__main__":
    raise SystemExit(main())
