"""The paper's experiments on the real rig and the HIL bench: ``task=centering|navigation
rig=hardware|hil``, trial by trial and operator-paced.

Per path: the operator mounts the mould (prompt), the robot goes to the straight pose at the
opening and J_hat is calibrated once (as in sim). Per trial: the robot goes back to the start
(bends straightened, stage retracted to 0 mm, then bent to the trial's start), the operator
confirms, the loop runs. Starts: centring - random bends (experiments.rig_start_bend_rev) with
the tip in front of the opening (stage at experiments.rig_start_stage_mm) until the *detected* centre is at least experiments.start_offset_px (at 640 px, scaled) from the image
centre, as the paper set them ("commanding the robot to point beyond a radial distance of 320
pixels from the center, detected by the center detection algorithm"), at most
experiments.rig_start_tries bends; navigation - a small random bend (experiments.nav_bend_rev).

Navigation needs the tracker and an accepted registration of each path (task=register): the
goal is the registered goal plane (the tip's z in the mould frame >= the mould's goal_mm), and
e_z, MAE, MaxAE, LDLJ, SPARC and NP come from the tracker samples at the tracker's rate
(telemetry/<trial>.tracker.csv, 40 Hz), registered to the mould frame, against the path model.
Outputs as in sim: results.json, table.md, response.png | paths.png, telemetry/<trial>.csv,
plus telemetry/<trial>.tracker.csv, <trial>.mp4 (the operator's view) and registration.json (a
copy of the entries used). The tracker wrappers are servo.rigs.tracked's, the results and the
paths figure servo.analysis.rig_results'.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from deploy.plumbing.config import plain_config
from deploy.plumbing.fileio import write_json_atomic, write_text_atomic
from servo.analysis.results_json import write_results_json
from servo.analysis.rig_metrics import rig_trial_metrics
from servo.analysis.rig_results import build_results, write_rig_paths_figure
from servo.analysis.tables import write_figures, write_table
from servo.experiments.bench import CalibrationFailed, trials_per_path, with_variant
from servo.experiments.operator import OperatorAbort, make_operator
from servo.experiments.registration import path_model, registration_for
from servo.loop.detection import make_detector, rig_fov, runtime_of
from servo.loop.run import build_rig, log, run_loop
from servo.loop.telemetry import read_telemetry
from servo.loop.types import State
from servo.rigs.base import RigFault
from servo.rigs.moves import centering_start, go_to_start
from servo.rigs.tracked import PolledTracker, RegisteredRig
from servo.rigs.tracker_record import read_record, record_path, registered_rows, write_record
from servo.view.live import live_view
from servo.view.recorder import make_view, video_on


class RigSessionFailed(RuntimeError):
    """The rig failed between trials (link lost, start not reached); the motors are stopped."""

    exit_code = 1  # deploy/plumbing/commands.py


def _view(plain: dict, rig, path: Path):
    """The trial's view: its MP4 (``view.video``: auto = on for a rig session) and the live page."""
    return make_view(plain, rig, path if video_on(plain, True) else None, live_view(plain, log))


def _check_rig_task(plain: dict) -> tuple[dict, list[str], dict]:
    """(trials per path, variants, registrations) of a rig session; bad input before anything
    moves."""
    task, kind = plain["task"], plain["rig"]["kind"]
    if kind not in ("hardware", "hil"):
        raise ValueError(f"run_rig_task: rig.kind must be hardware or hil, got {kind!r}")
    exp = plain.get("experiments") or {}
    counts = trials_per_path(task, exp)
    variants = list(exp.get("variants") or ["paper"])
    for v in variants:
        with_variant(plain, v)
    if exp.get("detectors") not in (None, [], [plain["detector"]]):
        raise ValueError("experiments.detectors: on rig=hardware|hil one detector per session "
                         "(set detector= and model_path=)")
    regs = {}
    if task == "navigation":
        regs = {p: dict(registration_for(plain, p)) for p in counts}
        if plain.get("goal_plane_mm") is not None:
            for e in regs.values():
                e["goal_mm"] = float(plain["goal_plane_mm"])
    return counts, variants, regs


class _RigSession:
    """One operator-paced session on the rig: a path at a time (mount, calibrate), its trials."""

    def __init__(self, plain: dict, regs: dict, out: Path) -> None:
        self.plain, self.regs, self.out = plain, regs, out
        self.task, self.kind = plain["task"], plain["rig"]["kind"]
        self.exp = plain.get("experiments") or {}
        self.seed = int(plain["seed"])
        self.det_kind = plain["detector"]
        self.max_t = self.exp.get("max_time_s") or (60.0 if self.task == "centering" else 400.0)
        self.lowpass_hz = plain["tracker_metrics"]["lowpass_hz"]
        self.move_kw = {"timeout_s": float(self.exp.get("move_timeout_s", 60.0))}
        self.rows: list[dict] = []
        self.calib: dict = {}
        self.frame_wh = None
        self.rig = None

    def _open_rig(self, path: str) -> None:
        """hil: a new simulated mould per path; hardware: the same rig for the session."""
        if self.rig is None or self.kind == "hil":
            if self.rig is not None:
                self.rig.close()
            self.rig = build_rig(self.plain, path, self.seed)
            if getattr(self.rig, "tracker", None) is not None:
                self.rig.tracker = PolledTracker(
                    self.rig.tracker, self.rig.clock,
                    rate_hz=(self.plain["rig"].get("tracker") or {}).get("rate_hz"))
        if self.task == "navigation" and getattr(self.rig, "tracker", None) is None:
            raise ValueError("task=navigation on the rig needs the EM tracker "
                             "(rig.tracker.enabled=true) for e_z and the goal plane")
        self.frame_wh = list(self.rig.frame_wh)

    def run_path(self, path: str, n: int, variants: list[str]) -> None:
        """Mount the mould, calibrate J_hat at the opening, run the path's trials."""
        plain = self.plain
        self._open_rig(path)
        rig = self.rig
        operator = make_operator(plain, rig, log)
        entry = self.regs.get(path)
        drive = RegisteredRig(rig, entry) if entry is not None else rig
        centerline = path_model(entry["model_path"], entry["goal_mm"]) if entry else None
        detector = make_detector(self.det_kind, plain.get("model_path"), rig, plain.get("threads"),
                                 noise_px=float(plain["rig"]["oracle_noise_px"] or 0.0),
                                 seed=self.seed, tta=str(plain.get("tta") or "none"),
                                 fov=rig_fov(plain["rig"]), **runtime_of(plain))
        operator.confirm(f"Path {path}: mount mould {path}" + (
            f" (registered {entry['time']}, corner RMS {entry['corner_rms_mm']:.2f} mm)"
            if entry else "") + "; the robot will straighten and retract to the opening")
        go_to_start(rig, [0.0, 0.0, 0.0], **self.move_kw)
        res = run_loop(dict(plain, J=None), drive, self.out / "telemetry" / f"calibration_{path}.csv",
                       self.seed, detector=detector,
                       overrides={"calibrate_only": True, "insertion": False, "max_time_s": 60.0},
                       view=make_view(plain, rig, None, live_view(plain, log)))
        if res.state != State.DONE:
            raise CalibrationFailed(f"calibration on path {path} failed: {res.reason}")
        self.calib[path] = (np.asarray(res.J), res.calibration)
        for variant in variants:
            vcfg = dict(with_variant(plain, variant), J=self.calib[path][0].tolist())
            for k in range(n):
                self._trial(vcfg, variant, path, k, n, operator, drive, detector, entry,
                            centerline)

    def _start(self, detector, s: int) -> tuple[list, str]:
        """Move to the trial's start: (q0, how it was chosen)."""
        if self.task == "centering":
            q0, rho0 = centering_start(self.rig, detector, s, self.exp, self.move_kw)
            return q0, f"detected offset {rho0:.0f} px"
        rng = np.random.default_rng([s, 23])
        a = rng.uniform(0.0, self.exp["nav_bend_rev"])
        phi = rng.uniform(0, 2 * np.pi)
        q0 = [float(a * np.cos(phi)), float(a * np.sin(phi)), 0.0]
        go_to_start(self.rig, q0, **self.move_kw)
        return q0, "at the opening"

    def _trial(self, vcfg: dict, variant: str, path: str, k: int, n: int, operator, drive,
               detector, entry, centerline) -> None:
        """One trial: start pose, the operator's go, the loop with tracker log and video, its row."""
        rig, out, task = self.rig, self.out, self.task
        s = self.seed * 10000 + "ABCD".index(path) * 100 + k
        trial = f"{self.det_kind}_{variant}_{path}_{k:02d}"
        q0, start = self._start(detector, s)
        operator.confirm(f"Trial {trial} ({k + 1}/{n}): robot at the start "
                         f"q0 = {np.round(q0, 3).tolist()} ({start}); run it")
        ov = ({"insertion": False, "on_timeout": "done", "max_time_s": self.max_t}
              if task == "centering" else {"insertion": True, "max_time_s": self.max_t})
        if hasattr(detector, "reset"):
            detector.reset()
        tel_path = out / "telemetry" / f"{trial}.csv"
        tracker = getattr(rig, "tracker", None)
        if tracker is not None:
            tracker.start_log()
        view = _view(vcfg, rig, out / f"{trial}.mp4")
        t0_clock = rig.clock.now()
        w0 = time.perf_counter()
        try:
            res = run_loop(vcfg, drive, tel_path, s, detector=detector, overrides=ov, view=view)
        finally:
            video = view.close() if view is not None else None
            samples = tracker.stop_log() if tracker is not None else []
        wall = time.perf_counter() - w0
        if tracker is not None:
            write_record(record_path(tel_path), registered_rows(samples, t0_clock, entry))
        row = {"outcome": res.state.value, "reason": res.reason,
               "sim_time_s": res.t_end, "wall_time_s": wall, "q0": list(q0),
               "telemetry": tel_path.name, "jacobian_updates": res.jacobian_updates,
               "tracker_samples": len(samples),
               "video": None if video is None else video.name}
        tel = read_telemetry(tel_path)
        trk = read_record(record_path(tel_path)) if tracker is not None else None
        try:
            row.update(rig_trial_metrics(task, tel, trk, centerline, self.lowpass_hz))
        except ValueError as e:
            row["metrics_error"] = str(e)
        row.update(trial=trial, detector=self.det_kind, variant=variant, path=path, seed=s)
        self.rows.append(row)
        log(f"{task} {trial}: {row['outcome']} ({row['reason']}), {row['sim_time_s']:.1f} s")


def _write_rig_results(session: _RigSession, variants: list[str], paths: list[str],
                       t_start: float, stopped: Exception | None) -> dict:
    """results.json, table.md and the figure of a (possibly stopped) session."""
    s, out = session, session.out
    results = build_results(s.task, s.seed, s.rows, s.kind, s.frame_wh, variants, paths,
                            {p: c[1] for p, c in s.calib.items()}, s.regs)
    results["wall_time_s"] = time.perf_counter() - t_start
    if stopped is not None:
        results["stopped"] = f"{type(stopped).__name__}: {stopped}"
    write_results_json(out / "results.json", results)
    write_table(results, out / "table.md")
    if s.task == "centering":
        write_figures(results, out, s.plain)
    else:
        write_rig_paths_figure(results, out)
    log(f"{s.task} on rig={s.kind}: {len(s.rows)} trials -> {out}")
    return results


def run_rig_task(cfg) -> dict:
    """task=centering|navigation on rig=hardware|hil; writes the outputs the sim experiments do."""
    plain = plain_config(cfg)
    counts, variants, regs = _check_rig_task(plain)
    out = Path(plain["out_dir"])
    (out / "telemetry").mkdir(parents=True, exist_ok=True)
    write_text_atomic(out / "config.yaml", __import__("yaml").safe_dump(plain, sort_keys=False))
    if regs:
        write_json_atomic(out / "registration.json", {"paths": regs}, sort_keys=False)
    session = _RigSession(plain, regs, out)
    t_start = time.perf_counter()
    stopped: Exception | None = None
    try:
        for path, n in counts.items():
            session.run_path(path, n, variants)
    except (RigFault, OperatorAbort) as e:
        if session.rig is None:
            raise           # the devices did not open: bad input (exit 2), nothing moved
        stopped = e
    finally:
        if session.rig is not None:
            session.rig.close()
    results = _write_rig_results(session, variants, list(counts), t_start, stopped)
    if isinstance(stopped, OperatorAbort):
        raise stopped
    if stopped is not None:
        raise RigSessionFailed(f"the session stopped after {len(session.rows)} trials: {stopped} "
                               f"(results of those trials in {out})") from stopped
    return results


