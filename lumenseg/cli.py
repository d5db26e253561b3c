"""``lumenseg-synth``, ``lumenseg-collect`` and ``lumenseg-demo``: one call each of the shared
command shape (deploy/plumbing/commands.py) around the logic of its module."""

from deploy.plumbing.commands import hydra_command
from servo.cli import RENAMED


def synth_main() -> None:
    """``lumenseg-synth``: render a synthetic dataset (configs/synth.yaml)."""
    hydra_command("lumenseg-synth", "synth", "lumenseg.data.synth_task:run_synth",
                  check="lumenseg.data.synth:check_synth_config")


def collect_main() -> None:
    """``lumenseg-collect``: closed-loop data aggregation on the simulated bench (configs/collect.yaml)."""
    hydra_command("lumenseg-collect", "collect", "lumenseg.collection.task:run_collect", renamed=RENAMED)


def demo_main() -> None:
    """``lumenseg-demo``: the whole pipeline on simulated data (configs/demo.yaml)."""
    hydra_command("lumenseg-demo", "demo", "lumenseg.demo:demo_task")
