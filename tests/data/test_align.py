"""Appearance alignment of renders to real frames (lumenseg/data/align.py) and the endoscope-look
cases of lumenseg-synth (configs/endoscope/default.yaml, align.*)."""

import cv2
import numpy as np
import pytest

from deploy.fov.shapes import scope_border
from deploy.sources import read_image
from lumenseg.data.align import align, colour_match, fda, real_frames
from lumenseg.data.format import load_dataset, read_mask
from lumenseg.data.synth import synthesize
from tests.helpers.config import compose


def _pair(seed=0, h=48, w=64):
    rng = np.random.default_rng(seed)
    src = np.clip(rng.normal(120, 30, (h, w, 3)), 0, 255).astype(np.uint8)
    ref = np.clip(rng.normal(60, 10, (h, w, 3)) + np.array([80, 10, 0]), 0, 255).astype(np.uint8)
    return src, ref


def test_fda_moves_the_mean_colour_to_the_real_frame_and_keeps_the_structure():
    src, ref = _pair()
    out = fda(src, ref, 0.05)
    assert out.shape == src.shape and out.dtype == np.uint8
    assert np.abs(out.mean((0, 1)) - ref.mean((0, 1))).max() < 3.0
    hp = lambda x: x.astype(np.float32) - cv2.GaussianBlur(x.astype(np.float32), (0, 0), 3)  # noqa: E731
    assert np.corrcoef(hp(out).ravel(), hp(src).ravel())[0, 1] > 0.9
    with pytest.raises(ValueError, match="beta"):
        fda(src, ref, 0.6)


def test_colour_match_matches_lab_statistics_and_keep_pixels_stay():
    src, ref = _pair(1)
    out = colour_match(src, ref)
    lo, lr = (cv2.cvtColor(x, cv2.COLOR_RGB2LAB).reshape(-1, 3).astype(float) for x in (out, ref))
    assert np.abs(lo.mean(0) - lr.mean(0)).max() < 4.0
    keep = scope_border(src.shape[:2], "circle", 0.8)
    out2 = align(src, ref, "colour", keep=keep)
    np.testing.assert_array_equal(out2[keep], src[keep])
    assert align(src, ref, "none") is src
    with pytest.raises(ValueError, match="align.method"):
        align(src, ref, "cyclegan")


def test_real_frames_glob_must_match(tmp_path):
    with pytest.raises(ValueError, match="no image matches"):
        real_frames(str(tmp_path / "*.jpg"))


def test_synth_endoscope_cases_are_seeded_labelled_inside_the_fov_and_aligned(tmp_path):
    ref = np.zeros((40, 40, 3), np.uint8)
    ref[5:35, 5:35] = (200, 90, 60)
    cv2.imwrite(str(tmp_path / "real.png"), ref)
    over = ["cases=3", "frames=2", "test_cases=1", "camera.width=64", "camera.height=48",
            "endoscope.share=1.0", "endoscope.look.border_prob=1.0", "align.method=colour",
            "align.share=1.0", f"align.frames={tmp_path}/*.png", "seed=3"]
    a = synthesize(compose("synth", f"out={tmp_path / 'a'}", *over))
    synthesize(compose("synth", f"out={tmp_path / 'b'}", *over))
    ds = load_dataset(tmp_path / "a")
    assert ds.meta["align"]["frames"] == [str(tmp_path / "real.png")]
    train = [c for c in ds.cases if c.case_id not in a["test_cases"]]
    assert len(train) == 2
    for c in train:
        look = c.meta["endoscope"]
        assert look is not None and c.meta["align"]["method"] == "colour"
        outside = scope_border((48, 64), look["border"], look["border_radius"])
        for f in c.frames:
            img, m = read_image(c.image_path(f)), read_mask(c.mask_path(f))
            assert m[outside].max() == 0
            assert int(img[outside].max()) <= 20
            other = read_image(tmp_path / "b" / c.case_id / "images" / c.image_path(f).name)
            np.testing.assert_array_equal(img, other)           # same seed, same bytes
    test = [c for c in ds.cases if c.case_id in a["test_cases"]]
    assert test[0].meta["endoscope"] is None                      # held-out hue stays plain


def test_share_zero_is_the_plain_dataset(tmp_path):
    over = ["cases=2", "frames=2", "test_cases=1", "camera.width=64", "camera.height=48", "seed=5"]
    synthesize(compose("synth", f"out={tmp_path / 'a'}", *over))
    ds = load_dataset(tmp_path / "a")
    assert all(c.meta["endoscope"] is None and c.meta["align"] is None for c in ds.cases)
    assert "align" not in ds.meta
