"""``lumenseg-evaluate``: thin Hydra main around :func:`lumenseg.evaluation.evaluate.run_evaluation`."""

from __future__ import annotations

import sys

import hydra
from omegaconf import DictConfig

from lumenseg.paths import CONFIG_DIR


@hydra.main(version_base="1.3", config_path=str(CONFIG_DIR), config_name="evaluate")
def _hydra_main(cfg: DictConfig) -> None:
    from lumenseg.evaluation.evaluate import run_evaluation

    try:
        run_evaluation(cfg)
    except ValueError as e:  # EvaluationError, CheckpointError, DatasetError: bad input
        print(f"lumenseg-evaluate: error: {e}", file=sys.stderr)
        sys.exit(2)


def main() -> None:
    _hydra_main()


if __name__ == "__main__":
    main()
