"""``lumenseg-cv``: case-grouped cross-validation over learning rate x batch size, as a Hydra multirun.

Each (model, lr, batch size, fold) is one Hydra job that calls ``lumenseg.training.train`` with
``run_dir = <runs_dir>/<name>/cv/<model>/lr<lr>_bs<bs>/fold_<k>`` and ``split = fold_<k>``. The
sweep is built from the config lists ``cv.models``, ``cv.lr``, ``cv.batch_size``, ``cv.folds``
(``hydra.sweeper.params`` in configs/cv.yaml), so any Hydra launcher runs it: basic (default,
one after the other), joblib (``hydra/launcher=joblib``, parallel on one machine) or submitit
(``hydra/launcher=slurm``, a SLURM cluster). A finished job is skipped on a re-run (train skips
finished runs; a requeued job resumes from its own folder's checkpoint_latest.pt). After the
sweep, a Hydra callback aggregates ``cv/summary.json`` and ``cv/table.md``;
``lumenseg-cv aggregate=true`` aggregates alone.

Selection uses each fold's *final-epoch* validation DSC (train's ``final_val_dsc``: the weights
of the last epoch, after early stopping), averaged over folds. The best-epoch DSC
(``best_val_dsc``; lumenseg-train's checkpoint_best.pt, and checkpoint_final.pt, which holds those
best weights) is chosen on that same fold's validation frames, so it is the maximum of a noisy
curve and an optimistic estimate; it is reported next to it for comparison but never used to choose.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np
from hydra.experimental.callback import Callback
from omegaconf import DictConfig, OmegaConf, open_dict

from deploy.plumbing.commands import classify, error
from deploy.plumbing.fileio import write_json_atomic, write_text_atomic
from lumenseg.data.format import read_json
from lumenseg.data.splits import ensure_splits, load_splits
from lumenseg.evaluation.report import cv_table

CV_KINDS = ("sf", "mf")
RESULT_FILE = "cv_result.json"

OmegaConf.register_new_resolver("csv", lambda xs: ",".join(str(x) for x in xs), replace=True)


class CVError(ValueError):
    """A cross-validation config or state that cannot be used."""


def point_name(lr: float, batch_size: int) -> str:
    """Folder name of a grid point, e.g. ``lr0.001_bs8``."""
    return f"lr{float(lr):g}_bs{int(batch_size)}"


def cv_dir(runs_dir: str | Path, name: str) -> Path:
    return Path(runs_dir) / name / "cv"


def job_run_dir(runs_dir, name: str, kind: str, lr: float, batch_size: int, fold: int) -> Path:
    """``<runs_dir>/<name>/cv/<kind>/lr<lr>_bs<bs>/fold_<k>``."""
    return cv_dir(runs_dir, name) / kind / point_name(lr, batch_size) / f"fold_{int(fold)}"


def check_cv_config(cfg: DictConfig) -> list[int]:
    """Validate the grid and the folds against splits.json (created if missing); return folds."""
    cv = cfg.cv
    for key in ("models", "lr", "batch_size", "folds"):
        v = cv.get(key)
        if v is None or len(v) == 0:
            raise CVError(f"cv.{key}: expected a non-empty list, got {v!r}")
    bad = [m for m in cv.models if m not in CV_KINDS]
    if bad:
        raise CVError(f"cv.models: {bad} cannot be cross-validated; expected a subset of "
                      f"{list(CV_KINDS)} (the ensemble is assembled from the retrained SF and MF)")
    from lumenseg.training.validate import check_data  # lazy: torch

    check_data(cfg, cv.models)  # the dataset check first (cached), before splits.json is made
    splits = load_splits(ensure_splits(cfg.data, cfg.runs_dir, cfg.name))
    n = len(splits["folds"])
    folds = [int(f) for f in cv.folds]
    out = [f for f in folds if not 0 <= f < n]
    if out:
        raise CVError(f"cv.folds: {out} do not exist; runs/{cfg.name}/splits.json has {n} folds "
                      f"(0..{n - 1})")
    return folds


def job_config(cfg: DictConfig) -> DictConfig:
    """The train config of this job: split = fold_<k>, run_dir in the CV tree."""
    kind = str(cfg.model.kind)
    if kind not in CV_KINDS:
        raise CVError(f"model={kind}: cross-validation trains only {list(CV_KINDS)}")
    job = OmegaConf.create(OmegaConf.to_container(cfg, resolve=False))
    with open_dict(job):
        job.split = f"fold_{int(cfg.fold)}"
        job.run_dir = str(job_run_dir(cfg.runs_dir, cfg.name, kind, cfg.train.lr,
                                      cfg.train.batch_size, cfg.fold))
    return job


def run_job(cfg: DictConfig) -> dict:
    """Train one (model, grid point, fold) and record its result next to the run."""
    from lumenseg.training import train  # lazy: torch

    check_cv_config(cfg)
    job = job_config(cfg)
    res = dict(train(job))
    rec = {"kind": str(cfg.model.kind), "lr": float(cfg.train.lr),
           "batch_size": int(cfg.train.batch_size), "fold": int(cfg.fold),
           **{k: res.get(k) for k in ("run_dir", "epochs", "best_val_dsc", "final_val_dsc")}}
    write_json_atomic(Path(job.run_dir) / RESULT_FILE, rec)
    print(f"[cv] {rec['kind']} {point_name(rec['lr'], rec['batch_size'])} fold {rec['fold']}: "
          f"final val DSC {rec['final_val_dsc']}" + (" (already done)" if res.get("skipped") else ""),
          flush=True)
    return {**rec, "skipped": bool(res.get("skipped"))}


def _mean_std(values: list[float]) -> tuple[float | None, float | None]:
    if not values:
        return None, None
    a = np.asarray(values, dtype=float)
    return float(a.mean()), float(a.std(ddof=0))


def aggregate(cfg: DictConfig) -> dict:
    """Collect every job's result into cv/summary.json and cv/table.md; pick the best point.

    The chosen point per model is the complete grid point (all folds done) with the highest mean
    validation DSC of the final checkpoints; ties go to the first in grid order. std: population
    (ddof = 0) over folds, as scikit-learn's ``cv_results_``.
    """
    cv = cfg.cv
    folds = [int(f) for f in cv.folds]
    out: dict = {"name": cfg.name, "n_folds": len(folds), "folds": folds,
                 "selection": "highest mean over folds of the final-epoch validation DSC "
                              "(train's final_val_dsc)",
                 "models": {}}
    for kind in cv.models:
        grid = []
        for lr in cv.lr:
            for bs in cv.batch_size:
                vals, best = {}, {}
                for f in folds:
                    p = job_run_dir(cfg.runs_dir, cfg.name, kind, lr, bs, f) / RESULT_FILE
                    if p.is_file():
                        rec = read_json(p, "cv job result")
                        if rec.get("final_val_dsc") is not None:
                            vals[str(f)] = float(rec["final_val_dsc"])
                        if rec.get("best_val_dsc") is not None:
                            best[str(f)] = float(rec["best_val_dsc"])
                mean, std = _mean_std(list(vals.values()))
                grid.append({"lr": float(lr), "batch_size": int(bs), "folds": vals,
                             "n": len(vals), "complete": len(vals) == len(folds),
                             "mean": mean, "std": std,
                             "best_epoch_mean": _mean_std(list(best.values()))[0]})
        complete = [g for g in grid if g["complete"]]
        chosen = max(complete, key=lambda g: g["mean"]) if complete else None
        out["models"][str(kind)] = {
            "grid": grid,
            "chosen": None if chosen is None else {k: chosen[k] for k in
                                                   ("lr", "batch_size", "mean", "std")},
        }
    d = cv_dir(cfg.runs_dir, cfg.name)
    write_json_atomic(d / "summary.json", out)
    write_text_atomic(d / "table.md", cv_table(out))
    print(f"[cv] summary: {d / 'summary.json'}  table: {d / 'table.md'}", flush=True)
    return out


def chosen(summary: Mapping, kind: str) -> dict:
    """The chosen {lr, batch_size} for ``kind``; CVError if the CV is incomplete."""
    c = summary["models"].get(kind, {}).get("chosen")
    if not c:
        raise CVError(f"cross-validation of {kind!r} has no complete grid point: run lumenseg-cv "
                      "until every (lr, batch size, fold) job has finished")
    return c


class AggregateCallback(Callback):
    """Hydra callback: create splits.json before the sweep, aggregate after it."""

    # Hydra turns exceptions raised in callbacks into warnings; SystemExit stops the sweep.
    def on_multirun_start(self, config: DictConfig, **kwargs) -> None:
        if not config.get("aggregate"):
            _or_exit(check_cv_config, config)

    def on_multirun_end(self, config: DictConfig, **kwargs) -> None:
        _or_exit(aggregate, config)


def _or_exit(fn, cfg: DictConfig):
    try:
        return fn(cfg)
    except Exception as e:  # one line and the exit code of deploy.plumbing.commands
        code, msg = classify(e)
        error("lumenseg-cv", msg)
        raise SystemExit(code) from None


def run_cv(cfg: DictConfig) -> dict:
    """One job of the grid (``aggregate=true``: only the summary of the finished jobs)."""
    return aggregate(cfg) if cfg.get("aggregate") else run_job(cfg)


_NO_SWEEP = ("-m", "--multirun", "-h", "--help", "--hydra-help", "-c", "--cfg", "-i", "--info",
             "--shell-completion", "-sc", "aggregate=true", "aggregate=True")


def cv_argv(argv: list[str]) -> list[str]:
    """The command line of ``lumenseg-cv``: always a multirun (the grid), unless
    ``aggregate=true`` or a Hydra info flag."""
    if not any(a in _NO_SWEEP or a.startswith("--cfg") for a in argv[1:]):
        return [argv[0], "--multirun", *argv[1:]]
    return list(argv)
