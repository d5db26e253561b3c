"""lumenseg-synth's wall cases (ours): look cases that turn into the wall and stay, so that most
of their frames show no lumen; case-name prefixes for datasets that are merged."""

import numpy as np
import pytest

from lumenseg.data.format import load_dataset, read_mask
from lumenseg.data.synth import synthesize
from servo.world.phantom import paper_phantom
from servo.world.wall_turn import wall_turn_poses
from tests.helpers.config import compose


def _cfg(out, *extra):
    return compose("synth", f"out={out}", "cases=4", "frames=10", "test_cases=0",
                   "camera.width=64", "camera.height=48", "endoscope.share=1.0", *extra)


def test_wall_cases_dwell_against_the_wall_with_no_lumen(tmp_path):
    synthesize(_cfg(tmp_path / "w", "wall_cases.share=1.0", "prefix=wall"))
    ds = load_dataset(tmp_path / "w")
    assert [c.case_id for c in ds.cases] == [f"wall_{i:03d}" for i in range(4)]
    dwell = []
    for c in ds.cases:
        assert c.meta["trajectory"] == "wall" and c.meta["endoscope"] is not None
        areas = [float(read_mask(c.mask_path(f)).mean()) for f in c.frames]
        assert areas[0] > 0.0            # it starts looking down the tube
        dwell += areas[4:]               # turn 0.35 of 10 frames: frames 4.. dwell
    assert np.mean([a == 0.0 for a in dwell]) >= 0.6


def test_no_wall_cases_by_default(tmp_path):
    synthesize(_cfg(tmp_path / "d"))
    ds = load_dataset(tmp_path / "d")
    assert all(c.meta["trajectory"] == "free" for c in ds.cases)
    assert ds.cases[0].case_id == "synth_000"


def test_turn_one_is_the_plain_turn():
    ph = paper_phantom("A", seed=3)
    a, _ = wall_turn_poses(ph, 6, np.random.default_rng(5))
    b, _ = wall_turn_poses(ph, 6, np.random.default_rng(5), turn=1.0, drift_mm=5, wobble_deg=5)
    assert all(np.allclose(pa, pb) and np.allclose(ra, rb) for (pa, ra), (pb, rb) in zip(a, b, strict=True))
    c, info = wall_turn_poses(ph, 6, np.random.default_rng(5), turn=0.5, drift_mm=5)
    assert len(c) == 6 and np.allclose(c[0][0], a[0][0])
    z = c[-1][1][:, 2]                   # the last view looks about angle_deg from the axis
    assert np.isclose(np.linalg.norm(z), 1.0) and info["angle_deg"] >= 60.0


def test_a_bad_wall_key_is_named(tmp_path):
    with pytest.raises(ValueError, match="wall_cases"):
        synthesize(_cfg(tmp_path / "x", "wall_cases.share=1.0", "+wall_cases.angle=3"))
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize("bad, key", [("wall_cases.share=2", "wall_cases.share"),
                                      ("wall_cases.turn=0", "wall_cases.turn"),
                                      ("wall_cases.angle_deg=[90,60]", "wall_cases.angle_deg")])
def test_a_bad_wall_value_is_named_before_anything_is_written(tmp_path, bad, key):
    with pytest.raises(ValueError, match=key):
        synthesize(_cfg(tmp_path / "x", bad))
    assert not (tmp_path / "x").exists()
