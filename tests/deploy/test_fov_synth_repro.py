"""Issue 26's reproduction: ``lumenseg-synth out=X cases=6 frames=40 seed=11``, case synth_003
(octagon border raised by haze, fluid spilling into it) through models/reference: no lumen
outside the octagon (2 px band), and frames 25-26 (no lumen in view) are found=False."""

from __future__ import annotations

import pytest

from benchmarks.fov_borders import synth_repro


@pytest.mark.slow  # renders 240 frames (~12 s on one core)
def test_reference_finds_no_lumen_outside_the_octagon(tmp_path):
    r = synth_repro(tmp_path)
    assert r["border"]["border"] == "octagon" and len(r["frames"]) == 40
    assert r["max_outside_px"] == 0
    assert [f["found"] for f in r["frames_25_26"]] == [False, False]
