"""A short training on a small synthetic dataset (dark disc = lumen) clearly improves val DSC."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from lumenseg.training import train
from tests.helpers.data import make_toy_dataset


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["sf", "mf"])
def test_val_dsc_rises_well_above_first_epoch(kind, compose_train, tmp_path) -> None:
    root = make_toy_dataset(tmp_path / "ds", n_cases=6, n_frames=10, size=(32, 32), seed=3)
    cfg = compose_train(
        f"data.root={root}", f"runs_dir={tmp_path / 'runs'}", f"model={kind}", "name=learn",
        "data.image_size=32", "model.filters=[8,16]", "data.workers=0", "train.batch_size=4",
        "train.progress=false", "train.max_epochs=8", "train.lr=3e-3", "threads=1",
    )
    out = train(cfg)
    rows = list(csv.DictReader((Path(out["run_dir"]) / "metrics.csv").open()))
    dsc = [float(r["val_dsc"]) for r in rows]
    assert len(dsc) == 8
    assert max(dsc) > 0.85, dsc
    assert max(dsc) > dsc[0] + 0.25, dsc
    assert float(rows[-1]["train_loss"]) < float(rows[0]["train_loss"]) - 0.1
