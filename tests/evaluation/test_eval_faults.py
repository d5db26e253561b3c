"""Fault injection for evaluate / cv / export, as a table (MONAI-style): the fault, the input,
the exit code and message fragment, and what must be intact (the earlier evaluation kept)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from deploy.plumbing.commands import classify, one_line
from lumenseg.evaluation.cli import main as evaluate_main
from lumenseg.models import build_model
from lumenseg.training.checkpoint import save_checkpoint
from tests.helpers.config import compose
from tests.helpers.data import make_toy_dataset

pytestmark = pytest.mark.cli  # lumenseg-evaluate's main, in-process (`make test-fast` skips them)

ROOT = Path(__file__).resolve().parents[2]
KINDS = ("sf", "mf", "ensemble")


@pytest.fixture()
def world(tmp_path):
    make_toy_dataset(tmp_path / "data", n_cases=5, n_frames=4, size=(32, 32),
                     test_cases=["case03", "case04"])
    for k in KINDS:
        m = build_model(k, filters=[4, 8])
        meta = {"kind": k, "image_size": [32, 32], "n_frames": 3, "filters": [4, 8],
                "mf_stem": "conv3d", "threshold": 0.5}
        save_checkpoint(tmp_path / "runs" / "t" / k / "final" / "checkpoint_final.pt",
                        {"model": m.state_dict(), "meta": meta})
    return tmp_path


def _run(argv, monkeypatch) -> int:
    monkeypatch.setattr(sys, "argv", ["lumenseg-evaluate", *argv])
    try:
        evaluate_main()
    except SystemExit as e:
        return int(e.code or 0)
    return 0


def _other_dataset(w: Path) -> list[str]:
    make_toy_dataset(w / "other", n_cases=5, n_frames=4, size=(32, 32),
                     test_cases=["case03", "case04"])
    d = json.loads((w / "other" / "dataset.json").read_text())
    d["name"] = "other"
    (w / "other" / "dataset.json").write_text(json.dumps(d))
    return [f"data.root={w / 'other'}"]


def _bad_mask(w: Path) -> list[str]:
    cv2.imwrite(str(w / "data" / "case03" / "masks" / "000001.png"), np.full((32, 32), 9, np.uint8))
    return []


HOLD = ("import sys, time; from deploy.plumbing.runlock import run_lock\n"
        "with run_lock(sys.argv[1]):\n    print('locked', flush=True); time.sleep(60)\n")


# fault, setup(world) -> extra overrides, exit code, message fragment
FAULTS = [
    ("splits.json of another dataset", _other_dataset, 2, "was made from the dataset"),
    ("a test mask that is not binary", _bad_mask, 2, "fails the dataset check"),
]


@pytest.mark.parametrize("fault, setup, code, fragment", FAULTS, ids=[f[0] for f in FAULTS])
def test_evaluate_refuses_and_keeps_the_earlier_evaluation(fault, setup, code, fragment, world,
                                                           monkeypatch, capsys) -> None:
    base = [f"runs_dir={world / 'runs'}", "name=t", "data.image_size=32", "evaluate.n_overlays=1",
            "evaluate.save_predictions=false"]
    assert _run([*base, f"data.root={world / 'data'}"], monkeypatch) == 0
    summary = world / "runs" / "t" / "evaluation" / "summary.json"
    before = summary.read_bytes()
    extra = setup(world)
    args = [*base, *([f"data.root={world / 'data'}"] if not extra else extra)]
    assert _run(args, monkeypatch) == code
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith("lumenseg-evaluate: error:") and fragment in err, err
    assert summary.read_bytes() == before           # intact: not overwritten


def test_evaluation_output_locked_by_another_evaluation(world, monkeypatch, capsys) -> None:
    out = world / "runs" / "t" / "evaluation"
    p = subprocess.Popen([sys.executable, "-c", HOLD, str(out)], stdout=subprocess.PIPE, text=True,
                         env={**os.environ, "PYTHONPATH": str(ROOT)})
    try:
        assert p.stdout.readline().strip() == "locked"
        code = _run([f"runs_dir={world / 'runs'}", "name=t", f"data.root={world / 'data'}",
                     "data.image_size=32"], monkeypatch)
        assert code == 2 and f"in use by pid {p.pid}" in capsys.readouterr().err
        assert not (out / "summary.json").exists()
    finally:
        p.kill()
        p.wait()


def test_cv_checks_the_dataset_before_splits(world) -> None:
    from lumenseg.data.format import DatasetError
    from lumenseg.evaluation.cv import check_cv_config

    _bad_mask(world)
    cfg = compose("cv", f"runs_dir={world / 'runs2'}", "name=c", f"data.root={world / 'data'}")
    with pytest.raises(DatasetError, match="not binary"):
        check_cv_config(cfg)
    assert not (world / "runs2" / "c" / "splits.json").exists()


def test_export_hydra_logs_go_under_out() -> None:
    from lumenseg.export.task import hydra_dir_argv

    argv = hydra_dir_argv(["lumenseg-export", "run=r", "out=models/x"])
    assert argv[-1] == "hydra.run.dir=models/x/.hydra/lumenseg-export"
    assert hydra_dir_argv(["lumenseg-export", "run=r"]) == ["lumenseg-export", "run=r"]


@pytest.mark.parametrize("exc, code, fragment", [
    (ValueError("train.lr='abc': expected a number"), 2, "train.lr"),
    (FileNotFoundError("x.pt: no such checkpoint"), 2, "x.pt"),
    (PermissionError(13, "Permission denied", "/ro/runs"), 2, "/ro/runs: permission denied"),
    (OSError(28, "No space left on device", "/runs/x/metrics.csv"), 1, "No space left"),
    (RuntimeError("[enforce fail at inline_container.cc:603] . unexpected pos 64 vs 0"), 1,
     "disk full?"),
    (RuntimeError("Caught ValueError in DataLoader worker process 0.\nOriginal Traceback (most "
                  "recent call last):\n  File \"x.py\", line 1\nValueError: bad frame"), 1,
     "ValueError: bad frame"),
])
def test_error_classification(exc, code, fragment) -> None:
    c, msg = classify(exc)
    assert c == code and fragment in msg and "\n" not in msg and "\n" not in one_line(exc)
