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
copy of the entries used).
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np

from deploy.config import plain_config
from deploy.fileio import write_json_atomic, write_text_atomic
from servo.control import scaled_px
from servo.loop import State
from servo.rig_metrics import read_tracker_csv, rig_trial_metrics, write_tracker_csv
from servo.rig_moves import centering_start, go_to_start
from servo.run import build_rig, log, split_controller
from servo.telemetry import read_telemetry

RIG_LABELS = {"hil": "HIL bench (hardware code path, emulated devices)", "hardware": "real rig"}


class RigSessionFailed(RuntimeError):
    """The rig failed between trials (link lost, start not reached); the motors are stopped."""

    exit_code = 1  # deploy/commands.py


class PolledTracker:
    """Owns a tracker wrapper (``pose()``) in a thread polling at ``poll_hz``; ``pose()`` returns the
    newest sample; between ``start_log()`` and ``stop_log()`` every new sample (t on ``clock``,
    position mm) is kept, i.e. the tracker's own rate (40 Hz), not the control rate."""

    def __init__(self, inner, clock, poll_hz: float = 100.0):
        self.inner, self.clock, self.period = inner, clock, 1.0 / float(poll_hz)
        self.tool = getattr(inner, "tool", 0)
        self._lock = threading.Lock()
        self._latest = None
        self._log: list | None = None
        self._stop = threading.Event()
        self._poll()
        self.thread = threading.Thread(target=self._run, daemon=True, name="tracker")
        self.thread.start()

    def _poll(self) -> None:
        pose = self.inner.pose()
        t = self.clock.now()
        with self._lock:
            new = pose is not None and (self._latest is None
                                        or not np.array_equal(pose[0], self._latest[0]))
            self._latest = pose
            if new and self._log is not None:
                self._log.append((t, *np.asarray(pose[0], float).tolist()))

    def _run(self) -> None:
        while not self._stop.wait(self.period / max(getattr(self.clock, "speed", 1.0), 1.0)):
            try:
                self._poll()
            except Exception:
                with self._lock:
                    self._latest = None

    def pose(self):
        with self._lock:
            return self._latest

    def start_log(self) -> None:
        with self._lock:
            self._log = []

    def stop_log(self) -> list:
        with self._lock:
            out, self._log = self._log or [], None
        return out

    def close(self) -> None:
        self._stop.set()
        self.thread.join(timeout=1.0)
        self.inner.close()


class RegisteredRig:
    """A rig whose tip pose is the tracker's, registered to the mould frame; the goal is the
    registered goal plane z >= goal_mm. Raw tracker positions go to telemetry as trk_x/y/z."""

    def __init__(self, rig, entry: dict):
        self.rig, self.entry = rig, entry
        self.clock, self.frame_wh = rig.clock, rig.frame_wh
        self.R, self.t = np.asarray(entry["R"], float), np.asarray(entry["t"], float)
        self.goal_mm = float(entry["goal_mm"])

    def __getattr__(self, name):
        return getattr(self.rig, name)

    def read_frame(self):
        return self.rig.read_frame()

    def command(self, qdot) -> None:
        self.rig.command(qdot)

    def joints(self):
        return self.rig.joints()

    def stop(self) -> None:
        self.rig.stop()

    def _raw(self):
        tr = getattr(self.rig, "tracker", None)
        return None if tr is None else tr.pose()

    def tip_pose(self):
        pose = self._raw()
        if pose is None:
            return None
        return self.R @ np.asarray(pose[0], float) + self.t, self.R @ np.asarray(pose[1], float)

    def goal_reached(self) -> bool:
        p = self.tip_pose()
        return p is not None and float(p[0][2]) >= self.goal_mm

    def telemetry(self) -> dict:
        out = dict(self.rig.telemetry()) if hasattr(self.rig, "telemetry") else {}
        pose = self._raw()
        p = [None] * 3 if pose is None else [float(x) for x in pose[0]]
        out.update(trk_x=p[0], trk_y=p[1], trk_z=p[2])
        return out


def _loop(plain: dict, rig, tel_path: Path, seed: int, detector, overrides: dict, view=None):
    from servo.jacobian import CalibrationConfig
    from servo.loop import LoopConfig
    from servo.view import ViewedLoop

    ctrl, ju = split_controller(plain["controller"])
    loop_d = dict(plain.get("loop") or {})
    loop_d.update(overrides)
    loop_d["jacobian_update"] = ju
    J = plain.get("J")
    loop = ViewedLoop(rig, detector, ctrl, LoopConfig.from_dict(loop_d),
                      CalibrationConfig.from_dict(plain.get("calibration")), tel_path,
                      J=None if J is None else np.asarray(J, dtype=float), log=log, view=view)
    return loop.run()


def _view(plain: dict, rig, path: Path):
    from servo.control import ControlConfig
    from servo.view import OperatorView

    vc = dict(plain["view"])
    if not (vc["video"] or vc["window"]):
        return None
    ctrl, _ = split_controller(plain["controller"])
    cc = ctrl if isinstance(ctrl, ControlConfig) else ControlConfig.from_dict(ctrl)
    w = rig.frame_wh[0]
    d = scaled_px(cc.delta_px, w)
    return OperatorView(path if vc["video"] else None, float(vc["fps"]), rig.frame_wh,
                        d, cc.delta_c_ratio * d, bool(vc["window"]))


def _check_rig_task(plain: dict) -> tuple[dict, list[str], dict]:
    """(trials per path, variants, registrations) of a rig session; bad input before anything
    moves."""
    from servo.experiments import trials_per_path, with_variant
    from servo.registration import registration_for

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
        self.lowpass_hz = plain["rig_metrics"]["lowpass_hz"]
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
                self.rig.tracker = PolledTracker(self.rig.tracker, self.rig.clock)
        if self.task == "navigation" and getattr(self.rig, "tracker", None) is None:
            raise ValueError("task=navigation on the rig needs the EM tracker "
                             "(rig.tracker.enabled=true) for e_z and the goal plane")
        self.frame_wh = list(self.rig.frame_wh)

    def run_path(self, path: str, n: int, variants: list[str]) -> None:
        """Mount the mould, calibrate J_hat at the opening, run the path's trials."""
        from servo.detection import make_detector
        from servo.experiments import CalibrationFailed, with_variant
        from servo.operator import make_operator
        from servo.registration import path_model

        plain = self.plain
        self._open_rig(path)
        rig = self.rig
        operator = make_operator(plain, rig, log)
        entry = self.regs.get(path)
        drive = RegisteredRig(rig, entry) if entry is not None else rig
        centerline = path_model(entry["model_path"], entry["goal_mm"]) if entry else None
        detector = make_detector(self.det_kind, plain.get("model_path"), rig, plain.get("threads"),
                                 noise_px=float(plain["rig"]["oracle_noise_px"] or 0.0),
                                 seed=self.seed)
        operator.confirm(f"Path {path}: mount mould {path}" + (
            f" (registered {entry['time']}, corner RMS {entry['corner_rms_mm']:.2f} mm)"
            if entry else "") + "; the robot will straighten and retract to the opening")
        go_to_start(rig, [0.0, 0.0, 0.0], **self.move_kw)
        res = _loop(dict(plain, J=None), drive, self.out / "telemetry" / f"calibration_{path}.csv",
                    self.seed, detector, {"calibrate_only": True, "insertion": False,
                                          "max_time_s": 60.0})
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
            res = _loop(vcfg, drive, tel_path, s, detector, ov, view)
        finally:
            video = view.close() if view is not None else None
            samples = tracker.stop_log() if tracker is not None else []
        wall = time.perf_counter() - w0
        if tracker is not None:
            write_tracker_csv(out / "telemetry" / f"{trial}.tracker.csv", samples, t0_clock, entry)
        row = {"outcome": res.state.value, "reason": res.reason,
               "sim_time_s": res.t_end, "wall_time_s": wall, "q0": list(q0),
               "telemetry": tel_path.name, "jacobian_updates": res.jacobian_updates,
               "tracker_samples": len(samples),
               "video": None if video is None else video.name}
        tel = read_telemetry(tel_path)
        trk = (read_tracker_csv(out / "telemetry" / f"{trial}.tracker.csv")
               if tracker is not None else None)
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
    from servo.report import write_figures, write_table

    s, out = session, session.out
    results = build_results(s.task, s.seed, s.rows, s.kind, s.frame_wh, variants, paths,
                            {p: c[1] for p, c in s.calib.items()}, s.regs)
    results["wall_time_s"] = time.perf_counter() - t_start
    if stopped is not None:
        results["stopped"] = f"{type(stopped).__name__}: {stopped}"
    write_json_atomic(out / "results.json", results, sort_keys=False)
    write_table(results, out / "table.md")
    if s.task == "centering":
        write_figures(results, out, s.plain)
    else:
        write_rig_paths_figure(results, out)
    log(f"{s.task} on rig={s.kind}: {len(s.rows)} trials -> {out}")
    return results


def run_rig_task(cfg) -> dict:
    """task=centering|navigation on rig=hardware|hil; writes the outputs the sim experiments do."""
    from servo.operator import OperatorAbort
    from servo.rigs.base import RigFault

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


def build_results(task: str, seed: int, rows: list, kind: str, frame_wh, variants, paths,
                  calibration: dict, regs: dict) -> dict:
    """results.json of a rig experiment: trials, per (detector, variant, path) groups."""
    from servo.trial_metrics import CENTERING_KEYS, NAVIGATION_KEYS, summarise

    keys = CENTERING_KEYS if task == "centering" else NAVIGATION_KEYS
    groups = []
    dets = list(dict.fromkeys(r["detector"] for r in rows))
    for det in dets:
        for variant in variants:
            for path in paths:
                sel = [r for r in rows if (r["detector"], r["variant"], r["path"]) == (det, variant, path)]
                if sel:
                    groups.append({"detector": det, "variant": variant, "path": path,
                                   **summarise(sel, keys)})
    return {"task": task, "seed": seed, "rig": kind, "rig_label": RIG_LABELS.get(kind, kind),
            "trials": rows, "groups": groups, "calibration": calibration,
            "frame_wh": frame_wh or [], "registration": {p: {k: e[k] for k in
                                                                  ("corner_rms_mm", "time", "mould",
                                                                   "goal_mm", "model_path")}
                                                              for p, e in regs.items()}}


def write_rig_paths_figure(results: dict, out: Path) -> Path | None:
    """paths.png: the registered tracker path of each path's first trial over the path model."""
    from servo.registration import path_model
    from servo.report import _plt, _save

    rows = results["trials"]
    first = {}
    for r in rows:
        first.setdefault(r["path"], r)
    if not first:
        return None
    plt = _plt()
    fig, axes = plt.subplots(2, len(first), figsize=(3.2 * len(first), 5), squeeze=False)
    for j, (p, r) in enumerate(first.items()):
        f = out / "telemetry" / r["telemetry"].replace(".csv", ".tracker.csv")
        reg = (results.get("registration") or {}).get(p, {})
        c = path_model(reg.get("model_path", p), float(reg.get("goal_mm", 130.0)), 0.5)
        for i in (0, 1):
            a = axes[i, j]
            a.plot(c[:, 2], c[:, i], "k--", lw=1, label="path model")
            if f.is_file():
                trk = read_tracker_csv(f)
                a.plot(trk["z"], trk["x" if i == 0 else "y"], "C0", lw=1, label="tip (EM, registered)")
            a.set_ylabel("xy"[i] + " (mm, mould frame)")
            a.set_xlabel("z (mm)")
        axes[0, j].set_title(f"path {p} ({r['outcome']})")
    axes[0, 0].legend(fontsize=7)
    fig.tight_layout()
    path = out / "paths.png"
    _save(fig, path)
    plt.close(fig)
    return path
