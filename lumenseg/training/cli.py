"""``lumenseg-train``: train an SF / MF model, or assemble (or train) the SF+MF ensemble
(configs/train.yaml; exit codes and errors: deploy/plumbing/commands.py)."""

from deploy.plumbing.commands import hydra_command


def main() -> None:
    hydra_command("lumenseg-train", "train", "lumenseg.training.loop:train",
                  check="lumenseg.data.splits:check_data_split")


if __name__ == "__main__":
    main()
