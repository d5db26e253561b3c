"""lumenseg-synth: a tiny run makes a valid dataset; same seed, same bytes."""

import subprocess
import sys
from pathlib import Path

import pytest

from deploy.sources import read_image
from lumenseg.data.check import check_dataset
from lumenseg.data.format import load_dataset, read_mask
from lumenseg.data.synth import case_plan, synthesize
from servo.world.appearance import HELD_OUT_HUE, TRAIN_HUES
from tests.helpers.config import compose


def _cfg(out, **kw):
    over = [f"out={out}", "cases=3", "frames=4", "test_cases=1", "camera.width=64",
            "camera.height=48"] + [f"{k}={v}" for k, v in kw.items()]
    return compose("synth", *over)


def test_tiny_run_is_a_valid_dataset(tmp_path):
    s = synthesize(_cfg(tmp_path / "d"))
    rep = check_dataset(tmp_path / "d")
    assert rep.ok, rep.problems
    ds = load_dataset(tmp_path / "d")
    assert [c.case_id for c in ds.cases] == s["cases"] and len(ds.cases) == 3
    assert ds.meta["test_cases"] == [ds.cases[-1].case_id] == s["test_cases"]
    for c in ds.cases:
        assert c.frames == [0, 1, 2, 3]
        assert c.meta["source"] == "synthetic" and c.meta["fps"] == 10
        assert {"subject", "hue", "seed"} <= set(c.meta)
        assert read_image(c.image_path(0)).shape == (48, 64, 3)
        assert read_mask(c.mask_path(3)).shape == (48, 64)
    assert ds.cases[-1].meta["hue"] == HELD_OUT_HUE
    assert all(c.meta["hue"] in TRAIN_HUES for c in ds.cases[:-1])


def test_same_seed_same_bytes(tmp_path):
    synthesize(_cfg(tmp_path / "a", seed=4))
    synthesize(_cfg(tmp_path / "b", seed=4))
    fa = sorted(p.relative_to(tmp_path / "a") for p in (tmp_path / "a").rglob("*") if p.is_file())
    fb = sorted(p.relative_to(tmp_path / "b") for p in (tmp_path / "b").rglob("*") if p.is_file())
    assert fa == fb and len(fa) > 10
    for rel in fa:
        assert (tmp_path / "a" / rel).read_bytes() == (tmp_path / "b" / rel).read_bytes(), rel


def test_held_out_hue_never_in_training_plan():
    plan = case_plan(20, 4, 0, {"paper_fraction": 0.5, "test_paths": ["A", "B", "C", "D"]})
    assert [p["held_out_hue"] for p in plan] == [False] * 16 + [True] * 4
    assert HELD_OUT_HUE not in [p["hue"] for p in plan[:16]]
    with pytest.raises(ValueError, match="test_cases"):
        case_plan(2, 3, 0, {})


@pytest.mark.slow
def test_cli_writes_dataset_and_rejects_bad_values(tmp_path):
    exe = [sys.executable, "-m", "lumenseg.data.synth_task", f"runs_dir={tmp_path / 'runs'}"]
    ok = subprocess.run(exe + [f"out={tmp_path / 'd'}", "cases=4", "frames=3", "test_cases=1",
                               "camera.width=32", "camera.height=24"],
                        capture_output=True, text=True, timeout=120)
    assert ok.returncode == 0, ok.stderr
    assert (Path(tmp_path) / "d" / "dataset.json").is_file()
    bad = subprocess.run(exe + [f"out={tmp_path / 'e'}", "cases=2", "test_cases=5"],
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "cases=2: expected at least 8" in bad.stderr
    assert not (tmp_path / "e").exists()


def test_robot_mode_renders_the_robot_views(tmp_path):
    s = synthesize(_cfg(tmp_path / "r", **{"trajectory.mode": "robot"}))
    assert check_dataset(tmp_path / "r").ok
    ds = load_dataset(tmp_path / "r")
    assert all(c.meta["trajectory"] == "robot" for c in ds.cases) and s["frames"] == 12
    with pytest.raises(ValueError, match="mode"):
        synthesize(_cfg(tmp_path / "x", **{"trajectory.mode": "bogus"}))
