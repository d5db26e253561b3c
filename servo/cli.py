"""``lumenseg-servo``: visual servoing on the simulated (default) or the real rig (Hydra).

    lumenseg-servo detector=oracle phantom_id=A                 # sim, ground-truth masks
    lumenseg-servo model_path=runs/x/export rig=sim phantom_id=D  # sim, exported network
    lumenseg-servo rig=hardware dry_run=true                    # check devices, move nothing
    lumenseg-servo task=centering|navigation ...                # the paper's experiments
    lumenseg-servo task=register rig=hil|hardware phantom_id=B  # EM tracker to mould registration
    lumenseg-servo task=report runs=runs/x/servo/navigation     # tables and figures from telemetry

The logic is :mod:`servo.tasks`; exit codes and one-line errors: deploy/plumbing/commands.py. The old
shorthands ``model=`` and ``phantom=`` (configs/model and configs/phantom are config groups of
other commands) were removed: they are refused with the key's name, ``model_path=`` / ``phantom_id=``.
"""

from deploy.plumbing.commands import hydra_command

RENAMED = {"model": "model_path", "phantom": "phantom_id"}  # refused, with the new name


def main() -> None:
    hydra_command("lumenseg-servo", "servo", "servo.tasks:servo_task", renamed=RENAMED,
                  check="servo.tasks:check_servo_task")


if __name__ == "__main__":
    main()
