"""``lumenseg-servo``: visual servoing on the simulated (default) or the real rig (Hydra).

    lumenseg-servo detector=oracle phantom=A                 # sim, ground-truth masks
    lumenseg-servo model=runs/x/export rig=sim phantom=D     # sim, exported network
    lumenseg-servo rig=hardware dry_run=true                 # check devices, move nothing
    lumenseg-servo task=centering|navigation ...             # the paper's experiments
    lumenseg-servo task=register rig=hil|hardware phantom=B  # EM tracker to mould registration
    lumenseg-servo task=report runs=runs/x/servo/navigation  # tables and figures from telemetry

``model=`` and ``phantom=`` are shorthands for ``model_path=`` and ``phantom_id=`` (configs/model
and configs/phantom are config groups of other commands, so Hydra would read them as groups).
"""

from __future__ import annotations

import sys
from pathlib import Path

import hydra
from omegaconf import DictConfig, OmegaConf

CONFIG_DIR = Path(__file__).resolve().parents[1] / "configs"
ALIASES = {"model": "model_path", "phantom": "phantom_id"}


def rewrite_argv(argv: list[str]) -> list[str]:
    """Map the shorthand overrides (model=, phantom=) to their config keys."""
    out = list(argv[:1])
    for a in argv[1:]:
        key, sep, val = a.partition("=")
        out.append(f"{ALIASES[key]}={val}" if sep and key in ALIASES else a)
    return out


def servo_main(cfg: DictConfig) -> int:
    """Dispatch on cfg.task and cfg.dry_run; returns the process exit code."""
    from servo.experiments import CalibrationFailed
    from servo.experiments_rig import RigSessionFailed
    from servo.operator import OperatorAbort
    from servo.registration import RegistrationRefused
    from servo.rigs.base import RigFault
    from servo.signals import stop_requested, stop_signals

    try:
        with stop_signals():  # SIGTERM/SIGHUP/SIGINT: the loop stops the motors, then ABORT
            return _dispatch(cfg)
    except (ValueError, FileNotFoundError, RigFault) as e:
        print(f"lumenseg-servo: error: {e}", file=sys.stderr)
        return 3 if stop_requested() else 2
    except (RegistrationRefused, OperatorAbort, RigSessionFailed) as e:
        print(f"lumenseg-servo: {e}", file=sys.stderr)
        return 1
    except CalibrationFailed as e:
        print(f"lumenseg-servo: aborted: {e}", file=sys.stderr)
        return 3


def _dispatch(cfg: DictConfig) -> int:
    from servo.run import exit_code, log, run_once
    from servo.signals import stop_requested
    from servo.validate import check_servo_config

    if cfg.task in ("run", "centering", "navigation") and not cfg.dry_run:
        check_servo_config(cfg)  # every numeric setting, before any device is opened
    if cfg.rig.kind == "sim":  # contact and robot parameters: a config error before any run
        from servo.sim.contact import ContactParams
        from servo.sim.robot import RobotParams

        ContactParams.from_dict(dict((cfg.rig.get("phantom") or {}).get("wall") or {}))
        RobotParams.from_dict(OmegaConf.to_container(cfg.rig.robot, resolve=True))
    if cfg.dry_run:
        if cfg.rig.kind != "hardware":
            raise ValueError("dry_run=true checks real devices: use it with rig=hardware")
        from servo.rigs.hardware import dry_run

        report = dry_run(OmegaConf.to_container(cfg.rig, resolve=True), log=log)
        return 0 if report["ok"] else 1  # a device failed its check
    if cfg.task == "run":
        return exit_code(run_once(cfg))
    if cfg.task in ("centering", "navigation"):
        from deploy.runlock import run_lock

        with run_lock(cfg.out_dir, f"servo {cfg.task} experiment"):
            if cfg.rig.kind in ("hardware", "hil"):
                from servo.experiments_rig import run_rig_task

                run_rig_task(cfg)
            else:
                from servo.experiments import run_task

                run_task(cfg)
        return 3 if stop_requested() else 0
    if cfg.task == "register":
        from servo.registration import run_register

        run_register(OmegaConf.to_container(cfg, resolve=True), log=log)
        return 0
    if cfg.task == "report":
        from servo.report_runs import run_report

        run_report(OmegaConf.to_container(cfg, resolve=True), log=log)
        return 0
    raise ValueError(f"task: expected run, centering, navigation, register or report, "
                     f"got {cfg.task!r}")


@hydra.main(version_base="1.3", config_path=str(CONFIG_DIR), config_name="servo")
def _hydra_main(cfg: DictConfig) -> None:
    code = servo_main(cfg)
    if code:
        sys.exit(code)


def main() -> None:
    sys.argv = rewrite_argv(sys.argv)
    _hydra_main()


if __name__ == "__main__":
    main()
