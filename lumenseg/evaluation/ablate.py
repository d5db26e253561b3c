"""``lumenseg-ablate``: splits -> CV -> retrain SF/MF -> joint ensemble + plain average -> evaluate,
skipping what is done.

Every stage is skipped when its output exists: a CV job or a final run that finished (train
skips it), an ensemble newer than its members, an evaluation whose summary.json was made from
the same checkpoint files. The last line printed points at report.md.
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from deploy.plumbing.fileio import write_json_atomic
from lumenseg.data.format import load_dataset, read_json
from lumenseg.data.splits import ensure_splits, load_splits, split_items
from lumenseg.evaluation.cv import CV_KINDS, aggregate, check_cv_config, chosen, run_job
from lumenseg.evaluation.parallel import parallel_workers, run_jobs

Composer = Callable[[Sequence[str]], DictConfig]
# overrides that the ablation sets itself for each stage (a user's value would be ambiguous)
_CONTROLLED = ("model", "train.lr", "train.batch_size", "fold", "split", "run_dir", "force")


class AblationError(ValueError):
    """Bad input for the ablation, found before any work starts."""


def _log(msg: str) -> None:
    print(f"[ablate] {msg}", flush=True)


def preflight(cfg: DictConfig) -> None:
    """The dataset check, splits (leaks -> error), a non-empty test set and the CV grid, before
    any training."""
    from lumenseg.training.validate import check_data, check_train_config  # lazy: torch

    check_train_config(cfg)
    parallel_workers(cfg)  # a bad ablate.parallel, before any training
    check_data(cfg, ["sf", "mf"])
    path = ensure_splits(cfg.data, cfg.runs_dir, cfg.name)
    splits = load_splits(path)
    ds = load_dataset(cfg.data.root)
    _, test = split_items(splits, ds, "test")
    if not test:
        raise AblationError(f"{path}: the test set {splits['test']} has no frames in {cfg.data.root}")
    if cfg.ablate.cv:
        check_cv_config(cfg)


def _check_final(run_dir: Path, lr: float, bs: int, force: bool) -> None:
    conf = run_dir / "config.yaml"
    if force or not conf.is_file():
        return
    old = OmegaConf.load(conf)
    olr, obs = OmegaConf.select(old, "train.lr"), OmegaConf.select(old, "train.batch_size")
    if olr is None or obs is None:
        return
    if not math.isclose(float(olr), lr, rel_tol=1e-9) or int(obs) != bs:
        raise AblationError(
            f"{run_dir}: trained with lr={olr}, batch_size={obs}, but the chosen hyperparameters "
            f"are lr={lr:g}, batch_size={bs}; delete that folder or pass force=true")


def _evaluation_current(cfg: DictConfig) -> bool:
    summ = Path(cfg.evaluate.out_dir) / "summary.json"
    if cfg.ablate.force_evaluate or not summ.is_file():
        return False
    from lumenseg.evaluation.evaluate import checkpoint_fingerprints  # lazy: torch, scipy

    try:
        old = read_json(summ, "evaluation summary").get("checkpoints")
        return old == checkpoint_fingerprints(cfg)
    except (OSError, ValueError):
        return False


def _cross_validate(cfg: DictConfig, compose: Composer, skipped: dict) -> tuple[dict, int]:
    """The CV grid (when ``ablate.cv``): (chosen lr / batch size per kind, number of jobs)."""
    if not cfg.ablate.cv:
        return {k: {"lr": float(cfg.train.lr), "batch_size": int(cfg.train.batch_size)}
                for k in CV_KINDS}, 0
    cv = cfg.cv
    n = len(cv.models) * len(cv.lr) * len(cv.batch_size) * len(cv.folds)
    _log(f"cross-validation: {n} jobs ({list(cv.models)} x lr {list(cv.lr)} x batch "
         f"{list(cv.batch_size)} x folds {list(cv.folds)})")
    jobs = [compose([f"model={kind}", f"train.lr={lr}", f"train.batch_size={bs}", f"fold={fold}"])
            for kind, lr, bs, fold in itertools.product(cv.models, cv.lr, cv.batch_size, cv.folds)]
    workers = parallel_workers(cfg)
    if workers > 1:
        _log(f"cross-validation: {min(workers, n)} jobs at once (ablate.parallel)")
    for rec in run_jobs(run_job, jobs, workers):
        skipped["cv_jobs"] = skipped.get("cv_jobs", 0) + bool(rec["skipped"])
    summary = aggregate(cfg)
    return {k: chosen(summary, k) for k in CV_KINDS}, n


def _final_epochs(cfg: DictConfig) -> list[str]:
    if cfg.ablate.get("final_max_epochs") is not None:
        return [f"train.max_epochs={int(cfg.ablate.final_max_epochs)}"]
    return []


def _retrain_finals(cfg: DictConfig, compose: Composer, hp: dict, force: bool,
                    skipped: dict) -> dict[str, Path]:
    """SF and MF retrained on the final split with the chosen hyperparameters; their run dirs."""
    from lumenseg.training import train  # lazy: torch

    jobs = []
    for kind in CV_KINDS:
        lr, bs = float(hp[kind]["lr"]), int(hp[kind]["batch_size"])
        ov = [f"model={kind}", f"train.lr={lr}", f"train.batch_size={bs}", "split=final",
              *_final_epochs(cfg)]
        fcfg = compose(ov + ([f"force={force}"] if force else []))
        _check_final(Path(fcfg.run_dir), lr, bs, force)
        _log(f"final {kind}: lr {lr:g}, batch size {bs} -> {fcfg.run_dir}")
        jobs.append(fcfg)
    workers = parallel_workers(cfg)
    if workers > 1:
        _log(f"final SF and MF: {min(workers, len(jobs))} at once (ablate.parallel)")
    finals = {}
    for kind, res in zip(CV_KINDS, run_jobs(train, jobs, workers), strict=True):
        finals[kind] = Path(res["run_dir"])
        skipped[f"final_{kind}"] = bool(res.get("skipped"))
    return finals


def _build_ensembles(cfg: DictConfig, compose: Composer, hp: dict, finals: dict[str, Path],
                     skipped: dict) -> None:
    """The joint ensemble (and the plain average), rebuilt when older than their members."""
    from lumenseg.training import train  # lazy: torch

    ens_ov = [f"train.lr={float(hp['mf']['lr'])}", f"train.batch_size={int(hp['mf']['batch_size'])}",
              *_final_epochs(cfg)]
    kinds = {"ensemble": ["model=ensemble", *ens_ov]}  # the paper's network: joint fine-tuning
    if cfg.ablate.average:
        kinds["average"] = ["model=average"]  # ours: the members averaged, no training
        OmegaConf.update(cfg, "evaluate.models.average",
                         str(Path(cfg.runs_dir) / cfg.name / "average" / "final"), force_add=True)
    for key, ov in kinds.items():
        ecfg = compose([*ov, "split=final"])
        ens = Path(ecfg.run_dir) / "checkpoint_final.pt"
        stale = ens.is_file() and any(
            (finals[k] / "checkpoint_final.pt").stat().st_mtime_ns > ens.stat().st_mtime_ns
            for k in CV_KINDS)
        if stale:
            _log(f"{ens} is older than its members: building it again")
            ecfg = compose([*ov, "split=final", "force=true"])
        _log(f"{key}: {ecfg.model.mode} -> {ecfg.run_dir}")
        skipped[key] = bool(train(ecfg).get("skipped"))


def _evaluate_once(cfg: DictConfig, skipped: dict) -> Path:
    """The evaluation, unless its summary was made from the same checkpoints; report.md."""
    from lumenseg.evaluation.evaluate import run_evaluation  # lazy: torch, scipy

    report = Path(cfg.evaluate.out_dir) / "report.md"
    skipped["evaluate"] = _evaluation_current(cfg) and report.is_file()
    if skipped["evaluate"]:
        _log(f"evaluation already done for these checkpoints ({report.parent / 'summary.json'})")
    else:
        run_evaluation(cfg)
    return report


def run_ablation(cfg: DictConfig, compose: Composer) -> Path:
    """Run the protocol; ``compose(overrides)`` returns the full config with extra overrides."""
    t0 = time.perf_counter()
    preflight(cfg)
    force = bool(cfg.force)
    times: dict = {}
    skipped: dict = {}
    tic = time.perf_counter()
    hp, n_jobs = _cross_validate(cfg, compose, skipped)
    times["cv_s"] = time.perf_counter() - tic
    tic = time.perf_counter()
    finals = _retrain_finals(cfg, compose, hp, force, skipped)
    times["retrain_s"] = time.perf_counter() - tic
    tic = time.perf_counter()
    _build_ensembles(cfg, compose, hp, finals, skipped)
    times["ensemble_s"] = time.perf_counter() - tic
    tic = time.perf_counter()
    report = _evaluate_once(cfg, skipped)
    times["evaluate_s"] = time.perf_counter() - tic
    times["total_s"] = time.perf_counter() - t0
    write_json_atomic(Path(cfg.runs_dir) / cfg.name / "ablate.json",
                      {"seconds": {k: round(v, 2) for k, v in times.items()}, "skipped": skipped,
                       "report": str(report), "cv_jobs": n_jobs})
    print(f"lumenseg-ablate: done. Report: {report}", flush=True)
    return report


def _controlled(override: str) -> bool:
    key = override.split("=", 1)[0].lstrip("+~")
    return key in _CONTROLLED or key.startswith("hydra")


def ablate_task(cfg: DictConfig) -> Path:
    """The ablation of the Hydra job ``cfg``: each stage's config is composed from the job's own
    overrides (less those the ablation sets itself) plus the stage's."""
    from hydra import compose
    from hydra.core.hydra_config import HydraConfig

    hc = HydraConfig.get()
    user = [o for o in hc.overrides.task if not _controlled(o)]

    def composer(extra: Sequence[str]) -> DictConfig:
        return compose(config_name=hc.job.config_name, overrides=[*user, *extra])

    return run_ablation(cfg, composer)
