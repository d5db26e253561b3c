"""``lumenseg-train``: the thin Hydra main around :func:`lumenseg.training.loop.train`.

Exit codes (lumenseg.errors): 2 bad input (dataset, config value, run folder locked by another
run, an unwritable runs_dir), 1 a failure while training (non-finite loss, disk full).
"""

from __future__ import annotations

import sys

import hydra
from omegaconf import DictConfig

from lumenseg.errors import check_runs_dir_arg, run_command
from lumenseg.paths import CONFIG_DIR


@hydra.main(version_base="1.3", config_path=str(CONFIG_DIR), config_name="train")
def _hydra_main(cfg: DictConfig) -> None:
    from .loop import train

    code = run_command("lumenseg-train", train, cfg)
    if code:
        sys.exit(code)


def main() -> None:
    check_runs_dir_arg("lumenseg-train", sys.argv)
    _hydra_main()


if __name__ == "__main__":
    main()
