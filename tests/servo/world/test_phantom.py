"""Phantom geometry: the paper's paths and the closest-point query."""

import numpy as np
import pytest

from servo.world.phantom import RADIUS_MM, paper_phantom, random_phantom


def _x_at_z(ph, z):
    pts = ph.points
    i = int(np.argmin(np.abs(pts[:, 2] - z)))
    return pts[i, 0], pts[i, 1]


@pytest.mark.parametrize("name, x130", [("A", 0.0), ("B", -16.7), ("C", 16.7), ("D", -12.7)])
def test_paper_paths_lateral_offsets(name, x130):
    ph = paper_phantom(name)
    assert ph.radius_mm == RADIUS_MM == 7.5
    x, y = _x_at_z(ph, 130.0)
    assert x == pytest.approx(x130, abs=0.3)
    assert y == pytest.approx(0.0, abs=1e-9)
    x0, _ = _x_at_z(ph, 0.0)
    assert x0 == pytest.approx(0.0, abs=1e-9)  # the opening is on the stage axis


def test_c_mirrors_b_and_tangents_are_unit():
    b, c = paper_phantom("B"), paper_phantom("C")
    np.testing.assert_allclose(b.points[:, 0], -c.points[:, 0], atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(b.tangents, axis=1), 1.0, atol=1e-9)


def test_closest_returns_arc_length_and_distance():
    ph = paper_phantom("A")
    s, d = ph.closest(np.array([3.0, 4.0, 50.0]))
    assert d == pytest.approx(5.0, abs=1e-6)
    assert s == pytest.approx(50.0 + ph.s_opening, abs=1e-6)
    pts = ph.centerline_points(20)
    assert pts.shape == (20, 3)
    assert pts[0, 2] == pytest.approx(0.0, abs=0.3) and pts[-1, 2] == pytest.approx(130.0, abs=0.3)


def test_random_phantom_is_seeded_and_smooth():
    a, b, c = random_phantom(3), random_phantom(3), random_phantom(4)
    np.testing.assert_array_equal(a.points, b.points)
    np.testing.assert_array_equal(a.appearance.texture, b.appearance.texture)
    assert not np.allclose(a.points, c.points)
    turn = np.arccos(np.clip(np.sum(a.tangents[1:] * a.tangents[:-1], 1), -1, 1)) / a.ds
    assert turn.max() < 1 / 100.0  # curvature radius >= 100 mm


def test_unknown_path_is_a_clear_error():
    with pytest.raises(ValueError, match="A', 'B'"):
        paper_phantom("E")


def test_nearest_index_is_the_nearest_centreline_sample():
    """The per-point search windows find a sample as near as a brute-force search does (the
    first of equally near ones), for points in the tube, at the wall, in front of the face, far."""

    rng = np.random.default_rng(2)
    for ph in (paper_phantom("D"), paper_phantom("B"), random_phantom(3)):
        for spread in (0.5, 4.0, 9.0, 40.0):
            c = ph.points[rng.integers(0, 600, 60)]
            pts = c + rng.normal(0.0, spread, c.shape)
            pts[:10, 2] -= rng.uniform(0.0, 120.0, 10)            # some in front of the face
            d2 = np.sum((pts[:, None, :] - ph.points[None]) ** 2, axis=2)
            brute = np.argmin(d2, axis=1)
            got = ph.nearest_index(pts)
            # the same sample, or (the old common window only) one exactly as near
            assert np.all(d2[np.arange(len(pts)), got] == d2[np.arange(len(pts)), brute])
