"""The field of view on realistic borders (issue 26 part 1): deploy.fov, the detector, darkest.

Frames are synthetic (tests/helpers/fov_frames.py: our borders, derived from what real video
endoscopes show; no real frames are committed). Acceptance: no mask pixel outside the true FOV
beyond a 2 px band at its edge, and a frame with no tissue in view is found=False ("no_fov").
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from deploy import LumenDetector
from deploy.darkest import DarkestRegionDetector
from deploy.fov.detect import FovRule, detect_fov, fov_of_frame
from deploy.fov.tracker import FovTracker, make_fov_tracker
from tests.helpers.fov_frames import DEGRADATIONS, KINDS, frame
from tests.helpers.models import toy_onnx

TOL_PX = 2  # the tolerance band at the FOV's edge


def outside(mask: np.ndarray, fov: np.ndarray, tol: int = TOL_PX) -> int:
    """Mask pixels farther than ``tol`` px outside ``fov``."""
    near = cv2.dilate(fov, np.ones((2 * tol + 1, 2 * tol + 1), np.uint8))
    return int(((mask > 0) & (near == 0)).sum())


@pytest.mark.parametrize("how", DEGRADATIONS)
@pytest.mark.parametrize("kind", KINDS)
def test_fov_of_one_still_on_degraded_borders(kind, how):
    for shape in ((240, 320), (480, 640)):
        img, fov = frame(shape, kind, how, seed=3)
        est = fov_of_frame(img)
        assert outside(est, fov) == 0, (shape, kind, how)
        assert (est & fov).sum() >= 0.93 * fov.sum()  # and most of it is kept


@pytest.mark.parametrize("shape", [(72, 96), (1080, 1920)])
@pytest.mark.parametrize("kind", ["circle", "octagon", "rounded_rect", "bars"])
def test_fov_small_and_large_frames(shape, kind):
    for how in ("noise", "jpeg", "text_logo") if shape[1] < 1000 else ("text_logo",):
        img, fov = frame(shape, kind, how, seed=5)
        est = fov_of_frame(img)
        assert outside(est, fov) == 0 and (est & fov).sum() >= 0.9 * fov.sum(), (kind, how)


def test_a_dark_lumen_along_one_edge_is_not_a_border():
    img, _ = frame((240, 320), "none", "noise", seed=1, lumen=(0.02, 0.5))
    img[:, :60] = (img[:, :60] * 0.1).astype(np.uint8)  # a wall approach: one side dark
    assert fov_of_frame(img).all()


def test_video_learns_over_lit_frames_then_holds():
    shape = (240, 320)
    black = frame(shape, "octagon", "noise", seed=0)[0]
    _, fov = frame(shape, "octagon", "noise", seed=0)
    black[fov > 0] = black[fov == 0].mean()  # a covered lens: nothing lit
    tr = FovTracker(FovRule(frames=3))
    assert not tr.update(black).any() and not tr.held  # nothing lit: no FOV, not counted
    for i, pos in enumerate(((0.3, 0.4), (0.5, 0.6), (0.7, 0.4))):
        est = tr.update(frame(shape, "octagon", "jpeg", seed=i, lumen=pos)[0])
        assert outside(est, fov) == 0
    assert tr.held
    held = tr.update(black)  # held: a dark frame later does not change it
    assert held is est and (held & fov).sum() >= 0.93 * fov.sum()
    assert detect_fov([frame(shape, "octagon", "gif", seed=i)[0] for i in range(4)]).any()


def test_fov_rule_from_config():
    tr = make_fov_tracker({"kind": "auto", "frames": 2, "min_step": 20})
    assert isinstance(tr, FovTracker) and tr.rule.frames == 2 and tr.rule.min_step == 20
    with pytest.raises(ValueError, match="unknown key"):
        make_fov_tracker({"kind": "auto", "frame": 2})
    with pytest.raises(ValueError, match="side_dark"):
        FovRule(side_dark=1.5)


def _everything_lumen(tmp_path):
    """A toy model that marks every pixel as lumen, and a rule that accepts any mask."""
    toy_onnx(channel="grey", threshold=-1.0, k=40.0, folder=tmp_path / "all")
    return {"max_area": 1.0, "min_confidence": 0.0, "min_margin": -1.0}


@pytest.mark.parametrize("kind", ["circle", "octagon", "rounded_rect", "bars"])
def test_detector_marks_nothing_outside_the_fov(tmp_path, kind):
    rule = _everything_lumen(tmp_path)
    for how in DEGRADATIONS:
        det = LumenDetector(tmp_path / "all", decision=rule)  # a single still: no history
        img, fov = frame((240, 320), kind, how, seed=7)
        d = det.update(img)
        assert d.found and outside(d.mask, fov) == 0, how
        assert d.mask.sum() >= 0.9 * fov.sum()


def test_detector_and_darkest_say_no_fov_without_tissue(tmp_path):
    rule = _everything_lumen(tmp_path)
    img, fov = frame((240, 320), "circle", "text_logo", seed=2)
    blank = img.copy()
    blank[fov > 0] = np.random.default_rng(0).integers(0, 25, (int(fov.sum()), 3))  # all border
    for det in (LumenDetector(tmp_path / "all", decision=rule), DarkestRegionDetector()):
        d = det.update(blank)
        assert not d.found and d.reason == "no_fov" and not d.mask.any()
    # a video: FOV learnt, then the lens is covered
    det = LumenDetector(tmp_path / "all", decision=rule)
    for i in range(3):
        assert det.update(frame((240, 320), "circle", "noise", seed=i)[0]).found
    d = det.update(blank)
    assert not d.found and d.reason == "no_fov"


@pytest.mark.parametrize("kind", ["circle", "octagon", "rounded_rect", "clipped_circle"])
def test_darkest_never_picks_the_border(kind):
    for how in DEGRADATIONS:
        img, fov = frame((240, 320), kind, how, seed=4, lumen=(0.4, 0.55))
        d = DarkestRegionDetector().update(img)
        assert d.found and outside(d.mask, fov, 0) == 0, how
        assert np.hypot(d.raw_center[0] - 0.4 * 320, d.raw_center[1] - 0.55 * 240) < 12, how
