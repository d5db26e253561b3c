"""What ``lumenseg-servo`` does with its config (configs/servo.yaml): one function per
``task=`` (run, centering, navigation, register, report) and the hardware dry run.

Exit codes (deploy/plumbing/commands.py): 0 DONE; 1 a device failed the dry run, a registration was
refused, the operator or the rig ended a session; 2 bad input (a setting, a locked run folder, a
device that cannot be opened); 3 ABORT (the loop stopped the robot; a calibration that failed;
an error while a stop signal was being handled).
"""

from __future__ import annotations

from pathlib import Path

from omegaconf import DictConfig

from deploy.plumbing.commands import ABORTED, run_command
from deploy.plumbing.config import plain_config
from deploy.plumbing.runlock import run_lock
from servo.analysis.report import run_report
from servo.experiments.bench import run_task
from servo.experiments.registration import run_register
from servo.experiments.rig import run_rig_task
from servo.loop.run import exit_code, log, run_once
from servo.loop.signals import stop_requested, stop_signals
from servo.loop.validate import check_servo_config
from servo.rigs.base import RigFault
from servo.rigs.hardware import check_hardware_config, dry_run
from servo.world.contact import ContactParams
from servo.world.phantom import PAPER_PATHS
from servo.world.robot import RobotParams


class StoppedBySignal(RuntimeError):
    """An error raised while a stop signal (SIGTERM/SIGHUP/SIGINT) was being handled."""

    exit_code = ABORTED


def servo_main(cfg: DictConfig) -> int:
    """Run the configured task; returns the process exit code (errors printed as one line)."""
    return run_command("lumenseg-servo", servo_task, cfg)


def servo_task(cfg: DictConfig) -> int:
    """Dispatch on cfg.task and cfg.dry_run with the stop signals routed to the loop (it stops
    the motors, then ABORT); returns the exit code of a finished task."""
    with stop_signals():
        try:
            return _dispatch(cfg)
        except (ValueError, FileNotFoundError, RigFault) as e:
            if stop_requested():
                raise StoppedBySignal(str(e)) from e
            raise


def _check_sim(cfg: DictConfig) -> None:
    """Contact and robot parameters of the sim rig: a config error before any run."""
    ContactParams.from_dict(dict((cfg.rig.get("phantom") or {}).get("wall") or {}), "rig.phantom.wall")
    RobotParams.from_dict(plain_config(cfg.rig.robot), "rig.robot")


def _dry_run(cfg: DictConfig) -> int:
    if cfg.rig.kind != "hardware":
        raise ValueError("dry_run=true checks real devices: use it with rig=hardware")

    report = dry_run(plain_config(cfg.rig), log=log)
    return 0 if report["ok"] else 1  # a device failed its check


def _experiment(cfg: DictConfig) -> int:
    # a sim table's shards (servo.experiments.shards) share the folder: each holds its own lock
    lock_dir = (Path(cfg.out_dir) / "rows" / f"job_{int(cfg.experiments.first_trial or 0):03d}"
                if cfg.rig.kind == "sim" else cfg.out_dir)
    with run_lock(lock_dir, f"servo {cfg.task} experiment"):
        if cfg.rig.kind in ("hardware", "hil"):
            run_rig_task(cfg)
        else:
            run_task(cfg)
    return ABORTED if stop_requested() else 0


def _run(cfg: DictConfig) -> int:
    return exit_code(run_once(cfg))


def _register(cfg: DictConfig) -> int:
    run_register(plain_config(cfg), log=log)
    return 0


def _report(cfg: DictConfig) -> int:
    run_report(plain_config(cfg), log=log)
    return 0


TASKS = {"run": _run, "centering": _experiment, "navigation": _experiment,
         "register": _register, "report": _report}


def check_servo_task(cfg: DictConfig) -> None:
    """Every check of a ``lumenseg-servo`` config that needs no device and writes nothing
    (ValueError naming the key): the task, the path, every numeric setting, the sim rig's
    contact and robot parameters, a hardware rig's keys. lumenseg-servo runs it before Hydra
    starts (deploy.plumbing.preflight) and again in :func:`servo_task` (the Python API)."""
    if cfg.task not in TASKS:
        raise ValueError(f"task={cfg.task}: expected run, centering, navigation, register or report")
    pid = cfg.get("phantom_id")
    if pid is not None and str(pid).upper() not in PAPER_PATHS:
        raise ValueError(f"phantom_id={pid}: expected one of {', '.join(PAPER_PATHS)} "
                         "(the paper's paths; configs/mould/<path>.yaml)")
    if cfg.task in ("run", "centering", "navigation") and not cfg.dry_run:
        check_servo_config(cfg)  # every setting, before any device is opened (run_once again)
    if cfg.rig.kind == "sim":
        _check_sim(cfg)
    if cfg.dry_run and cfg.rig.kind == "hardware":
        check_hardware_config(plain_config(cfg.rig))


def _dispatch(cfg: DictConfig) -> int:
    check_servo_task(cfg)
    if cfg.dry_run:
        return _dry_run(cfg)
    return TASKS[cfg.task](cfg)
