"""What ``lumenseg-export`` does with its config (configs/export.yaml): where the model folder
goes, the export under that folder's lock, and where Hydra's own logs go."""

from __future__ import annotations

from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from deploy.plumbing.runlock import run_lock
from lumenseg.export.options import check_export_options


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


def check_export_config(cfg: DictConfig) -> None:
    """Bad export settings (ValueError naming the key), before anything is written:
    lumenseg-export runs it before Hydra starts, and run_export again."""
    if bool(cfg.run) == bool(cfg.checkpoints):
        raise ValueError("give exactly one of run=RUN_FOLDER_OR_CHECKPOINT or "
                         "checkpoints=[SF,MF]")
    check_export_options(cfg)


def run_export(cfg: DictConfig) -> dict:
    """Export as configured (bad input: ValueError, before anything is written; the output
    folder is locked while the export runs); returns export_model's report."""
    from lumenseg.export.export import export_model  # lazy: torch, onnx

    check_export_config(cfg)
    src = cfg.run if cfg.run else list(OmegaConf.to_container(cfg.checkpoints))
    out = resolve_out(cfg)
    with run_lock(out, "export"):
        report = export_model(src, out, cfg)
    print(f"wrote {out / 'model.onnx'} + manifest.json (sha256 {report['manifest']['sha256'][:12]})")
    return report


def hydra_dir_argv(argv: list[str]) -> list[str]:
    """With ``out=PATH`` (and no hydra.run.dir given), Hydra's own logs go under PATH/.hydra
    instead of runs/<name>/ (issue 14.8: they went to runs/default/ even with out=)."""
    outs = [a.split("=", 1)[1] for a in argv[1:] if a.startswith("out=")]
    if outs and outs[-1] and not any(a.startswith("hydra.run.dir=") for a in argv):
        return [*argv, f"hydra.run.dir={Path(outs[-1]) / '.hydra' / 'lumenseg-export'}"]
    return list(argv)
