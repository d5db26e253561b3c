"""The demo's steps run end to end at toy sizes and a second run skips what is done."""

from pathlib import Path

import pytest

import lumenseg.demo as demo
from lumenseg.demo import reference_model, run_demo
from tests.helpers.config import compose

TOY = [
    "synth.cases=5", "synth.frames=6",
    "synth.overrides=['test_cases=1','camera.width=64','camera.height=48']",
    "ablate_overrides=['experiment=demo','ablate.cv=false','data.image_size=32',"
    "'model.filters=[4,8]','train.max_epochs=1','data.augment.enabled=false','ablate.parallel=1']",
    "servo.paths=[A]", "servo.detectors=[oracle]",  # a 1-epoch toy net finds no lumen
    "servo.reference=false",
    "servo.overrides=['rig.camera.width=64','rig.camera.height=48','experiments.max_time_s=20','detector=oracle','experiments.workers=1']",
]


def _cfg(tmp_path: Path):
    return compose("demo", f"runs_dir={tmp_path / 'runs'}", f"data_root={tmp_path / 'data'}", *TOY)


@pytest.mark.slow
def test_demo_end_to_end_at_toy_size(tmp_path, capsys):
    cfg = _cfg(tmp_path)
    report = run_demo(cfg)
    runs = tmp_path / "runs" / "demo"
    assert report == runs / "report.md"
    for rel in ("evaluation/report.md", "evaluation/summary.json", "evaluation/dsc_boxplot.png",
                "export/ensemble/model.onnx", "export/ensemble/manifest.json",
                "servo/navigation/results.json", "servo/navigation/table.md"):
        assert (runs / rel).is_file(), rel
    text = report.read_text()
    assert "(missing" not in text and "Navigation task" in text
    assert "cross-validation: not run" in text and not (runs / "cv").exists()  # the demo's default
    capsys.readouterr()
    run_demo(cfg)  # everything is there now: the steps say so and skip
    out = capsys.readouterr().out
    assert "export ensemble to ONNX: already done" in out
    assert "navigation task: already done" in out


def test_reference_model_joins_the_demo_only_when_exported(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(demo, "REFERENCE_DIR", tmp_path / "reference")
    assert reference_model(True) is None  # not there: left out, and the line says where to look
    assert "holds no exported model" in capsys.readouterr().out
    (tmp_path / "reference").mkdir()
    (tmp_path / "reference" / "model.onnx").write_bytes(b"x")
    assert reference_model(True) is None  # no manifest: not an exported model
    (tmp_path / "reference" / "manifest.json").write_text("{}")
    assert reference_model(True) == tmp_path / "reference"
    assert reference_model(False) is None
