"""``train(cfg)``: the training loop with resume, early stopping, the NaN guard and DDP.

Run folder (``cfg.run_dir``, written by rank 0 only): config.yaml, metrics.csv, curves.png,
checkpoint_latest.pt (every epoch), checkpoint_best.pt (best val DSC), checkpoint_final.pt (the
best weights, written when the run ends).
"""

from __future__ import annotations

import os
from contextlib import nullcontext
from dataclasses import dataclass, field
from pathlib import Path

import torch
from omegaconf import DictConfig, OmegaConf
from torch import nn
from torch.nn.parallel import DistributedDataParallel

from deploy.plumbing.runlock import run_lock
from deploy.preprocess import image_hw
from lumenseg.data.format import load_dataset
from lumenseg.data.splits import ensure_splits, load_splits, split_items
from lumenseg.losses import build_loss
from lumenseg.models import build_model, count_parameters

from .assemble import assemble_ensemble, ensemble_from_members
from .checkpoint import (
    checkpoint_path,
    get_rng_state,
    read_checkpoint,
    save_checkpoint,
    set_rng_state,
)
from .data import make_loaders, mix_seed, seed_everything
from .distributed import DistInfo, barrier, cleanup, init_distributed, resolve_device
from .engine import NonFiniteLossError, evaluate, train_one_epoch
from .finetune import apply_init_from, frozen_this_epoch, set_encoder_frozen
from .precision import fp32_state_dict, prepare_model, resolve_precision
from .runfiles import build_meta, write_config, write_curves, write_metrics
from .schedule import build_optimiser, step_scheduler
from .validate import check_data, check_train_config

COMPARED_META = ("kind", "image_size", "n_frames", "filters", "mf_stem", "split")


def log(info: DistInfo, msg: str) -> None:
    if info.is_main:
        print(msg, flush=True)


def setup_torch(cfg: DictConfig) -> None:
    """Threads and determinism (CPU runs are bitwise reproducible for a seed and thread count)."""
    if cfg.get("threads"):
        torch.set_num_threads(int(cfg.threads))
    if cfg.deterministic:
        os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")
        torch.use_deterministic_algorithms(True, warn_only=True)
        torch.backends.cudnn.benchmark = False
        torch.backends.cudnn.deterministic = True


def finished_run(run_dir: Path, max_epochs: int) -> dict | None:
    """The final checkpoint's state when ``run_dir`` holds a run that needs no more epochs."""
    path = checkpoint_path(run_dir, "final")
    if not path.is_file():
        return None
    ck = read_checkpoint(path)
    st = ck.get("state", {})
    if st.get("stopped_early") or int(ck.get("epoch", 0)) >= max_epochs or st.get("assembled"):
        return {"epoch": int(ck.get("epoch", 0)), **st}
    return None


def load_split(cfg: DictConfig, info: DistInfo):
    """(dataset, train_items, val_items) of ``cfg.split``; rank 0 creates splits.json."""
    if cfg.split == "test":
        raise ValueError("split=test has no training frames; use final or fold_<k>")
    data = OmegaConf.to_container(cfg.data, resolve=True)
    fresh = not (Path(cfg.runs_dir) / cfg.name / "splits.json").exists()
    if info.is_main:
        path = ensure_splits(data, cfg.runs_dir, cfg.name)
    barrier(info)
    if not info.is_main:
        path = ensure_splits(data, cfg.runs_dir, cfg.name)
    ds = load_dataset(cfg.data.root)
    try:
        train_items, val_items = split_items(load_splits(path), ds, str(cfg.split))
    except ValueError:  # e.g. split=fold_9 of 5 folds: bad input leaves no splits.json
        if fresh and info.is_main:
            path.unlink(missing_ok=True)
        raise
    return ds, train_items, val_items


def train(cfg: DictConfig) -> dict:
    """Train the model ``cfg`` describes (or assemble the ensemble); see the module docstring.

    Returns dict(run_dir, epochs, best_val_dsc, final_val_dsc, skipped).
    """
    info = init_distributed(str(cfg.device), str(cfg.train.dist_backend))
    try:
        setup_torch(cfg)
        check_train_config(cfg)  # bad input (exit 2) before anything is written
        # one writer per run folder (rank 0 writes; other ranks of this run do not lock)
        with run_lock(cfg.run_dir, "training run") if info.is_main else nullcontext():
            check_data(cfg, [cfg.model.kind])
            if cfg.model.kind == "ensemble" and ensemble_mode(cfg.model) == "average":
                return assemble_ensemble(cfg, info)
            return _train(cfg, info)
    finally:
        cleanup(info)


def ensemble_mode(m: DictConfig) -> str:
    """``model.mode`` of an ensemble config: joint | average (``train_end_to_end``, the old key:
    true = joint, false = average)."""
    mode = m.get("mode")
    if mode is None:
        mode = "joint" if m.get("train_end_to_end", False) else "average"
    if mode not in ("joint", "average"):
        raise ValueError(f"model.mode: expected joint or average, got {mode!r}")
    return str(mode)


def _joint_from_members(cfg: DictConfig) -> bool:
    return cfg.model.kind == "ensemble" and bool(cfg.model.init_from_members)


def _build(cfg: DictConfig) -> tuple[nn.Module, dict]:
    """The model and the meta fields describing it (joint ensemble: from the member runs)."""
    m = cfg.model
    if m.kind == "ensemble":
        if _joint_from_members(cfg):
            paths = {k: Path(str(v)) for k, v in m.members.items()}
            model, desc = ensemble_from_members(paths)  # a missing member: clear error
            want = list(image_hw(cfg.data.image_size, "data.image_size"))
            if [int(v) for v in desc["image_size"]] != want:
                raise ValueError(f"model=ensemble mode=joint: the members were trained at "
                                 f"{desc['image_size']} px but data.image_size is {want}; pass "
                                 f"data.image_size={desc['image_size'][0]}")
            return model, desc
        model = build_model("ensemble", m.filters, m.mf_stem)
        return model, {"filters": list(m.filters), "mf_stem": m.mf_stem, "members": {},
                       "member_filters": None}
    model = build_model(m.kind, m.filters, m.mf_stem, n_frames=int(cfg.data.n_frames))
    return model, {"filters": list(m.filters), "mf_stem": m.mf_stem, "members": {},
                   "member_filters": None}


@dataclass
class _Fit:
    """What the steps of one training run share: the model, its optimiser and the run's state."""

    cfg: DictConfig
    info: DistInfo
    run_dir: Path
    device: torch.device
    model: nn.Module
    meta: dict
    optimizer: torch.optim.Optimizer
    scheduler: torch.optim.lr_scheduler.LRScheduler | torch.optim.lr_scheduler.ReduceLROnPlateau
    scaler: torch.amp.GradScaler
    state: dict = field(default_factory=lambda: {
        "best_val_dsc": -1.0, "best_epoch": 0, "bad_epochs": 0, "stopped_early": False,
        "final_val_dsc": None, "history": []})

    @property
    def latest(self) -> Path:
        return checkpoint_path(self.run_dir, "latest")

    def ckpt(self, epoch: int) -> dict:
        return {"model": fp32_state_dict(self.model), "optimizer": self.optimizer.state_dict(),
                "scheduler": self.scheduler.state_dict(), "scaler": self.scaler.state_dict(),
                "epoch": epoch, "rng": get_rng_state(), "meta": self.meta, "state": self.state}


def _epoch_budget(cfg: DictConfig) -> tuple[int, float, bool]:
    """(max_epochs, initial lr, joint): fine-tuning pre-trained members has its own epochs and a
    smaller lr."""
    tc = cfg.train
    max_epochs = int(tc.max_epochs)
    lr0 = float(tc.lr)
    joint = _joint_from_members(cfg)
    if joint:
        jc = cfg.model.joint
        if jc.max_epochs is not None:
            max_epochs = int(jc.max_epochs)
        lr0 *= float(jc.lr_scale)
    return max_epochs, lr0, joint


def _skip_finished(cfg: DictConfig, info: DistInfo, run_dir: Path, max_epochs: int) -> dict | None:
    """The result of a run that is already finished (None: train it)."""
    done = None if cfg.force else finished_run(run_dir, max_epochs)
    if done is None:
        return None
    log(info, f"{run_dir}: already finished ({done['epoch']} epoch(s), best val DSC "
              f"{done.get('best_val_dsc', float('nan')):.4f}); not retraining (force=true does)")
    return {"run_dir": str(run_dir), "epochs": done["epoch"], "skipped": True,
            "best_val_dsc": done.get("best_val_dsc"), "final_val_dsc": done.get("final_val_dsc")}


def _resume(fit: _Fit) -> int:
    """Load ``checkpoint_latest.pt`` when ``resume=auto`` finds one; the epoch to start from."""
    cfg, latest = fit.cfg, fit.latest
    if str(cfg.resume) == "auto" and latest.is_file() and not cfg.force:
        ck = read_checkpoint(latest, map_location=fit.device)
        diff = {k: (ck["meta"].get(k), fit.meta[k]) for k in COMPARED_META
                if ck["meta"].get(k) != fit.meta[k]}
        if diff:
            raise ValueError(f"{latest}: cannot resume, the config differs from the checkpoint "
                             f"{diff} (checkpoint, config); use force=true or another run_dir")
        fit.model.load_state_dict(ck["model"])
        fit.optimizer.load_state_dict(ck["optimizer"])
        fit.scheduler.load_state_dict(ck["scheduler"])
        if ck.get("scaler"):
            fit.scaler.load_state_dict(ck["scaler"])
        set_rng_state(ck["rng"])
        fit.state.update(ck["state"])
        start = int(ck["epoch"])
        log(fit.info, f"{fit.run_dir}: resuming after epoch {start}")
        return start
    if str(cfg.resume) not in ("auto", "never"):
        raise ValueError(f"resume must be 'auto' or 'never', got {cfg.resume!r}")
    return 0


def _prepare(cfg: DictConfig, info: DistInfo, run_dir: Path, device: torch.device, lr0: float,
             ds, size: tuple[int, int]) -> tuple[_Fit, object]:
    """Build the model, its meta, the optimiser and precision; (fit, precision)."""
    seed_everything(int(cfg.seed))
    model, desc = _build(cfg)
    meta = build_meta(cfg, cfg.model.kind, desc["filters"], desc["mf_stem"], size,
                      members=desc["members"], member_filters=desc["member_filters"],
                      dataset_name=str(ds.meta.get("name", "")), world_size=info.world_size,
                      parameters=count_parameters(model),
                      **({"mode": "joint"} if cfg.model.kind == "ensemble" else {}))
    apply_init_from(model, cfg.train, cfg.model.kind, meta, info.enabled)  # fine-tuning
    model.to(device)
    prec = resolve_precision(device, cfg.train.amp, cfg.train.channels_last)
    prepare_model(model, prec)
    optimizer, scheduler, scaler = build_optimiser(cfg, model, lr0, _epoch_budget(cfg)[0])
    return _Fit(cfg, info, run_dir, device, model, meta, optimizer, scheduler, scaler), prec


def _joint_baseline(fit: _Fit, net, val_loader, loss_fn, prec, lr0: float) -> None:
    """Epoch 0 of a joint ensemble = the plain average: fine-tuning must beat it to count."""
    va = evaluate(net, val_loader, loss_fn, fit.device, fit.info, float(fit.cfg.threshold),
                  prec.amp, prec.channels_last)
    fit.state.update(best_val_dsc=va["dsc"], best_epoch=0, average_val_dsc=va["dsc"])
    if fit.info.is_main:
        save_checkpoint(checkpoint_path(fit.run_dir, "best"), fit.ckpt(0))
    log(fit.info, f"{fit.run_dir}: joint fine-tuning from the members (lr {lr0:.2e}); "
                  f"their average: val DSC {va['dsc']:.4f}")


def _train_epoch(fit: _Fit, net, train_loader, loss_fn, prec, epoch: int, max_epochs: int) -> dict:
    """One training epoch; a non-finite loss names the last good checkpoint."""
    tc = fit.cfg.train
    try:
        return train_one_epoch(net, train_loader, loss_fn, fit.optimizer, fit.device, fit.info,
                               epoch=epoch, max_epochs=max_epochs, amp=prec.amp,
                               channels_last=prec.channels_last, grad_clip=float(tc.grad_clip),
                               progress=bool(tc.progress),
                               limit_batches=tc.limit_train_batches)
    except NonFiniteLossError as e:
        latest = fit.latest
        kept = f"{latest} (after epoch {epoch})" if latest.is_file() else "none"
        raise NonFiniteLossError(f"{fit.run_dir}: {e}. Last good checkpoint kept: {kept}. "
                                 f"Try a lower train.lr or check the data.") from None


def _record_epoch(fit: _Fit, epoch: int, tr: dict, va: dict, lr: float) -> tuple[dict, bool]:
    """Update best / early stopping / history with one epoch's numbers; (row, improved)."""
    state = fit.state
    improved = va["dsc"] > state["best_val_dsc"]
    if improved:
        state.update(best_val_dsc=va["dsc"], best_epoch=epoch + 1, bad_epochs=0)
    else:
        state["bad_epochs"] += 1
    state["stopped_early"] = state["bad_epochs"] >= int(fit.cfg.train.early_stopping_patience)
    state["final_val_dsc"] = va["dsc"]
    row = {"epoch": epoch + 1, "train_loss": round(tr["loss"], 6),
           "val_loss": round(va["loss"], 6), "val_dsc": round(va["dsc"], 6), "lr": lr,
           "seconds": round(tr["seconds"], 3)}
    state["history"] = [*state["history"], row]
    return row, improved


def _save_epoch(fit: _Fit, epoch: int, row: dict, improved: bool, tb) -> None:
    """Rank 0: checkpoint_latest (and _best when improved), metrics.csv, tensorboard."""
    if not fit.info.is_main:
        return
    c = fit.ckpt(epoch + 1)
    save_checkpoint(fit.latest, c)
    if improved:
        save_checkpoint(checkpoint_path(fit.run_dir, "best"), c)
    write_metrics(fit.run_dir, fit.state["history"])
    if tb is not None:
        for k in ("train_loss", "val_loss", "val_dsc", "lr"):
            tb.add_scalar(k, row[k], epoch + 1)


def _finish(fit: _Fit, tb) -> int:
    """Rank 0: checkpoint_final (the best weights) and curves.png; the number of epochs."""
    epochs = len(fit.state["history"])
    if fit.info.is_main:
        best = read_checkpoint(checkpoint_path(fit.run_dir, "best"))
        final = fit.ckpt(epochs)
        final["model"] = best["model"]
        final["meta"] = {**fit.meta, "best_epoch": fit.state["best_epoch"],
                         "val_dsc": fit.state["best_val_dsc"]}
        save_checkpoint(checkpoint_path(fit.run_dir, "final"), final)
        cfg = fit.cfg
        write_curves(fit.run_dir, fit.state["history"], f"{cfg.name} {cfg.model.kind} {cfg.split}")
        if tb is not None:
            tb.close()
    barrier(fit.info)
    return epochs


def _train(cfg: DictConfig, info: DistInfo) -> dict:
    run_dir = Path(cfg.run_dir)
    tc = cfg.train
    max_epochs, lr0, joint = _epoch_budget(cfg)
    skipped = _skip_finished(cfg, info, run_dir, max_epochs)
    if skipped is not None:
        return skipped
    device = resolve_device(str(cfg.device), info.local_rank)
    ds, train_items, val_items = load_split(cfg, info)
    size = list(image_hw(cfg.data.image_size, "data.image_size"))
    fit, prec = _prepare(cfg, info, run_dir, device, lr0, ds, size)
    state = fit.state
    loss_fn = build_loss(cfg.loss.name, float(cfg.loss.smooth), float(cfg.loss.bce_weight))
    start = _resume(fit)
    if info.is_main:
        write_config(run_dir, cfg)
    train_loader, val_loader, sampler = make_loaders(
        ds, train_items, val_items, OmegaConf.to_container(cfg.data, resolve=True),
        int(tc.batch_size), int(cfg.seed), info, pin_memory=device.type == "cuda")
    net = DistributedDataParallel(fit.model, device_ids=[device.index] if device.type == "cuda"
                                  else None) if info.enabled else fit.model
    if tc.get("compile", False):  # the module's weights are shared: checkpoints stay plain
        net = torch.compile(net)
    tb = _tensorboard(run_dir, info) if tc.tensorboard else None
    if joint and start == 0:
        _joint_baseline(fit, net, val_loader, loss_fn, prec, lr0)
    log(info, f"{run_dir}: {cfg.model.kind} ({fit.meta['parameters']:,} parameters), "
              f"{len(train_items)} train / {len(val_items)} val frames, {size[0]}x{size[1]} px, "
              f"device {device}, world size {info.world_size}, {prec.describe()}"
              + (", torch.compile" if tc.get("compile", False) else ""))
    for epoch in range(start, max_epochs):
        if state["stopped_early"]:
            break
        seed_everything(mix_seed(int(cfg.seed), epoch, info.rank))
        sampler.set_epoch(epoch)
        set_encoder_frozen(fit.model, frozen_this_epoch(epoch, fit.meta["freeze_encoder_epochs"]))
        tr = _train_epoch(fit, net, train_loader, loss_fn, prec, epoch, max_epochs)
        va = evaluate(net, val_loader, loss_fn, device, info, float(cfg.threshold), prec.amp,
                      prec.channels_last)
        lr = fit.optimizer.param_groups[0]["lr"]
        step_scheduler(fit.scheduler, va["dsc"])
        row, improved = _record_epoch(fit, epoch, tr, va, lr)
        _save_epoch(fit, epoch, row, improved, tb)
        log(info, f"epoch {epoch + 1}/{max_epochs} train_loss {tr['loss']:.4f} val_loss "
                  f"{va['loss']:.4f} val_dsc {va['dsc']:.4f} lr {lr:.2e} {tr['seconds']:.1f} s "
                  f"({tr['images'] / max(tr['seconds'], 1e-9):.1f} img/s)"
                  + (" *" if improved else "") + (" early stop" if state["stopped_early"] else ""))
        barrier(info)
    epochs = _finish(fit, tb)
    log(info, f"{run_dir}: done, {epochs} epoch(s), best val DSC {state['best_val_dsc']:.4f} "
              f"(epoch {state['best_epoch']})")
    return {"run_dir": str(run_dir), "epochs": epochs, "best_val_dsc": state["best_val_dsc"],
            "final_val_dsc": state["final_val_dsc"], "skipped": False}


def _tensorboard(run_dir: Path, info: DistInfo):
    if not info.is_main:
        return None
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:
        print("train.tensorboard=true but tensorboard is not installed; skipping", flush=True)
        return None
    return SummaryWriter(str(run_dir / "tb"))

