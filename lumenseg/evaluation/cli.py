"""``lumenseg-evaluate``, ``lumenseg-cv`` and ``lumenseg-ablate``: one call each of the shared
command shape (deploy/plumbing/commands.py) around the logic of its module."""

from deploy.plumbing.commands import hydra_command


def main() -> None:
    """``lumenseg-evaluate``: score the models on the held-out test cases (configs/evaluate.yaml)."""
    hydra_command("lumenseg-evaluate", "evaluate", "lumenseg.evaluation.evaluate:run_evaluation",
                  check="lumenseg.data.splits:check_data_split")


def cv_main() -> None:
    """``lumenseg-cv``: the cross-validation grid, always a multirun (configs/cv.yaml)."""
    from lumenseg.evaluation.cv import cv_argv  # lazy: the command starts without hydra/matplotlib

    hydra_command("lumenseg-cv", "cv", "lumenseg.evaluation.cv:run_cv", argv_hook=cv_argv,
                  check="lumenseg.data.splits:check_data_split")


def ablate_main() -> None:
    """``lumenseg-ablate``: the paper's whole protocol, skipping what is done (configs/ablate.yaml)."""
    hydra_command("lumenseg-ablate", "ablate", "lumenseg.evaluation.ablate:ablate_task",
                  check="lumenseg.data.splits:check_data_split")


if __name__ == "__main__":
    main()
