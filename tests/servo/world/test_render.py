"""Renderer geometry, conventions and determinism."""

import math

import numpy as np
import pytest

from servo.world.phantom import paper_phantom
from servo.world.render import Renderer
from servo.world.robot import cc_tip


@pytest.fixture(scope="module")
def straight():
    ph = paper_phantom("A", hue=0.0, seed=0)
    return ph, Renderer(ph, 160, 120)


def _yaw(rad):
    c, s = math.cos(rad), math.sin(rad)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def test_centerline_camera_sees_center_and_round_mask(straight):
    ph, rd = straight
    out = rd.render(np.array([0.0, 0.0, 40.0]), np.eye(3))
    assert out.image_rgb.shape == (120, 160, 3) and out.image_rgb.dtype == np.uint8
    assert out.mask.dtype == np.uint8 and set(np.unique(out.mask)) <= {0, 1}
    assert out.depth.dtype == np.float32
    cx, cy = out.center_px
    assert abs(cx - (160 - 1) / 2) <= 1.0 and abs(cy - (120 - 1) / 2) <= 1.0
    ys, xs = np.nonzero(out.mask)
    w, h = xs.max() - xs.min() + 1, ys.max() - ys.min() + 1
    assert out.mask.sum() > 50
    assert abs(w - h) <= 2
    assert out.mask.sum() / (math.pi * w * h / 4) == pytest.approx(1.0, abs=0.08)
    # expected disc radius: the ray reaching the wall at mask_depth_mm
    r_px = rd.focal_px * math.tan(math.asin(ph.radius_mm / rd.mask_depth_mm))
    assert w / 2 == pytest.approx(r_px, rel=0.15)


def test_mask_is_the_depth_threshold(straight):
    _, rd = straight
    out = rd.render(np.array([1.0, -0.5, 20.0]), _yaw(0.2))
    np.testing.assert_array_equal(out.mask, (out.depth > rd.mask_depth_mm).astype(np.uint8))
    assert out.depth.min() > 0


def test_tilting_left_moves_the_lumen_right(straight):
    # convention: image x to the right = world +x; tilting left = view direction towards -x
    _, rd = straight
    p = np.array([0.0, 0.0, 40.0])
    left = rd.render(p, _yaw(-0.25)).center_px
    right = rd.render(p, _yaw(0.25)).center_px
    assert left[0] > (160 - 1) / 2 + 10
    assert right[0] < (160 - 1) / 2 - 10
    _, down = cc_tip(0.0, 0.25, 1.0)  # looking down moves the lumen up
    assert rd.render(p, down).center_px[1] < (120 - 1) / 2 - 10


def test_wall_hit_depth_is_analytic(straight):
    ph, rd = straight
    depth = rd.render(np.zeros(3) + [0, 0, 40.0], np.eye(3)).depth
    # the ray through the right image edge hits the wall at 7.5 / sin(angle)
    col = 159
    u = (col - (160 - 1) / 2) / rd.focal_px
    v = 0.5 / rd.focal_px
    ang = math.atan(math.hypot(u, v))
    assert depth[60, col] == pytest.approx(ph.radius_mm / math.sin(ang), rel=0.03)


def test_same_seed_same_image_and_noise_varies_with_frame(straight):
    _, rd = straight
    p, r = np.array([0.5, 0.2, 30.0]), _yaw(0.1)
    a, b = rd.render(p, r, seed=3, t=7), rd.render(p, r, seed=3, t=7)
    np.testing.assert_array_equal(a.image_rgb, b.image_rgb)
    c = rd.render(p, r, seed=3, t=8)
    assert not np.array_equal(a.image_rgb, c.image_rgb)
    np.testing.assert_array_equal(a.mask, c.mask)


def test_curved_phantom_lumen_is_towards_the_curve():
    ph = paper_phantom("B", seed=1)  # curves left (-x): the lumen appears left of centre
    rd = Renderer(ph, 160, 120)
    out = rd.render(np.array([0.0, 0.0, 60.0]), np.eye(3))
    assert out.center_px is not None and out.center_px[0] < (160 - 1) / 2 - 3


def test_bad_pose_is_a_clear_error(straight):
    _, rd = straight
    with pytest.raises(ValueError, match="R \\(3,3\\)"):
        rd.render(np.zeros(3), np.eye(2))


@pytest.mark.parametrize("maker", [lambda: paper_phantom("D", seed=2),
                                   lambda: __import__("servo.world.phantom", fromlist=["x"])
                                   .random_phantom(5)])
def test_hits_lie_on_the_wall_of_curved_tubes(maker):
    """Against a brute-force reference: the renderer's hit points are on the wall (distance to the
    densely sampled centreline = radius) and no wall lies before them along the ray."""
    from scipy.spatial import cKDTree

    ph = maker()
    rd = Renderer(ph, 40, 30)
    s, _ = ph.closest(np.array([0.0, 0.0, 70.0]))
    c, f = ph.frame_at(s)
    tilt = _yaw(0.3) @ np.array([[1, 0, 0], [0, math.cos(0.2), -math.sin(0.2)],
                                 [0, math.sin(0.2), math.cos(0.2)]])
    r = np.stack([f[:, 0], np.cross(f[:, 2], f[:, 0]), f[:, 2]], 1) @ tilt
    p = c + 1.5 * f[:, 0]
    depth = rd.trace(p, r)[0].ravel()
    dirs = np.stack([rd._dx, rd._dy, rd._dz], 1) @ r.T
    tree = cKDTree(ph.points)
    hit = depth < rd.far_mm
    assert hit.mean() > 0.8
    on_wall = tree.query(p + depth[hit, None] * dirs[hit])[0]
    assert np.abs(on_wall - ph.radius_mm).max() < 0.12
    ts = np.linspace(0.0, 1.0, 200)[None, :, None] * (depth[hit, None, None] - 0.3)
    before = tree.query(p + ts * dirs[hit][:, None, :])[0]
    assert before.max() < ph.radius_mm + 0.1


def test_camera_pushed_into_the_wall_or_past_the_end_renders(straight):
    ph, rd = straight
    for p in ([9.0, 0.0, 20.0], [0.0, 0.0, ph.points[-1, 2] + 20.0], [0.0, 0.0, -40.0]):
        out = rd.render(np.array(p), _yaw(0.4))
        assert np.all(np.isfinite(out.depth)) and out.depth.min() > 0
        assert out.image_rgb.shape == (120, 160, 3)
