"""The files of a run folder other than checkpoints: config.yaml, metrics.csv, curves.png, meta."""

from __future__ import annotations

import csv
import io
from collections.abc import Mapping, Sequence
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from deploy.plumbing.fileio import atomic_path, write_text_atomic
from deploy.preprocess import NORMALIZATION
from lumenseg.paths import repo_commit

METRIC_COLUMNS = ("epoch", "train_loss", "val_loss", "val_dsc", "lr", "seconds")




def write_config(run_dir: Path, cfg: DictConfig) -> None:
    """``config.yaml``: the resolved config of the run."""
    write_text_atomic(Path(run_dir) / "config.yaml", OmegaConf.to_yaml(cfg, resolve=True))


def write_metrics(run_dir: Path, history: Sequence[Mapping]) -> None:
    """``metrics.csv``: one row per epoch (epoch, train_loss, val_loss, val_dsc, lr, seconds)."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(METRIC_COLUMNS), lineterminator="\n")
    w.writeheader()
    for row in history:
        w.writerow({k: row.get(k, "") for k in METRIC_COLUMNS})
    write_text_atomic(Path(run_dir) / "metrics.csv", buf.getvalue())


def write_curves(run_dir: Path, history: Sequence[Mapping], title: str = "") -> None:
    """``curves.png``: train/val loss and val DSC against the epoch."""
    if not history:
        return
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ep = [r["epoch"] for r in history]
    fig, (a, b) = plt.subplots(1, 2, figsize=(9, 3.5))
    a.plot(ep, [r["train_loss"] for r in history], "o-", label="train")
    a.plot(ep, [r["val_loss"] for r in history], "s-", label="val")
    a.set_xlabel("epoch")
    a.set_ylabel("loss")
    a.legend()
    b.plot(ep, [r["val_dsc"] for r in history], "o-", color="C2")
    b.set_xlabel("epoch")
    b.set_ylabel("val DSC")
    b.set_ylim(0, 1)
    fig.suptitle(title)
    fig.tight_layout()
    try:
        with atomic_path(Path(run_dir) / "curves.png", suffix=".png") as tmp:
            fig.savefig(tmp, dpi=80)
    finally:
        plt.close(fig)


def build_meta(
    cfg: DictConfig,
    kind: str,
    filters: Sequence[int],
    mf_stem: str,
    image_size: Sequence[int],
    members: Mapping | None = None,
    member_filters: Mapping | None = None,
    **extra: object,
) -> dict:
    """The plain-JSON ``meta`` of a checkpoint (docs/contracts.md, "Run folders and checkpoints")."""
    meta = {
        "kind": kind,
        "image_size": [int(v) for v in image_size],
        "n_frames": int(cfg.data.n_frames),
        "filters": [int(f) for f in filters],
        "mf_stem": str(mf_stem),
        "normalization": dict(NORMALIZATION),
        "threshold": float(cfg.threshold),
        "members": {k: str(v) for k, v in (members or {}).items()},
        "split": str(cfg.split),
        "dataset": str(cfg.data.root),
        "commit": repo_commit(),
        "seed": int(cfg.seed),
        "loss": str(cfg.loss.name),
    }
    if member_filters:
        meta["member_filters"] = {k: [int(f) for f in v] for k, v in member_filters.items()}
    meta.update(extra)
    return meta
