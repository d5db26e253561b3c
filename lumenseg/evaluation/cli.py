"""``lumenseg-evaluate``: thin Hydra main around :func:`lumenseg.evaluation.evaluate.run_evaluation`."""

from __future__ import annotations

import sys

import hydra
from omegaconf import DictConfig

from lumenseg.errors import check_runs_dir_arg, run_command
from lumenseg.paths import CONFIG_DIR


@hydra.main(version_base="1.3", config_path=str(CONFIG_DIR), config_name="evaluate")
def _hydra_main(cfg: DictConfig) -> None:
    from lumenseg.evaluation.evaluate import run_evaluation

    code = run_command("lumenseg-evaluate", run_evaluation, cfg)  # exit codes: lumenseg.errors
    if code:
        sys.exit(code)


def main() -> None:
    check_runs_dir_arg("lumenseg-evaluate", sys.argv)
    _hydra_main()


if __name__ == "__main__":
    main()
