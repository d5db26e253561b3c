"""``lumenseg-export``: Hydra main around :func:`lumenseg.export.export.export_model`."""

from __future__ import annotations

import sys
from pathlib import Path

import hydra
from omegaconf import DictConfig, OmegaConf

from deploy.runlock import run_lock
from lumenseg.errors import check_runs_dir_arg, run_command
from lumenseg.paths import CONFIG_DIR


def resolve_out(cfg: DictConfig) -> Path:
    """cfg.out, else <run>/export for a run folder, <run>/export/<kind> for an experiment folder
    (run=runs/<name> kind=...), else runs_dir/name/export/<kind>."""
    if cfg.out:
        return Path(cfg.out)
    run = Path(cfg.run) if cfg.run else None
    if run is not None and (run / "checkpoint_final.pt").is_file():
        return run / "export"
    kind = cfg.kind or ("ensemble" if cfg.checkpoints else None)
    if kind is None:
        raise ValueError("out=PATH is required (or give kind=sf|mf|ensemble)")
    if run is not None and run.is_dir():
        return run / "export" / kind
    return Path(cfg.runs_dir) / cfg.name / "export" / kind


def run_export(cfg: DictConfig) -> int:
    """Export as configured; 0 on success, else a one-line message on stderr and the exit code
    of lumenseg.errors (2 bad input, including an output folder locked by another export; 1 a
    failure while exporting, e.g. the parity check)."""
    from lumenseg.export.export import export_model

    if bool(cfg.run) == bool(cfg.checkpoints):
        print("lumenseg-export: error: give exactly one of run=RUN_FOLDER_OR_CHECKPOINT or "
              "checkpoints=[SF,MF]", file=sys.stderr)
        return 2
    src = cfg.run if cfg.run else list(OmegaConf.to_container(cfg.checkpoints))
    try:
        out = resolve_out(cfg)
    except ValueError as e:
        print(f"lumenseg-export: error: {e}", file=sys.stderr)
        return 2
    report: dict = {}

    def _export() -> None:
        with run_lock(out, "export"):
            report.update(export_model(src, out, cfg))

    code = run_command("lumenseg-export", _export)
    if code:
        return code
    print(f"wrote {out / 'model.onnx'} + manifest.json (sha256 {report['manifest']['sha256'][:12]})")
    return 0


@hydra.main(version_base="1.3", config_path=str(CONFIG_DIR), config_name="export")
def _hydra_main(cfg: DictConfig) -> None:
    code = run_export(cfg)
    if code:
        sys.exit(code)


def hydra_dir_argv(argv: list[str]) -> list[str]:
    """With ``out=PATH`` (and no hydra.run.dir given), Hydra's own logs go under PATH/.hydra
    instead of runs/<name>/ (issue 14.8: they went to runs/default/ even with out=)."""
    outs = [a.split("=", 1)[1] for a in argv[1:] if a.startswith("out=")]
    if outs and outs[-1] and not any(a.startswith("hydra.run.dir=") for a in argv):
        return [*argv, f"hydra.run.dir={Path(outs[-1]) / '.hydra' / 'lumenseg-export'}"]
    return list(argv)


def main() -> None:
    sys.argv = hydra_dir_argv(sys.argv)
    check_runs_dir_arg("lumenseg-export", sys.argv)
    _hydra_main()


if __name__ == "__main__":
    main()
