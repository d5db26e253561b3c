"""``lumenseg-train``: the thin Hydra main around :func:`lumenseg.training.loop.train`."""

from __future__ import annotations

import sys

import hydra
from omegaconf import DictConfig

from lumenseg.data.format import DatasetError
from lumenseg.paths import CONFIG_DIR

from .checkpoint import CheckpointError
from .engine import NonFiniteLossError


@hydra.main(version_base="1.3", config_path=str(CONFIG_DIR), config_name="train")
def main(cfg: DictConfig) -> None:
    from .loop import train

    try:
        train(cfg)
    except (NonFiniteLossError, CheckpointError, DatasetError, ValueError) as e:
        print(f"lumenseg-train: error: {e}", file=sys.stderr, flush=True)
        sys.exit(1)


if __name__ == "__main__":
    main()
