"""One servo run from a config: build rig + detector + loop, run, write the run folder.

Folder (``out_dir``, default runs/<name>/servo/<task>/): config.yaml, telemetry.csv,
summary.json (outcome, reason, J_hat and its quality, navigation metrics in sim), path.png (sim).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from deploy.plumbing.config import plain_config
from deploy.plumbing.fileio import write_json_atomic, write_text_atomic
from deploy.plumbing.runlock import run_lock
from servo.analysis.metrics import navigation_metrics
from servo.analysis.plots import plot_tip_path
from servo.control.jacobian import CalibrationConfig
from servo.control.law import split_controller
from servo.loop.detection import make_detector, rig_fov, runtime_of
from servo.loop.rate import check_detector_rate
from servo.loop.servo_loop import ServoLoop
from servo.loop.telemetry import read_telemetry
from servo.loop.types import LoopConfig, LoopResult, State
from servo.loop.validate import check_servo_config
from servo.rigs.hardware import open_hardware
from servo.rigs.hil import open_hil
from servo.rigs.simulated import build_sim_rig
from servo.view.live import live_view
from servo.view.recorder import ViewedLoop, make_view, video_on


def log(msg: str) -> None:
    print(f"[servo] {msg}", file=sys.stderr, flush=True)


def build_rig(cfg: Mapping, phantom_id: str | None = None, seed: int | None = None, q0=None):
    """The rig named by cfg["rig"]["kind"]: sim (SimRig), hil (HilRig) or hardware (HardwareRig)."""
    rig_cfg = dict(cfg["rig"])
    kind = rig_cfg.get("kind")
    if kind == "sim":
        return build_sim_rig(rig_cfg, phantom_id or cfg["phantom_id"], cfg["hue"],
                             int(cfg["seed"] if seed is None else seed), q0)
    if kind == "hardware":
        return open_hardware(rig_cfg)
    if kind == "hil":
        return open_hil(rig_cfg, phantom_id or cfg["phantom_id"], cfg["hue"],
                        int(cfg["seed"] if seed is None else seed))
    raise ValueError(f"rig.kind: expected 'sim', 'hil' or 'hardware', got {kind!r}")


def run_loop(cfg: Mapping, rig, telemetry_path: Path, seed: int = 0, detector=None,
             overrides: Mapping | None = None, view=None) -> LoopResult:
    """Run the loop on ``rig`` with the config's controller/loop/calibration (+ ``overrides``
    of the loop keys) and the config's detector (unless one is given); ``view``: an
    OperatorView (servo.view.recorder) fed every tick."""
    ctrl, ju = split_controller(cfg["controller"])
    loop_d = dict(cfg.get("loop") or {})
    loop_d.update(dict(overrides or {}))
    loop_d["jacobian_update"] = ju
    if detector is None:
        detector = make_detector(cfg["detector"], cfg.get("model_path"), rig, cfg.get("threads"),
                                 noise_px=float(cfg["rig"]["oracle_noise_px"] or 0.0),
                                 seed=seed, max_area=ctrl.max_area,
                                 tta=str(cfg.get("tta") or "none"), fov=rig_fov(cfg["rig"]),
                                 **runtime_of(cfg))
    if getattr(detector, "runtime", None):  # deploy.LumenDetector: which backend/precision
        log(f"detector runtime {getattr(detector, 'runtime_label', detector.runtime)} "
            f"({detector.choice.reason})")
    loop_cfg = LoopConfig.from_dict(loop_d)
    check_detector_rate(rig, detector, loop_cfg.rate_hz)  # real-time rigs, before anything moves
    J = cfg.get("J")
    args = (rig, detector, ctrl, loop_cfg,
            CalibrationConfig.from_dict(cfg.get("calibration")), telemetry_path)
    kw = {"J": None if J is None else np.asarray(J, dtype=float), "log": log}
    loop = ServoLoop(*args, **kw) if view is None else ViewedLoop(*args, view=view, **kw)
    return loop.run()


def sim_metrics(rig, telemetry_path: Path) -> dict:
    """Navigation metrics of a sim run from its telemetry (ground-truth tip)."""
    tel = read_telemetry(telemetry_path)
    tip = np.stack([tel["tip_x"], tel["tip_y"], tel["tip_z"]], axis=1)
    m = navigation_metrics(tel["t"][:-1], tip[:-1], rig.centerline(), tel["state"][:-1],
                           tel["contact"][:-1])
    m["progress_mm"] = float(rig.world.progress_mm)
    return m


def run_once(cfg: Mapping) -> dict:
    """``task=run``: one loop on the configured rig; returns the summary written to disk.

    Every setting is checked before the rig is opened (ValueError: bad input). ``summary.json``
    is written on every exit path: DONE, ABORT (including a stop signal and an abort on the
    first tick), and an exception after the folder was created (outcome ERROR, re-raised).
    The folder is locked for the run (deploy.plumbing.runlock).
    """
    plain = plain_config(cfg)
    check_servo_config(plain)
    out = Path(plain["out_dir"])
    with run_lock(out, "servo run"):
        return _run_once(plain, out)


def _run_once(plain: dict, out: Path) -> dict:
    from omegaconf import OmegaConf

    write_text_atomic(out / "config.yaml", OmegaConf.to_yaml(OmegaConf.create(plain)))
    summary: dict = {"outcome": "ERROR", "reason": "the run did not start",
                     "rig": plain["rig"]["kind"], "detector": plain["detector"],
                     "phantom": plain.get("phantom_id"), "model": plain.get("model_path"),
                     "telemetry": "telemetry.csv"}
    t_wall = time.perf_counter()
    try:
        rig = build_rig(plain)
        view = make_view(plain, rig, out / "run.mp4" if video_on(plain, True) else None,
                         live_view(plain, log))
        try:
            res = run_loop(plain, rig, out / "telemetry.csv", int(plain["seed"]), view=view)
        finally:
            if view is not None:
                video = view.close()
                summary["video"] = None if video is None else video.name
            close = getattr(rig, "close", None)
            if callable(close):
                close()
        wall = time.perf_counter() - t_wall
        summary.update({
            "outcome": res.state.value, "reason": res.reason, "signal": res.signal,
            "sim_time_s": res.t_end, "wall_time_s": wall,
            "realtime_factor": res.t_end / wall if wall > 0 else None,
            "steps": res.steps, "J_hat_px_per_rev": res.J, "calibration": res.calibration,
            "time_in_state_s": res.time_in_state, "jacobian_updates": res.jacobian_updates,
            "error": res.error})
        bench = getattr(rig, "bench", None)
        if isinstance(bench, dict) and "firmware" in bench:     # the HIL bench's physics thread
            summary["hil_physics"] = bench["firmware"].stats()
        if plain["rig"]["kind"] == "sim":
            try:
                summary["metrics"] = sim_metrics(rig, out / "telemetry.csv")
                _plot_sim(rig, out, f"path {plain.get('phantom_id')} - {res.state.value}")
                summary["figure"] = "path.png"
            except Exception as e:  # e.g. a run that aborted on its first tick
                summary["metrics_error"] = f"{type(e).__name__}: {e}"
        log(f"{res.state.value}: {res.reason}; {res.t_end:.1f} s simulated in {wall:.1f} s -> {out}")
    except BaseException as e:
        summary["reason"] = f"{type(e).__name__}: {e}"
        raise
    finally:
        write_json_atomic(out / "summary.json", summary, sort_keys=False)
    return summary


def _plot_sim(rig, out: Path, title: str) -> None:
    tel = read_telemetry(out / "telemetry.csv")
    keep = np.array([s != "CALIBRATE" for s in tel["state"]])
    tip = np.stack([tel["tip_x"], tel["tip_y"], tel["tip_z"]], axis=1)[keep]
    plot_tip_path(tip, rig.centerline(), np.asarray(tel["e_mm"], dtype=float)[keep],
                  out / "path.png", title)


def exit_code(summary: Mapping) -> int:
    """0 when the run ended DONE, 3 on ABORT (a stop signal included)."""
    return 0 if summary.get("outcome") == State.DONE.value else 3
