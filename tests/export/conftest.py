"""Tiny trained SF / MF / ensemble runs on the toy dataset, in the train part's run layout."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from deploy.preprocess import NORMALIZATION
from lumenseg.data.dataset import SequenceDataset
from lumenseg.data.format import load_dataset
from lumenseg.data.splits import make_splits, save_splits, split_items
from lumenseg.losses import DiceLoss
from lumenseg.models import Ensemble, build_model
from lumenseg.training.checkpoint import save_checkpoint
from tests.helpers.data import make_toy_dataset

SIZE = 32
FILTERS = [4, 8]


def _meta(kind: str, root: Path, members=None) -> dict:
    return {"kind": kind, "image_size": [SIZE, SIZE], "n_frames": 3, "filters": FILTERS,
            "mf_stem": "conv3d", "normalization": dict(NORMALIZATION), "threshold": 0.5,
            "members": members, "split": "final", "dataset": str(root), "commit": "test"}


def _train(model: torch.nn.Module, ds: SequenceDataset, steps: int = 12) -> torch.nn.Module:
    torch.manual_seed(0)
    loader = torch.utils.data.DataLoader(ds, batch_size=4, shuffle=True)
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    loss_fn = DiceLoss()
    model.train()
    done = 0
    while done < steps:
        for b in loader:
            opt.zero_grad()
            loss_fn(model(b["frames"]), b["mask"]).backward()
            opt.step()
            done += 1
            if done >= steps:
                break
    return model.eval()


@pytest.fixture(scope="session")
def toy_runs(tmp_path_factory) -> dict:
    """{"root": dataset, "runs": runs/toy, "sf"/"mf"/"ensemble": run folders (final split)}."""
    torch.set_num_threads(1)
    base = tmp_path_factory.mktemp("export")
    root = make_toy_dataset(base / "data", n_cases=4, n_frames=6, size=(48, 64), seed=1)
    ds_info = load_dataset(root)
    runs = base / "runs" / "toy"
    splits = make_splits(ds_info, test_fraction=0.25)
    save_splits(runs / "splits.json", splits)
    train_items, _ = split_items(splits, ds_info, "final")
    ds = SequenceDataset(ds_info.cases, 3, SIZE, items=train_items)
    out = {"root": root, "runs": runs}
    models = {}
    for kind in ("sf", "mf"):
        torch.manual_seed(1)
        models[kind] = _train(build_model(kind, filters=FILTERS), ds)
        d = runs / kind / "final"
        save_checkpoint(d / "checkpoint_final.pt",
                        {"model": models[kind].state_dict(), "meta": _meta(kind, root)})
        out[kind] = d
    ens = Ensemble(models["sf"], models["mf"])
    d = runs / "ensemble" / "final"
    members = {"sf": str(out["sf"]), "mf": str(out["mf"])}
    save_checkpoint(d / "checkpoint_final.pt",
                    {"model": ens.state_dict(), "meta": _meta("ensemble", root, members)})
    out["ensemble"] = d
    return out
