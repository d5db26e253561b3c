"""lumenseg-evaluate on exported models (model_path=, model folders / .onnx in evaluate.models)
and on a test-only dataset (evaluate.cases=all): issue 26, part 4."""

from __future__ import annotations

import json

import numpy as np
import pytest

from deploy.detector import LumenDetector
from deploy.sources import read_image
from lumenseg.data.format import read_mask
from lumenseg.evaluation import scoring
from lumenseg.evaluation.evaluate import EvaluationError, run_evaluation
from tests.conftest import compose, toy_onnx
from tests.helpers.data import make_toy_dataset


def _cfg(tmp, *extra):
    return compose("evaluate", f"runs_dir={tmp / 'runs'}", "name=t", f"data.root={tmp / 'data'}",
                   "evaluate.n_overlays=2", *extra)


def _data_and_model(tmp):
    # a test-only dataset: every case is a test case, no training split could be made
    make_toy_dataset(tmp / "data", n_cases=2, n_frames=3, size=(48, 64),
                     test_cases=["case00", "case01"])
    toy_onnx(3, 48, 64, channel="grey", threshold=0.3, dark=True, folder=tmp / "toy")
    return tmp / "toy"


def test_model_folder_on_a_test_only_dataset(tmp_path):
    model = _data_and_model(tmp_path)
    s = run_evaluation(_cfg(tmp_path, f"model_path={model}", "evaluate.cases=all"))
    assert s["models"] == ["toy"] and s["cases"] == "all" and s["splits"] is None
    assert s["n_frames"] == 6 and list(s["baselines"]) == ["darkest"]
    assert not (tmp_path / "runs" / "t" / "splits.json").exists()
    det = LumenDetector(model)
    for r in s["rows"]["toy"][:3]:  # case00 in video order: the detector's own masks
        img = read_image(tmp_path / "data" / "case00" / "images" / f"{r['frame']:06d}.png")
        gt = read_mask(tmp_path / "data" / "case00" / "masks" / f"{r['frame']:06d}.png")
        d = det.update(img)
        want = d.mask if d.found else np.zeros_like(gt)
        assert r["dsc"] == pytest.approx(scoring.frame_scores(want, gt)["dsc"])
        assert r["found"] == d.found
    m = s["metrics"]["toy"]
    assert m["dsc"]["median"] > 0.8 and m["found_rate"] == 1.0 and m["n_with_lumen"] == 6
    out = tmp_path / "runs" / "t" / "evaluation"
    report = (out / "report.md").read_text()
    assert "evaluate.cases=all" in report and "found (frames with a lumen)" in report
    assert (out / "dsc_boxplot.png").is_file() and (out / "overlays.png").is_file()
    saved = json.loads((out / "summary.json").read_text())
    assert saved["hyperparameters"]["runs"]["toy"]["exported"] is True
    kw = saved["tests_with_baselines"]["kruskal"]  # the model against the dark-region baseline
    assert kw["n_groups"] == 2 and kw["p"] is not None and "darkest (baseline)" in report


def test_two_exported_models_get_the_tests(tmp_path):
    model = _data_and_model(tmp_path)
    toy_onnx(3, 48, 64, channel="grey", threshold=0.2, dark=True, folder=tmp_path / "tight")
    s = run_evaluation(_cfg(tmp_path, "evaluate.cases=all", f"evaluate.models.sf={model}",
                            "evaluate.models.mf=null",
                            f"evaluate.models.ensemble={tmp_path / 'tight' / 'model.onnx'}"))
    assert s["models"] == ["sf", "ensemble"]
    assert s["tests"]["kruskal"]["n_groups"] == 2 and s["tests"]["kruskal"]["p"] is not None


def test_missing_model_path_is_bad_input(tmp_path):
    _data_and_model(tmp_path)
    with pytest.raises(EvaluationError, match="model_path=.*nomodel"):
        run_evaluation(_cfg(tmp_path, f"model_path={tmp_path / 'nomodel.onnx'}",
                            "evaluate.cases=all"))
    assert not (tmp_path / "runs" / "t" / "evaluation").exists()
    with pytest.raises(EvaluationError, match="evaluate.cases=some"):
        run_evaluation(_cfg(tmp_path, "model_path=x.onnx", "evaluate.cases=some"))
