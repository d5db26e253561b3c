"""lumenseg-evaluate on hand-made checkpoints: outputs, summary.json consistency, bad input."""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from deploy.plumbing.fileio import write_json_atomic
from lumenseg.data.format import read_mask
from lumenseg.evaluation import scoring, stats
from lumenseg.evaluation.evaluate import EvaluationError, run_evaluation
from lumenseg.models import build_model
from lumenseg.training.checkpoint import save_checkpoint
from tests.helpers.config import compose
from tests.helpers.data import make_toy_dataset

KINDS = ("sf", "mf", "ensemble")


def _ckpt(run_dir: Path, kind: str, size=(32, 32), seed=0) -> None:
    torch.manual_seed(seed)
    m = build_model(kind, filters=[4, 8])
    with torch.no_grad():  # bias the head so that the untrained nets predict something partial
        for p in m.parameters():
            p.add_(0.05 * torch.randn_like(p))
    meta = {"kind": kind, "image_size": list(size), "n_frames": 3, "filters": [4, 8],
            "mf_stem": "conv3d", "threshold": 0.5}
    save_checkpoint(run_dir / "checkpoint_final.pt", {"model": m.state_dict(), "meta": meta})


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("ev")
    make_toy_dataset(tmp / "data", n_cases=5, n_frames=5, size=(40, 48), test_cases=["case03", "case04"])
    for i, k in enumerate(KINDS):
        _ckpt(tmp / "runs" / "t" / k / "final", k, seed=i)
    return tmp


def _cfg(tmp: Path, *extra: str):
    return compose("evaluate", f"runs_dir={tmp / 'runs'}", "name=t", f"data.root={tmp / 'data'}",
                   "data.image_size=32", "evaluate.n_overlays=2", *extra)


@pytest.fixture(scope="module")
def summary(world):
    run_evaluation(_cfg(world))
    out = world / "runs" / "t" / "evaluation"
    return out, json.loads((out / "summary.json").read_text())


def test_every_output_written(summary):
    out, s = summary
    for f in ("summary.json", "report.md", "dsc_boxplot.png", "overlays.png"):
        assert (out / f).is_file() and (out / f).stat().st_size > 0
    assert s["models"] == list(KINDS) and s["n_frames"] == 10
    assert s["test_cases"] == ["case03", "case04"]
    for k in KINDS:
        assert len(s["rows"][k]) == 10
        assert len(list((out / "predictions" / k).rglob("*.png"))) == 10
        assert set(s["rows"][k][0]) >= {"case", "frame", "dsc", "iou", "precision", "recall",
                                        "center_error_px"}
    text = (out / "report.md").read_text()
    assert "Kruskal-Wallis" in text and "Friedman" in text and "Holm" in text


def test_summary_recomputes_from_its_rows(summary):
    _, s = summary
    dsc = {k: [r["dsc"] for r in s["rows"][k]] for k in KINDS}
    for k in KINDS:
        assert s["metrics"][k]["dsc"]["median"] == pytest.approx(np.median(dsc[k]))
        q1, q3 = np.percentile(dsc[k], [25, 75])
        assert s["metrics"][k]["dsc"]["iqr"] == pytest.approx(q3 - q1)
        ce = [r["center_error_px"] for r in s["rows"][k] if r["center_error_px"] is not None]
        assert s["metrics"][k]["center_error_px"]["n"] == len(ce)
        missing = s["metrics"][k]["center_error_px"]["n_missing"]
        assert missing + len(ce) == len(s["rows"][k])
    again = stats.compare(dsc)
    assert s["tests"]["kruskal"]["H"] == pytest.approx(again["kruskal"]["H"])
    assert s["tests"]["kruskal"]["p"] == pytest.approx(again["kruskal"]["p"])
    assert s["tests"]["kruskal"]["n"] == 30
    assert s["tests"]["friedman"]["p"] == pytest.approx(again["friedman"]["p"])
    assert s["tests"]["friedman"]["n"] == 10
    for a, b in zip(s["tests"]["wilcoxon"], again["wilcoxon"], strict=True):
        assert (a["a"], a["b"]) == (b["a"], b["b"])
        assert a["p_holm"] == pytest.approx(b["p_holm"])
    pc = {k: list(scoring.per_case(s["rows"][k]).values()) for k in KINDS}
    assert s["tests"]["per_case"]["kruskal"]["n"] == 6
    assert s["tests"]["per_case"]["kruskal"]["p"] == pytest.approx(stats.kruskal(pc)["p"])


def test_saved_predictions_reproduce_dsc(summary, world):
    out, s = summary
    for k in KINDS:
        for r in s["rows"][k]:
            pred = read_mask(out / "predictions" / k / r["case"] / f"{r['frame']:06d}.png")
            gt = read_mask(world / "data" / r["case"] / "masks" / f"{r['frame']:06d}.png")
            assert pred.shape == gt.shape == (40, 48)
            assert scoring.frame_scores(pred, gt)["dsc"] == pytest.approx(r["dsc"])


def _fresh(tmp_path, world):
    shutil.copytree(world / "data", tmp_path / "data")
    for k in KINDS:
        shutil.copytree(world / "runs" / "t" / k, tmp_path / "runs" / "t" / k)
    return tmp_path


def test_never_trained_model(tmp_path, world):
    t = _fresh(tmp_path, world)
    (t / "runs" / "t" / "mf" / "final" / "checkpoint_final.pt").unlink()
    with pytest.raises(EvaluationError, match="'mf' was never trained"):
        run_evaluation(_cfg(t))
    assert not (t / "runs" / "t" / "evaluation").exists()


def test_wrong_kind_and_wrong_size(tmp_path, world):
    t = _fresh(tmp_path, world)
    with pytest.raises(EvaluationError, match="trained at input size \\[32, 32\\].*\\[64, 64\\]"):
        run_evaluation(_cfg(t, "data.image_size=64"))
    _ckpt(t / "runs" / "t" / "mf" / "final", "sf")
    with pytest.raises(EvaluationError, match="holds a 'sf' model, expected 'mf'"):
        run_evaluation(_cfg(t))
    assert not (t / "runs" / "t" / "evaluation").exists()


def test_leaking_split_and_empty_test(tmp_path, world):
    t = _fresh(tmp_path, world)
    cfg = _cfg(t)
    splits = json.loads((world / "runs" / "t" / "splits.json").read_text())
    splits["folds"][0]["train"].append("case03")
    write_json_atomic(t / "runs" / "t" / "splits.json", splits)
    with pytest.raises(ValueError, match="test cases \\['case03'\\]"):
        run_evaluation(cfg)
    splits = json.loads((world / "runs" / "t" / "splits.json").read_text())
    splits["test"] = []
    write_json_atomic(t / "runs" / "t" / "splits.json", splits)
    with pytest.raises(EvaluationError, match="test set has no cases"):
        run_evaluation(cfg)
    assert not (t / "runs" / "t" / "evaluation").exists()


@pytest.mark.slow
def test_cli_exits_nonzero_with_message(tmp_path, world):
    import subprocess
    import sys

    t = _fresh(tmp_path, world)
    (t / "runs" / "t" / "sf" / "final" / "checkpoint_final.pt").unlink()
    exe = Path(sys.executable).parent / "lumenseg-evaluate"
    p = subprocess.run([str(exe), f"runs_dir={t / 'runs'}", "name=t", f"data.root={t / 'data'}",
                        "data.image_size=32"], capture_output=True, text=True, timeout=120)
    assert p.returncode == 2
    assert "model 'sf' was never trained" in p.stderr


def test_no_overlays_when_zero_asked(world, tmp_path):
    out = tmp_path / "ev0"
    run_evaluation(_cfg(world, "evaluate.n_overlays=0", f"evaluate.out_dir={out}",
                        "evaluate.save_predictions=false", "evaluate.models.mf=null",
                        "evaluate.models.ensemble=null"))
    assert (out / "summary.json").is_file() and not (out / "overlays.png").exists()
