import json

import numpy as np
import onnx
import pytest
import torch

from deploy import LumenDetector
from deploy.manifest import MANIFEST_KEYS, load_model_manifest
from deploy.sources import read_image
from lumenseg.data.format import load_dataset
from lumenseg.export import export as export_mod
from lumenseg.export.export import ExportError, ParityError, export_model


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["sf", "mf", "ensemble"])
def test_export_passes_parity_and_runs_in_detector(toy_runs, tmp_path, kind):
    rep = export_model(toy_runs[kind], tmp_path / kind, {})
    p = rep["parity"]
    assert p["passed"] and p["max_abs_diff"] <= 1e-4 and p["mask_agreement"] >= 0.999
    assert "validation frames" in p["source"] and p["frames"] > 0
    onnx_path, m = load_model_manifest(tmp_path / kind)
    assert set(m) == set(MANIFEST_KEYS) | {"checks"}
    assert (m["model_kind"], m["T"], m["height"], m["width"], m["precision"]) == (
        kind, 3, 32, 32, "fp32")
    assert (m["members"] is None) == (kind != "ensemble")
    props = {q.key: json.loads(q.value) for q in onnx.load(str(onnx_path)).metadata_props}
    assert props["lumenseg.model_kind"] == kind and props["lumenseg.T"] == 3
    # the graph has a dynamic batch and outputs probabilities
    det = LumenDetector(tmp_path / kind)
    x = np.random.default_rng(0).random((3, 3, 3, 32, 32), dtype=np.float32)
    prob = det.predict(x)
    assert prob.shape == (3, 1, 32, 32) and prob.min() >= 0 and prob.max() <= 1
    case = load_dataset(toy_runs["root"]).cases[0]
    for f in case.frames:
        d = det.update(read_image(case.image_path(f)))
        assert d.mask.shape == (48, 64)
        assert (d.center is None) == (not d.found)


@pytest.mark.slow
def test_ensemble_from_two_checkpoints(toy_runs, tmp_path):
    ckpts = [toy_runs["mf"] / "checkpoint_final.pt", toy_runs["sf"] / "checkpoint_final.pt"]
    rep = export_model(ckpts, tmp_path / "ens", {"data": {"root": str(toy_runs["root"])}})
    m = rep["manifest"]
    assert m["model_kind"] == "ensemble" and rep["parity"]["passed"]
    assert "validation frames" in rep["parity"]["source"]
    assert m["members"] == {"sf": str(ckpts[1]), "mf": str(ckpts[0])}


@pytest.mark.slow
def test_ensemble_from_experiment_folder(toy_runs, tmp_path):
    rep = export_model(toy_runs["runs"], tmp_path / "e", {"kind": "ensemble"})
    assert rep["manifest"]["model_kind"] == "ensemble"
    with pytest.raises(ExportError, match="kind"):
        export_model(toy_runs["sf"], tmp_path / "x", {"kind": "mf"})
    with pytest.raises(ExportError, match="one SF and one MF"):
        export_model([toy_runs["sf"], toy_runs["sf"]], tmp_path / "y", {})


@pytest.mark.slow
def test_parity_failure_exits_without_manifest(toy_runs, tmp_path, monkeypatch):
    """A graph that differs from the PyTorch model (perturbed weights) must not get a manifest."""
    out = tmp_path / "bad"
    # a good export first (with an INT8 variant): both manifests must go away
    export_model(toy_runs["mf"], out, {"precisions": ["int8"], "quantize": {"max_dsc_drop": 1}})
    assert (out / "manifest.json").is_file() and (out / "int8" / "manifest.json").is_file()
    real = export_mod.export_onnx

    def perturbed(model, path, T, size, opset=None):
        import copy

        bad = copy.deepcopy(model)
        with torch.no_grad():
            for prm in bad.parameters():
                prm.add_(0.05 * torch.randn_like(prm))
        return real(bad, path, T, size, opset)

    monkeypatch.setattr(export_mod, "export_onnx", perturbed)
    with pytest.raises(ParityError, match="no manifest.json"):
        export_model(toy_runs["mf"], out, {})
    assert not (out / "manifest.json").exists() and not (out / "int8" / "manifest.json").exists()
    assert json.loads((out / "export.json").read_text())["parity"]["passed"] is False


@pytest.mark.slow
def test_int8_and_fp16_variants(toy_runs, tmp_path, capsys):
    rep = export_model(toy_runs["sf"], tmp_path / "sf",
                       {"precisions": ["int8", "fp16"], "quantize": {"max_dsc_drop": 1.0}})
    assert "DSC" in capsys.readouterr().out
    for p in ("int8", "fp16"):
        v = rep["variants"][p]
        assert v["passed"] and np.isfinite(v["dsc_change"]) and v["speedup"] > 0
        _, m = load_model_manifest(tmp_path / "sf" / p)
        assert m["precision"] == p
        d = LumenDetector(tmp_path / "sf" / p).update(np.zeros((32, 32, 3), np.uint8))
        assert d.mask.shape == (32, 32)
    with pytest.raises(ValueError, match="precisions"):  # bad input: exit 2, nothing written
        export_model(toy_runs["sf"], tmp_path / "z", {"precisions": ["int4"]})
    assert not (tmp_path / "z").exists()


@pytest.mark.slow
def test_missing_dataset_is_a_clear_error(toy_runs, tmp_path):
    from lumenseg.data.format import DatasetError

    with pytest.raises(DatasetError):
        export_model(toy_runs["sf"], tmp_path / "nd", {"data": {"root": str(tmp_path / "none")}})


def test_export_threshold_overrides_the_checkpoints_and_bad_values_are_refused(toy_runs, tmp_path):
    rep = export_model(toy_runs["sf"], tmp_path / "t", {"threshold": 0.7})
    assert json.loads((tmp_path / "t" / "manifest.json").read_text())["threshold"] == 0.7
    assert rep["out"] == str(tmp_path / "t")
    for bad in (1.0, 0, "x", True):
        with pytest.raises(ValueError, match="threshold="):
            export_model(toy_runs["sf"], tmp_path / "b", {"threshold": bad})
    assert not (tmp_path / "b").exists()
