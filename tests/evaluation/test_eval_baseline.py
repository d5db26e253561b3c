"""evaluate.baselines: the dark-region detector is scored beside the networks, outside the tests."""

import json

import pytest

from deploy.darkest import DarkestRegionDetector
from deploy.sources import read_image
from lumenseg.data.format import read_mask
from lumenseg.evaluation import scoring
from lumenseg.evaluation.evaluate import EvaluationError, run_evaluation
from tests.helpers.config import compose
from tests.helpers.data import make_toy_dataset


def _cfg(tmp, *extra):
    return compose("evaluate", f"runs_dir={tmp / 'runs'}", "name=t", f"data.root={tmp / 'data'}",
                   "data.image_size=32", "evaluate.n_overlays=1", "evaluate.models.mf=null",
                   "evaluate.models.ensemble=null", "evaluate.save_predictions=false", *extra)


def test_darkest_rows_report_and_stats_unchanged(tmp_path):
    import test_eval_evaluate as te  # the hand-made checkpoint helper

    make_toy_dataset(tmp_path / "data", n_cases=4, n_frames=4, size=(40, 48),
                     test_cases=["case03"])
    te._ckpt(tmp_path / "runs" / "t" / "sf" / "final", "sf")
    s = run_evaluation(_cfg(tmp_path))
    assert s["models"] == ["sf"] and list(s["baselines"]) == ["darkest"]
    rows = s["baselines"]["darkest"]["rows"]
    assert [(r["case"], r["frame"]) for r in rows] == [("case03", i) for i in range(4)]

    det, case = DarkestRegionDetector(), tmp_path / "data" / "case03"
    for r in rows:  # the rows are the detector's own masks scored against the ground truth
        d = det.update(read_image(case / "images" / f"{r['frame']:06d}.png"))
        gt = read_mask(case / "masks" / f"{r['frame']:06d}.png")
        assert r["dsc"] == pytest.approx(scoring.frame_scores(d.mask, gt)["dsc"])
    out = tmp_path / "runs" / "t" / "evaluation"
    assert "darkest (baseline)" in (out / "report.md").read_text()
    assert json.loads((out / "summary.json").read_text())["tests"]["kruskal"]["n"] == 4  # sf only
    with pytest.raises(EvaluationError, match="evaluate.baselines"):
        run_evaluation(_cfg(tmp_path, "evaluate.baselines=[brightest]"))
