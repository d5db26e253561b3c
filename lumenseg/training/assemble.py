"""The SF + MF ensemble assembled, without training, from two finished member runs
(``model=average``, ``model.mode=average``); ``ensemble_from_members`` also seeds the joint
fine-tuning (``model.mode=joint``, lumenseg.training.loop)."""

from __future__ import annotations

from pathlib import Path

import torch
from omegaconf import DictConfig, OmegaConf

from lumenseg.data.format import load_dataset
from lumenseg.data.splits import ensure_splits, load_splits, split_items
from lumenseg.losses import build_loss
from lumenseg.models import Ensemble, count_parameters

from .checkpoint import CheckpointError, checkpoint_path, get_rng_state, load_model, save_checkpoint
from .data import make_loaders
from .distributed import DistInfo, barrier, resolve_device
from .engine import evaluate
from .precision import fp32_state_dict, prepare_model, resolve_precision
from .runfiles import build_meta, write_config, write_metrics


def member_file(path: Path) -> Path:
    return checkpoint_path(path, "final") if Path(path).is_dir() or not Path(path).suffix else Path(path)


def ensemble_from_members(paths: dict[str, Path]) -> tuple[Ensemble, dict]:
    """Load the SF and MF member runs into an Ensemble; returns (model, meta fields)."""
    models, metas = {}, {}
    for k in ("sf", "mf"):
        if k not in paths:
            raise ValueError(f"model.members must name an 'sf' and an 'mf' run, got {sorted(paths)}")
        f = member_file(paths[k])
        if not f.is_file():
            raise CheckpointError(
                f"ensemble member {k}: {f} does not exist; train it first, e.g. "
                f"`lumenseg-train model={k} name=<name> split=<split>`, or set model.members.{k}"
            )
        models[k], metas[k] = load_model(f)
        if metas[k]["kind"] != k:
            raise CheckpointError(f"ensemble member {k}: {f} holds a {metas[k]['kind']!r} model")
    if metas["sf"]["image_size"] != metas["mf"]["image_size"]:
        raise ValueError(f"ensemble members differ in input size: sf {metas['sf']['image_size']} "
                         f"vs mf {metas['mf']['image_size']} px")
    model = Ensemble(models["sf"], models["mf"])
    desc = {"filters": metas["mf"]["filters"], "mf_stem": metas["mf"]["mf_stem"],
            "members": {k: str(member_file(paths[k])) for k in ("sf", "mf")},
            "member_filters": {k: metas[k]["filters"] for k in ("sf", "mf")},
            "image_size": metas["mf"]["image_size"]}
    return model, desc


def assemble_ensemble(cfg: DictConfig, info: DistInfo) -> dict:
    """Assemble the ensemble, evaluate it on the split's val frames and write its run folder."""
    run_dir = Path(cfg.run_dir)
    final = checkpoint_path(run_dir, "final")
    if final.is_file() and not cfg.force:
        st = torch.load(final, map_location="cpu", weights_only=True).get("state", {})
        if info.is_main:
            print(f"{run_dir}: ensemble already assembled (val DSC "
                  f"{st.get('best_val_dsc', float('nan')):.4f}); force=true rebuilds it", flush=True)
        return {"run_dir": str(run_dir), "epochs": 0, "skipped": True,
                "best_val_dsc": st.get("best_val_dsc"), "final_val_dsc": st.get("final_val_dsc")}
    paths = {k: Path(str(v)) for k, v in cfg.model.members.items()}
    model, desc = ensemble_from_members(paths)
    device = resolve_device(str(cfg.device), info.local_rank)
    model.to(device)
    data = OmegaConf.to_container(cfg.data, resolve=True)
    data["image_size"] = desc["image_size"]  # the members' input size wins
    if info.is_main:
        ensure_splits(data, cfg.runs_dir, cfg.name)
    barrier(info)
    ds = load_dataset(data["root"])
    splits = load_splits(Path(cfg.runs_dir) / cfg.name / "splits.json")
    _, val_items = split_items(splits, ds, str(cfg.split))
    _, val_loader, _ = make_loaders(ds, [], val_items, data, int(cfg.train.batch_size),
                                    int(cfg.seed), info, pin_memory=device.type == "cuda")
    loss_fn = build_loss(cfg.loss.name, float(cfg.loss.smooth), float(cfg.loss.bce_weight))
    prec = resolve_precision(device, cfg.train.amp, cfg.train.channels_last)
    prepare_model(model, prec)
    va = evaluate(model, val_loader, loss_fn, device, info, float(cfg.threshold),
                  prec.amp, prec.channels_last)
    meta = build_meta(cfg, "ensemble", desc["filters"], desc["mf_stem"], desc["image_size"],
                      members=desc["members"], member_filters=desc["member_filters"],
                      dataset_name=str(ds.meta.get("name", "")), world_size=info.world_size,
                      parameters=count_parameters(model), val_dsc=va["dsc"], best_epoch=0,
                      mode="average")
    row = {"epoch": 0, "train_loss": "", "val_loss": round(va["loss"], 6),
           "val_dsc": round(va["dsc"], 6), "lr": "", "seconds": 0.0}
    state = {"best_val_dsc": va["dsc"], "final_val_dsc": va["dsc"], "best_epoch": 0,
             "bad_epochs": 0, "stopped_early": False, "assembled": True, "history": [row]}
    if info.is_main:
        write_config(run_dir, cfg)
        ck = {"model": fp32_state_dict(model), "optimizer": {}, "scheduler": {}, "scaler": {},
              "epoch": 0, "rng": get_rng_state(), "meta": meta, "state": state}
        for which in ("latest", "best", "final"):
            save_checkpoint(checkpoint_path(run_dir, which), ck)
        write_metrics(run_dir, [row])
        print(f"{run_dir}: ensemble of {desc['members']['sf']} + {desc['members']['mf']}: "
              f"val DSC {va['dsc']:.4f} on {va['images']} frames", flush=True)
    barrier(info)
    return {"run_dir": str(run_dir), "epochs": 0, "best_val_dsc": va["dsc"],
            "final_val_dsc": va["dsc"], "skipped": False}
