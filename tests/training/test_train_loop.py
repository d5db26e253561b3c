"""train(cfg): run folder files, resume == uninterrupted, NaN guard, skip/force, ensemble."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest
import torch
import yaml

import lumenseg.training.loop as loop
import lumenseg.training.schedule as schedule
from deploy.preprocess import NORMALIZATION
from lumenseg.losses import DiceLoss
from lumenseg.training import load_model, train
from lumenseg.training.checkpoint import CheckpointError
from lumenseg.training.engine import NonFiniteLossError

META_KEYS = {"kind", "image_size", "n_frames", "filters", "mf_stem", "normalization", "threshold",
             "members", "split", "dataset", "commit"}


def _weights(path: Path) -> dict:
    return torch.load(path, map_location="cpu", weights_only=True)["model"]


def _assert_same_weights(a: Path, b: Path) -> None:
    wa, wb = _weights(a), _weights(b)
    assert wa.keys() == wb.keys()
    for k in wa:
        torch.testing.assert_close(wa[k], wb[k], rtol=0, atol=1e-6, msg=k)


class _Interrupt(Exception):
    pass


def _patch_loss(monkeypatch, fail_at_call: int, exc: type[Exception] | None = None) -> None:
    """Make the training loss raise ``exc`` (or return NaN) at its ``fail_at_call``-th call."""
    calls = {"n": 0}

    class Loss(DiceLoss):
        def forward(self, logits, target):
            if torch.is_grad_enabled():
                calls["n"] += 1
                if calls["n"] == fail_at_call:
                    if exc is not None:
                        raise exc("simulated kill")
                    return super().forward(logits, target) * float("nan")
            return super().forward(logits, target)

    monkeypatch.setattr(loop, "build_loss", lambda *a, **k: Loss())


@pytest.mark.slow
def test_one_epoch_writes_every_file(make_cfg, tmp_path) -> None:
    out = train(make_cfg("train.max_epochs=1"))
    run = Path(out["run_dir"])
    assert run == tmp_path / "runs" / "t" / "sf" / "final"
    assert out["epochs"] == 1 and out["skipped"] is False and 0 <= out["best_val_dsc"] <= 1
    for f in ("config.yaml", "metrics.csv", "curves.png", "checkpoint_latest.pt",
              "checkpoint_best.pt", "checkpoint_final.pt"):
        assert (run / f).is_file(), f
    assert (tmp_path / "runs" / "t" / "splits.json").is_file()
    conf = yaml.safe_load((run / "config.yaml").read_text())
    assert conf["run_dir"] == str(run) and conf["model"]["filters"] == [4, 8]
    rows = list(csv.DictReader((run / "metrics.csv").open()))
    assert [r["epoch"] for r in rows] == ["1"]
    assert set(rows[0]) == {"epoch", "train_loss", "val_loss", "val_dsc", "lr", "seconds"}
    model, meta = load_model(run)
    assert not model.training and META_KEYS <= set(meta)
    assert meta["kind"] == "sf" and meta["image_size"] == [32, 32] and meta["n_frames"] == 3
    assert meta["normalization"] == NORMALIZATION and meta["threshold"] == 0.5
    assert model(torch.rand(1, 3, 3, 32, 32)).shape == (1, 1, 32, 32)
    ck = torch.load(run / "checkpoint_latest.pt", weights_only=True)
    assert {"model", "optimizer", "scheduler", "scaler", "epoch", "rng", "meta"} <= set(ck)
    # a finished run is not retrained; force=true retrains
    again = train(make_cfg("train.max_epochs=1"))
    assert again["skipped"] is True
    assert train(make_cfg("train.max_epochs=1", "force=true"))["skipped"] is False


@pytest.mark.slow
def test_resume_after_kill_equals_uninterrupted(make_cfg, tmp_path, monkeypatch) -> None:
    straight = train(make_cfg("train.max_epochs=2", "model=mf", runs=tmp_path / "a"))
    # 28 train frames / batch 4 = 7 steps per epoch: die in the middle of epoch 2
    _patch_loss(monkeypatch, fail_at_call=7 + 3, exc=_Interrupt)
    with pytest.raises(_Interrupt):
        train(make_cfg("train.max_epochs=2", "model=mf", runs=tmp_path / "b"))
    run_b = tmp_path / "b" / "t" / "mf" / "final"
    assert torch.load(run_b / "checkpoint_latest.pt", weights_only=True)["epoch"] == 1
    assert not (run_b / "checkpoint_final.pt").exists()
    monkeypatch.undo()
    resumed = train(make_cfg("train.max_epochs=2", "model=mf", runs=tmp_path / "b"))
    assert resumed["epochs"] == 2
    run_a = Path(straight["run_dir"])
    _assert_same_weights(run_a / "checkpoint_latest.pt", run_b / "checkpoint_latest.pt")
    _assert_same_weights(run_a / "checkpoint_final.pt", run_b / "checkpoint_final.pt")
    assert resumed["best_val_dsc"] == pytest.approx(straight["best_val_dsc"], abs=1e-6)
    # the comparison can fail: another seed gives other weights
    other = train(make_cfg("train.max_epochs=2", "model=mf", "seed=1", runs=tmp_path / "d"))
    wa, wd = _weights(run_a / "checkpoint_latest.pt"), _weights(Path(other["run_dir"]) /
                                                               "checkpoint_latest.pt")
    assert any(not torch.allclose(wa[k].float(), wd[k].float()) for k in wa)
    # extending a finished 1-epoch run to 2 epochs continues it, with the same result
    train(make_cfg("train.max_epochs=1", "model=mf", runs=tmp_path / "c"))
    train(make_cfg("train.max_epochs=2", "model=mf", runs=tmp_path / "c"))
    _assert_same_weights(run_a / "checkpoint_latest.pt",
                         tmp_path / "c" / "t" / "mf" / "final" / "checkpoint_latest.pt")


@pytest.mark.slow
def test_resume_with_other_config_is_refused(make_cfg) -> None:
    train(make_cfg("train.max_epochs=1"))
    (Path(make_cfg().run_dir) / "checkpoint_final.pt").unlink()
    with pytest.raises(ValueError, match="cannot resume.*filters"):
        train(make_cfg("train.max_epochs=2", "model.filters=[4,4]"))


def test_nan_guard_keeps_last_good_checkpoint(make_cfg, monkeypatch) -> None:
    _patch_loss(monkeypatch, fail_at_call=7 + 2)
    with pytest.raises(NonFiniteLossError, match=r"epoch 2, batch 2.*NaN.*Last good checkpoint"):
        train(make_cfg("train.max_epochs=3"))
    run = Path(make_cfg().run_dir)
    ck = torch.load(run / "checkpoint_latest.pt", weights_only=True)
    assert ck["epoch"] == 1
    assert all(torch.isfinite(v).all() for v in ck["model"].values() if v.is_floating_point())
    assert not (run / "checkpoint_final.pt").exists()


@pytest.mark.slow
def test_ensemble_average_and_joint(make_cfg) -> None:
    for m in ("model=average", "model=ensemble"):
        with pytest.raises(CheckpointError, match="ensemble member sf.*train it first"):
            train(make_cfg(m))
    for kind in ("sf", "mf"):
        train(make_cfg(f"model={kind}", "train.max_epochs=1"))
    out = train(make_cfg("model=average"))
    run = Path(out["run_dir"])
    assert run.name == "final" and run.parent.name == "average"
    assert (run / "checkpoint_final.pt").is_file() and (run / "metrics.csv").is_file()
    ens, meta = load_model(run)
    sf, _ = load_model(Path(make_cfg("model=sf").run_dir))
    mf, _ = load_model(Path(make_cfg("model=mf").run_dir))
    x = torch.rand(2, 3, 3, 32, 32)
    torch.testing.assert_close(ens(x), 0.5 * (sf(x) + mf(x)))
    assert meta["kind"] == "ensemble" and set(meta["members"]) == {"sf", "mf"}
    assert meta["mode"] == "average"
    assert meta["members"]["sf"].endswith("sf/final/checkpoint_final.pt")
    assert train(make_cfg("model=average"))["skipped"] is True
    # joint (the default of model=ensemble): the members, fine-tuned together with L_DSC
    joint = train(make_cfg("model=ensemble", "model.joint.max_epochs=2", "model.joint.lr_scale=1"))
    assert joint["epochs"] == 2 and Path(joint["run_dir"]).parent.name == "ensemble"
    jm, meta2 = load_model(joint["run_dir"])
    assert meta2["kind"] == "ensemble" and meta2["mode"] == "joint"
    assert meta2["members"] == meta["members"]
    ck = torch.load(Path(joint["run_dir"]) / "checkpoint_final.pt", weights_only=True)
    st = ck["state"]
    # epoch 0 is the plain average: the kept weights are never worse than it on validation
    assert st["average_val_dsc"] == pytest.approx(out["best_val_dsc"])
    assert st["best_val_dsc"] >= st["average_val_dsc"]
    if st["best_epoch"] > 0:  # fine-tuning improved: the weights moved away from the members
        assert not torch.allclose(jm(x), ens(x))
    else:
        torch.testing.assert_close(jm(x), ens(x))
    assert train(make_cfg("model=ensemble", "model.joint.max_epochs=2"))["skipped"] is True
    with pytest.raises(ValueError, match="model.mode"):
        train(make_cfg("model=ensemble", "model.mode=mean", "force=true"))


@pytest.mark.slow
def test_result_does_not_depend_on_worker_count(make_cfg, tmp_path) -> None:
    a = train(make_cfg("train.max_epochs=1", "data.workers=0", runs=tmp_path / "w0"))
    b = train(make_cfg("train.max_epochs=1", "data.workers=2", runs=tmp_path / "w2"))
    _assert_same_weights(Path(a["run_dir"]) / "checkpoint_latest.pt",
                         Path(b["run_dir"]) / "checkpoint_latest.pt")


def test_cosine_schedule_and_its_resume(make_cfg, tmp_path, monkeypatch) -> None:
    """optim.schedule=cosine: metrics.csv's lr follows lr0 * cosine_factor per epoch, ends at
    min_lr, and a run killed in epoch 2 resumes on the same schedule and weights."""
    ov = ("train.max_epochs=3", "optim.schedule=cosine", "optim.cosine.min_lr=1e-5", "train.lr=1e-3")
    straight = train(make_cfg(*ov, runs=tmp_path / "a"))
    rows = list(csv.DictReader(open(Path(straight["run_dir"]) / "metrics.csv")))
    f = schedule.cosine_factor(3, 1e-3, 1e-5)
    assert [float(r["lr"]) for r in rows] == pytest.approx([1e-3 * f(e) for e in range(3)])
    assert float(rows[1]["lr"]) == pytest.approx(0.5 * (1e-3 + 1e-5))
    assert float(rows[-1]["lr"]) == pytest.approx(1e-5)
    _patch_loss(monkeypatch, fail_at_call=7 + 3, exc=_Interrupt)
    with pytest.raises(_Interrupt):
        train(make_cfg(*ov, runs=tmp_path / "b"))
    monkeypatch.undo()
    resumed = train(make_cfg(*ov, runs=tmp_path / "b"))
    rows_b = list(csv.DictReader(open(Path(resumed["run_dir"]) / "metrics.csv")))
    assert [r["lr"] for r in rows_b] == [r["lr"] for r in rows]
    _assert_same_weights(Path(straight["run_dir"]) / "checkpoint_final.pt",
                         Path(resumed["run_dir"]) / "checkpoint_final.pt")


def test_bad_schedule_is_refused_before_writing(make_cfg, tmp_path) -> None:
    for bad, key in (("optim.schedule=step", "optim.schedule"),
                     ("optim.cosine.min_lr=-1", "optim.cosine.min_lr")):
        with pytest.raises(ValueError, match=key):
            train(make_cfg("optim.schedule=cosine", bad, runs=tmp_path / "x"))
    assert not (tmp_path / "x").exists()


@pytest.mark.slow
@pytest.mark.skipif(not any(__import__("shutil").which(c) for c in ("g++", "c++", "clang++")),
                    reason="torch.compile on the CPU needs a C++ compiler")
def test_compiled_training_matches_eager(make_cfg, tmp_path) -> None:
    """train.compile=true: the same run's val DSC within 0.02 of eager, plain checkpoints (no
    torch.compile prefix) that load into an uncompiled model."""
    eager = train(make_cfg("train.max_epochs=1", runs=tmp_path / "e"))
    comp = train(make_cfg("train.max_epochs=1", "train.compile=true", runs=tmp_path / "c"))
    assert comp["best_val_dsc"] == pytest.approx(eager["best_val_dsc"], abs=0.02)
    sd = _weights(Path(comp["run_dir"]) / "checkpoint_final.pt")
    assert sd.keys() == _weights(Path(eager["run_dir"]) / "checkpoint_final.pt").keys()
    assert not any("_orig_mod" in k for k in sd)
    model, _ = load_model(Path(comp["run_dir"]) / "checkpoint_final.pt")
    assert model(torch.rand(1, 3, 3, 32, 32)).shape == (1, 1, 32, 32)


def test_bad_compile_value_is_refused(make_cfg, tmp_path, monkeypatch) -> None:
    with pytest.raises(ValueError, match="train.compile"):
        train(make_cfg("train.compile=maybe", runs=tmp_path / "x"))
    monkeypatch.setattr("shutil.which", lambda name: None)  # a machine without a C++ compiler
    with pytest.raises(ValueError, match="C\\+\\+ compiler"):
        train(make_cfg("train.compile=true", "device=cpu", runs=tmp_path / "y"))
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()
