"""Potential well, damped pseudo-inverse, limits, insertion gate and the controller options."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from servo.control.law import (
    ControlConfig,
    Controller,
    damped_pinv,
    potential_well_velocity,
    scale_to_limits,
    scaled_px,
)

J = np.array([[120.0, 10.0], [-15.0, 100.0]])


def test_well_proportional_inside():
    r = np.array([[3.0, -4.0], [10.0, 0.0], [0.0, 0.0]])
    assert potential_well_velocity(r, 25.0, 2.0) == pytest.approx(-2.0 * r)


def test_well_bounded_outside():
    r = np.array([[300.0, 400.0], [-1e6, 5.0]])
    v = potential_well_velocity(r, 25.0, 1.5)
    assert np.linalg.norm(v, axis=1) == pytest.approx([1.5 * 25.0] * 2)
    assert np.allclose(v / np.linalg.norm(v, axis=1, keepdims=True),
                       -r / np.linalg.norm(r, axis=1, keepdims=True))


def test_well_continuous_at_delta():
    d = 25.0
    for angle in np.linspace(0, 2 * np.pi, 7):
        u = np.array([np.cos(angle), np.sin(angle)])
        inside = potential_well_velocity((d - 1e-9) * u, d)
        outside = potential_well_velocity((d + 1e-9) * u, d)
        assert np.linalg.norm(inside - outside) < 1e-6


def test_well_anisotropic_and_errors():
    v = potential_well_velocity(np.array([2.0, 2.0]), 25.0, (1.0, 0.5))
    assert v == pytest.approx([-2.0, -1.0])
    with pytest.raises(ValueError, match="delta"):
        potential_well_velocity(np.array([1.0, 1.0]), 0.0)
    with pytest.raises(ValueError, match="last axis"):
        potential_well_velocity(np.array([1.0, 1.0, 1.0]), 1.0)


def test_damped_pinv_exact_when_well_conditioned_and_bounded_near_singular():
    assert damped_pinv(J, sigma_min=5.0) == pytest.approx(np.linalg.inv(J))
    Js = np.array([[100.0, 100.0], [100.0, 100.0 + 1e-9]])
    P = damped_pinv(Js, sigma_min=5.0, damping=5.0)
    assert np.all(np.isfinite(P)) and np.abs(P).max() < 1.0


def test_scale_to_limits_preserves_direction():
    q = scale_to_limits(np.array([2.0, -0.5, 0.0]), (0.5, 0.5, 5.0))
    assert q == pytest.approx([0.5, -0.125, 0.0])
    assert scale_to_limits(np.array([0.1, 0.1, 1.0]), (0.5, 0.5, 5.0)) == pytest.approx([0.1, 0.1, 1.0])
    assert scale_to_limits(np.array([np.nan, 1.0, 0.0]), (1, 1, 1)) == pytest.approx([0, 0, 0])


def test_thresholds_scale_with_width():
    assert scaled_px(25.0, 640) == 25.0 and scaled_px(25.0, 320) == 12.5
    c = Controller(ControlConfig(), J, (320, 240), 0.1)
    assert c.delta == 12.5 and c.delta_c == pytest.approx(7.5)
    assert c.center == pytest.approx([159.5, 119.5])


def test_insertion_gate():
    c = Controller(ControlConfig(), J, (640, 480), 0.1)
    assert c.insertion_allowed(14.9, fresh=True, confident=True)
    assert not c.insertion_allowed(15.1, fresh=True, confident=True)
    assert not c.insertion_allowed(1.0, fresh=False, confident=True)
    assert not c.insertion_allowed(1.0, fresh=True, confident=False)
    assert not c.insertion_allowed(float("nan"), fresh=True, confident=True)
    q = c.insertion_rates(np.array([1.0, 1.0]))
    assert q[:2] == pytest.approx([0.0, 0.0]) and q[2] == pytest.approx(ControlConfig().qdot_step)


def test_bending_moves_feature_towards_center():
    c = Controller(ControlConfig(), J, (640, 480), 0.1)
    r = np.array([100.0, -50.0])
    qdot, v = c.bending_rates(r)
    assert qdot[2] == 0.0
    assert float((J @ qdot[:2]) @ r) < 0  # the feature moves against the error


def test_smoothing_and_continuity_start_from_zero():
    r = np.array([200.0, 0.0])
    for kw in ({"smoothing_tau_s": 0.5}, {"continuity_tau_s": 0.5}):
        c = Controller(ControlConfig(**kw), J, (640, 480), 0.1)
        first = np.linalg.norm(c.feature_velocity(r))
        for _ in range(40):
            last = np.linalg.norm(c.feature_velocity(r))
        assert first < 0.3 * last and last == pytest.approx(25.0, rel=0.02)


@settings(max_examples=150, deadline=None)
@given(st.lists(st.one_of(st.none(), st.tuples(st.floats(-1e7, 1e7), st.floats(-1e7, 1e7))),
                min_size=1, max_size=30),
       st.sampled_from([{}, {"smoothing_tau_s": 0.3}, {"continuity_tau_s": 0.3},
                        {"gain_xy": (2.0, 0.5)}, {"blend": True}]))
def test_any_detection_sequence_gives_finite_limited_commands(centers, opts):
    cfg = ControlConfig(**opts)
    c = Controller(cfg, J, (640, 480), 0.1)
    for p in centers:
        if p is None:
            c.restart()
            continue
        r = c.error(p)
        rho = float(np.linalg.norm(r))
        q = c.insertion_rates(r) if c.insertion_allowed(rho, True, True) else c.bending_rates(r)[0]
        assert np.all(np.isfinite(q))
        assert np.all(np.abs(q) <= np.asarray(cfg.qdot_max) * (1 + 1e-9))
