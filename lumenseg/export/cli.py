"""``lumenseg-export``: a trained model -> verified ONNX model folder (configs/export.yaml;
exit codes and errors: deploy/plumbing/commands.py)."""

from deploy.plumbing.commands import hydra_command
from lumenseg.export.task import hydra_dir_argv


def main() -> None:
    hydra_command("lumenseg-export", "export", "lumenseg.export.task:run_export",
                  argv_hook=hydra_dir_argv, check="lumenseg.export.task:check_export_config")


if __name__ == "__main__":
    main()
