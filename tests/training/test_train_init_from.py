"""train.init_from: strict loading, ensemble branches, reference path, encoder freezing."""

from __future__ import annotations

import pytest
import torch

from lumenseg.models import build_model
from lumenseg.training import train
from lumenseg.training.checkpoint import checkpoint_path, save_checkpoint
from lumenseg.training.finetune import (
    InitFromError,
    is_encoder_param,
    load_init_weights,
    resolve_init_path,
)


def _fake_ckpt(path, model, kind, filters):
    save_checkpoint(path, {"model": model.state_dict(), "meta": {
        "kind": kind, "image_size": [32, 32], "n_frames": 3, "filters": filters}})
    return path


def test_loads_exactly_and_picks_the_ensemble_branch(tmp_path):
    torch.manual_seed(0)
    ens = build_model("ensemble", [4, 8], "conv3d")
    _fake_ckpt(tmp_path / "checkpoint_final.pt", ens, "ensemble", [4, 8])
    for kind in ("sf", "mf", "ensemble"):
        m = build_model(kind, [4, 8], "conv3d", n_frames=3)
        info = load_init_weights(m, tmp_path, kind)  # the run folder form
        assert info["source_kind"] == "ensemble"
        src = ens if kind == "ensemble" else getattr(ens, kind)
        for k, v in src.state_dict().items():
            torch.testing.assert_close(m.state_dict()[k], v, rtol=0, atol=0)


def test_shape_mismatch_is_a_clear_error(tmp_path):
    p = _fake_ckpt(tmp_path / "a.pt", build_model("sf", [4, 8], "conv3d"), "sf", [4, 8])
    with pytest.raises(InitFromError, match=r"shape mismatch.*model.filters"):
        load_init_weights(build_model("sf", [8, 16], "conv3d"), p, "sf")
    with pytest.raises(InitFromError, match="missing"):  # an SF checkpoint has no MF stem
        load_init_weights(build_model("mf", [4, 8], "conv3d", n_frames=3), p, "mf")


def test_reference_absent_says_so_and_bad_paths_fail(tmp_path, monkeypatch):
    import lumenseg.training.finetune as ft

    monkeypatch.setattr(ft, "REFERENCE_DIR", tmp_path / "models" / "reference")
    with pytest.raises(InitFromError, match="reference model has not been built"):
        resolve_init_path("reference", "sf")
    with pytest.raises(InitFromError, match="no such file"):
        resolve_init_path(tmp_path / "nope", "sf")
    ref = tmp_path / "models" / "reference"
    ref.mkdir(parents=True)
    _fake_ckpt(ref / "weights.pt", build_model("sf", [4, 8], "conv3d"), "sf", [4, 8])
    assert resolve_init_path("reference", "sf") == ref / "weights.pt"


@pytest.mark.slow
def test_finetune_run_freezes_the_encoder_then_trains_it(make_cfg, tmp_path):
    src = train(make_cfg("model=sf", "train.max_epochs=1", "train.limit_train_batches=2",
                         runs=tmp_path / "src"))
    w0 = torch.load(checkpoint_path(src["run_dir"]), weights_only=True)["model"]

    def run(epochs, name):
        r = train(make_cfg("model=sf", f"train.max_epochs={epochs}", "train.limit_train_batches=2",
                           f"train.init_from={src['run_dir']}", "train.freeze_encoder_epochs=1",
                           "train.early_stopping_patience=99", "train.lr=0.05",
                           runs=tmp_path / name))
        ck = torch.load(checkpoint_path(r["run_dir"], "latest"), weights_only=True)
        return ck["model"], ck["meta"]

    w1, meta = run(1, "ft1")
    assert meta["init_from"].endswith("checkpoint_final.pt") and meta["freeze_encoder_epochs"] == 1
    enc = [k for k in w0 if is_encoder_param(k) and k.endswith("weight")]
    dec = [k for k in w0 if k.startswith("unet.decoder") and k.endswith("weight")]
    assert enc and dec
    assert all(torch.equal(w0[k], w1[k]) for k in enc if "running" not in k)
    assert any(not torch.equal(w0[k], w1[k]) for k in dec)
    w2, _ = run(2, "ft2")  # epoch 2: the encoder is trained too
    assert any(not torch.equal(w0[k], w2[k]) for k in enc)


def test_published_folder_plain_weights_and_weights_json(tmp_path, monkeypatch):
    """models/reference as lumenseg.export.model_card writes it: weights.pt is a plain state dict."""
    import json

    import lumenseg.training.finetune as ft
    from lumenseg.training.finetune import load_weights_model

    torch.manual_seed(1)
    ens = build_model("ensemble", [4, 8], "conv3d")
    ref = tmp_path / "models" / "reference"
    ref.mkdir(parents=True)
    torch.save({k: v.half() if v.is_floating_point() else v for k, v in ens.state_dict().items()},
               ref / "weights.pt")  # float16, as lumenseg.export.model_card stores it
    (ref / "weights.json").write_text(json.dumps({
        "build": {"kind": "ensemble", "filters": [4, 8], "mf_stem": "conv3d", "n_frames": 3,
                  "member_filters": None},
        "meta": {"image_size": [32, 32], "threshold": 0.5}}))
    monkeypatch.setattr(ft, "REFERENCE_DIR", ref)
    sf = build_model("sf", [4, 8], "conv3d")
    info = load_init_weights(sf, "reference", "sf")
    assert info["source_kind"] == "ensemble" and info["path"].endswith("weights.pt")
    torch.testing.assert_close(sf.state_dict(), ens.sf.state_dict(), rtol=1e-3, atol=1e-3)
    assert all(v.dtype != torch.float16 for v in sf.state_dict().values())
    model, meta = load_weights_model(ref)
    assert meta["kind"] == "ensemble" and meta["image_size"] == [32, 32] and not model.training
    (ref / "weights.json").write_text(json.dumps({"build": {"filters": [4, 8]}}))
    with pytest.raises(InitFromError, match="lacks"):
        load_init_weights(sf, ref, "sf")
