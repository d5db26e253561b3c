"""The video-endoscope look (servo/world/endoscope.py): seeded, in range, FOV border dark and
never lumen, ranges from configs/endoscope/default.yaml checked."""

import numpy as np
import pytest
from omegaconf import OmegaConf

from deploy.fov.detect import FovRule
from deploy.fov.shapes import scope_border
from deploy.plumbing.config import CONFIG_DIR
from servo.world.endoscope import (
    BORDER_LEVEL_MAX,
    check_ranges,
    draw_look,
    look_appearance,
    look_from_dict,
)
from servo.world.phantom import paper_phantom
from servo.world.render import Renderer


@pytest.fixture(scope="module")
def ranges():
    return OmegaConf.to_container(OmegaConf.load(CONFIG_DIR / "endoscope" / "default.yaml"))["look"]


def _renderer(look, seed=3, w=96, h=72):
    ph = paper_phantom("B", seed=seed, **look_appearance(look))
    border = look.border
    return Renderer(ph, w, h, fov_deg=look.fov_deg, mask_depth_mm=look.mask_depth_mm,
                    border=border, border_radius=look.border_radius, artefacts=False, look=look)


def _look(ranges, seed, **over):
    lk = draw_look(ranges, seed)
    for k, v in over.items():
        setattr(lk, k, v)
    return lk


def test_draws_are_seeded_and_within_the_ranges(ranges):
    a, b = draw_look(ranges, 7), draw_look(ranges, 7)
    assert a == b and draw_look(ranges, 8) != a
    for seed in range(20):
        lk = draw_look(ranges, seed)
        for k in ("saturation", "value", "falloff", "dark_at_mask", "exposure", "gamma",
                  "mask_depth_mm", "fov_deg"):
            lo, hi = ranges[k]
            assert lo <= getattr(lk, k) <= hi, k
        assert all(ranges["white_balance"][0] <= g <= ranges["white_balance"][1]
                   for g in lk.white_balance)
        assert lk.border in ("none", "circle", "octagon")
        assert 0 <= lk.border_level <= BORDER_LEVEL_MAX < FovRule().black_max
    assert look_from_dict(a.as_dict()) == a


def test_bad_ranges_name_the_key(ranges):
    bad = dict(ranges, falloff=[2.5, 1.5])
    with pytest.raises(ValueError, match="falloff"):
        check_ranges(bad)
    with pytest.raises(ValueError, match="unknown keys"):
        check_ranges(dict(ranges, sparkle=[0, 1]))
    with pytest.raises(ValueError, match="border_level"):
        check_ranges(dict(ranges, border_level=[0, 40]))


def test_render_is_deterministic_in_range_and_the_border_is_dark_and_never_lumen(ranges):
    lk = _look(ranges, 5, border="octagon", border_radius=0.8, jpeg_prob=1.0, blood=0.4)
    rd = _renderer(lk)
    p, r = np.array([0.0, 0.0, 30.0]), np.eye(3)
    a, b = rd.render(p, r, seed=11, t=2), rd.render(p, r, seed=11, t=2)
    np.testing.assert_array_equal(a.image_rgb, b.image_rgb)
    np.testing.assert_array_equal(a.mask, b.mask)
    c = rd.render(p, r, seed=11, t=3)
    assert not np.array_equal(a.image_rgb, c.image_rgb)       # per-frame sensor effects
    assert a.image_rgb.dtype == np.uint8 and a.image_rgb.shape == (72, 96, 3)
    assert set(np.unique(a.mask)) <= {0, 1} and a.mask.sum() > 0
    outside = scope_border((72, 96), "octagon", 0.8)
    assert outside.any()
    assert a.mask[outside].max() == 0                         # labels: zero outside the FOV
    assert int(a.image_rgb[outside].max()) <= BORDER_LEVEL_MAX  # the FOV rule's black
    inside = ~outside
    assert a.image_rgb[inside].mean() > 3 * max(1.0, a.image_rgb[outside].mean())


def test_lumen_is_darker_than_the_wall_but_not_black(ranges):
    lk = _look(ranges, 2, border="none", realism=False, blood=0.0, haze=0.01, defocus_prob=0.0,
               motion_blur_prob=0.0, jpeg_prob=0.0)
    rd = _renderer(lk)
    out = rd.render(np.array([0.0, 0.0, 30.0]), np.eye(3), seed=1, t=0)
    grey = out.image_rgb.mean(axis=2)
    lumen, wall = grey[out.mask > 0].mean(), grey[out.mask == 0].mean()
    assert lumen < 0.7 * wall
    assert lumen > 1.0      # the haze veil: dark tissue colour, not radiance 0


def test_plain_renderer_is_unchanged_by_the_look_option():
    ph = paper_phantom("A", hue=0.0, seed=0)
    a = Renderer(ph, 64, 48).render(np.array([0.0, 0.0, 30.0]), np.eye(3), seed=1, t=0)
    b = Renderer(ph, 64, 48, look=None).render(np.array([0.0, 0.0, 30.0]), np.eye(3), seed=1, t=0)
    np.testing.assert_array_equal(a.image_rgb, b.image_rgb)


def test_the_fov_rule_finds_the_looks_border(ranges):
    """deploy.fov's detector on a look frame: the detected FOV holds the label (no lumen pixel
    outside it) and covers most of the drawn field of view."""
    from deploy.fov.detect import fov_of_frame

    lk = _look(ranges, 9, border="octagon", border_radius=0.85, jpeg_prob=1.0)
    rd = _renderer(lk, w=160, h=120)
    out = rd.render(np.array([0.0, 0.0, 30.0]), np.eye(3), seed=4, t=0)
    fov = fov_of_frame(np.ascontiguousarray(out.image_rgb[..., ::-1])) > 0
    inside = ~scope_border((120, 160), "octagon", 0.85)
    assert out.mask[~fov].sum() <= 0.02 * out.mask.sum()
    assert (fov & inside).sum() >= 0.9 * inside.sum()
    assert (fov & ~inside).sum() <= 0.05 * (~inside).sum()
