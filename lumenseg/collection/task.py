"""``lumenseg-collect``'s task dispatch: ``task=collect | evaluate | rounds`` (the one place that
knows both lumenseg.collection.collect and lumenseg.collection.rounds, so neither imports the other
back)."""

from __future__ import annotations

from omegaconf import DictConfig

from lumenseg.collection.collect import closed_loop, collect, log
from lumenseg.collection.rounds import run_rounds


def run_collect(cfg: DictConfig) -> None:
    """``lumenseg-collect``: dispatch on ``task`` (collect | evaluate | rounds)."""
    task = str(cfg.task)
    if task == "collect":
        collect(cfg)
    elif task == "evaluate":
        s = closed_loop(cfg)
        log(f"closed loop: {s['summary']}")
    elif task == "rounds":
        run_rounds(cfg)
    else:
        raise ValueError(f"task: expected collect, evaluate or rounds, got {task!r}")


if __name__ == "__main__":  # python -m lumenseg.collection.task is lumenseg-collect (lumenseg/cli.py)
    from lumenseg.cli import collect_main

    collect_main()
