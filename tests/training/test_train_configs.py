"""Every config group composes and instantiates."""

from __future__ import annotations

import pytest
import torch

from deploy.plumbing.config import CONFIG_DIR
from lumenseg.data.augment import make_augmenter
from lumenseg.losses import build_loss
from lumenseg.models import build_model


@pytest.mark.parametrize("model", sorted(p.stem for p in (CONFIG_DIR / "model").glob("*.yaml")))
def test_model_group(model: str, compose_train) -> None:
    cfg = compose_train(f"model={model}", "model.filters=[4,8]")
    assert cfg.model.kind == ("ensemble" if model == "average" else model)
    assert cfg.run_dir == f"runs/default/{model}/final"
    m = build_model(cfg.model.kind, cfg.model.filters, cfg.model.mf_stem)
    assert m(torch.rand(1, 3, 3, 16, 16)).shape == (1, 1, 16, 16)
    if model in ("ensemble", "average"):
        assert cfg.model.mode == ("joint" if model == "ensemble" else "average")
        assert cfg.model.members.sf == "runs/default/sf/final"
        assert cfg.model.members.mf == "runs/default/mf/final"


def test_default_groups_instantiate(compose_train) -> None:
    cfg = compose_train("split=fold_1", "name=x", "runs_dir=/r")
    assert cfg.run_dir == "/r/x/sf/fold_1"
    assert cfg.data.image_size == 128 and cfg.data.n_frames == 3 and cfg.data.root == "data/synth"
    assert set(cfg.data.split) == {"test_cases", "test_fraction", "n_folds", "val_fraction",
                                   "grouped_final", "seed"}
    assert make_augmenter(dict(cfg.data.augment), 3) is not None
    assert build_loss(cfg.loss.name, cfg.loss.smooth, cfg.loss.bce_weight) is not None
    p = torch.nn.Parameter(torch.zeros(1))
    opt = torch.optim.Adam([p], lr=cfg.train.lr, betas=tuple(cfg.optim.betas))
    torch.optim.lr_scheduler.ReduceLROnPlateau(opt, mode="max", factor=cfg.optim.plateau.factor,
                                               patience=cfg.optim.plateau.patience)
    assert (cfg.optim.plateau.factor, cfg.optim.plateau.patience) == (0.1, 10)
    assert cfg.train.early_stopping_patience == 15


def test_experiment_paper_overrides(compose_train) -> None:
    cfg = compose_train("experiment=paper", "model=mf")
    assert cfg.data.image_size == 256 and cfg.name == "paper"
    assert cfg.run_dir == "runs/paper/mf/final"
    cfg = compose_train("experiment=paper", "name=mine", "train.lr=1e-4")
    assert cfg.name == "mine" and cfg.train.lr == 1e-4


def test_experiment_reference_and_input_sizes(compose_train) -> None:
    assert compose_train().data.image_size == 128  # the default input
    assert compose_train("experiment=paper").data.image_size == 256  # the paper's
    cfg = compose_train("experiment=reference", "model=ensemble")
    assert cfg.name == "reference" and cfg.data.image_size == 160 and cfg.threads == 1
    assert cfg.data.mask_resize == "area" and cfg.train.max_epochs == 36
    assert cfg.train.early_stopping_patience == 12
    assert cfg.model.mode == "joint" and cfg.model.joint.max_epochs == 3
    assert cfg.run_dir == "runs/reference/ensemble/final"
