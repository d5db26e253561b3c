"""Constant-curvature kinematics and actuator limits of the simulated robot."""

import math

import numpy as np
import pytest
import yaml

from deploy.plumbing.config import CONFIG_DIR
from servo.world.robot import Robot, RobotParams, cc_tip


def test_cc_tip_matches_closed_form():
    L = 70.0
    for tx, ty in [(0.3, 0.0), (0.0, -0.8), (0.5, 0.4), (-1.2, 0.7)]:
        th, phi = math.hypot(tx, ty), math.atan2(ty, tx)
        expected = (L / th) * np.array([math.cos(phi) * (1 - math.cos(th)),
                                        math.sin(phi) * (1 - math.cos(th)), math.sin(th)])
        p, r = cc_tip(tx, ty, L)
        np.testing.assert_allclose(p, expected, atol=1e-9)
        np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
        # the tip looks along the tangent of the arc: bending angle theta from the base axis
        assert math.acos(np.clip(r[2, 2], -1, 1)) == pytest.approx(th, abs=1e-9)
        np.testing.assert_allclose(r[:2, 2] / math.sin(th), [math.cos(phi), math.sin(phi)],
                                   atol=1e-9)


def test_straight_limit_is_finite_and_continuous():
    p0, r0 = cc_tip(0.0, 0.0, 70.0)
    np.testing.assert_allclose(p0, [0.0, 0.0, 70.0])
    np.testing.assert_allclose(r0, np.eye(3))
    for eps in (1e-12, 1e-7, 1e-5, 2e-4):
        p, _ = cc_tip(eps, 0.0, 70.0)
        assert np.all(np.isfinite(p))
        np.testing.assert_allclose(p, [70.0 * eps / 2, 0.0, 70.0 * (1 - eps ** 2 / 6)],
                                   atol=1e-9)


def test_params_from_config_file():  # unknown keys: tests/test_unknown_keys.py
    d = yaml.safe_load((CONFIG_DIR / "robot" / "default.yaml").read_text())
    p = RobotParams.from_dict(d)
    assert p.segment_length_mm == 70.0 and p.max_speed_rev_s == 0.5


def test_motor_never_exceeds_30_rpm_and_stage_stays_in_stroke():
    rob = Robot(RobotParams(), seed=1)
    rng = np.random.default_rng(0)
    for _ in range(200):
        cmd = rng.uniform(-5, 5, 3) * np.array([1.0, 1.0, 50.0])
        rob.step(cmd, 0.05)
        assert np.all(np.abs(rob.qdot[:2]) <= 0.5 + 1e-12)  # 30 RPM
        assert rob.params.stage_min_mm <= rob.q[2] <= 200.0  # -30: tip in front of the opening
    rob.reset()
    for _ in range(300):
        rob.step(np.array([0.5, -0.5, 10.0]), 0.1)
    assert rob.q[2] == pytest.approx(200.0)
    lim = rob.params.q_limits
    assert rob.q[0] == pytest.approx(lim[0, 1]) and rob.q[1] == pytest.approx(lim[1, 0])
    assert rob.limit_flags.tolist() == [True, True, True]
    assert abs(rob.bending_angles()[0]) <= rob.params.max_bend_rad + 1e-9


def test_velocity_tracking_and_backlash():
    rob = Robot(RobotParams(velocity_noise=0.0, kp=5.0, ki=0.0, motor_tau_s=0.002), seed=0)
    for _ in range(10):
        rob.step(np.array([0.2, 0.0, 5.0]), 0.1)
        assert np.all(np.abs(rob.q[:2] - rob.cable) <= rob.params.backlash_rev / 2 + 1e-12)
    assert rob.q[0] == pytest.approx(0.2, abs=0.02)
    assert rob.q[2] == pytest.approx(5.0, abs=0.5)
    # reversing: the cable lags the motor by the backlash
    assert rob.q[0] - rob.cable[0] == pytest.approx(rob.params.backlash_rev / 2, abs=1e-6)
    rob.step(np.zeros(3), 1.0)
    tx_before, q_before = rob.bending_angles()[0], rob.q[0]
    rob.step(np.array([-0.02, 0.0, 0.0]), 0.1)   # 0.002 rev back: inside the play
    rob.step(np.zeros(3), 1.0)
    assert rob.q[0] < q_before - 0.0015
    assert rob.bending_angles()[0] == tx_before
    rob.step(np.array([-0.05, 0.0, 0.0]), 0.5)
    lag = rob.q[0] - rob.cable[0]
    assert lag == pytest.approx(-rob.params.backlash_rev / 2, abs=1e-6)
    assert rob.bending_angles()[0] <= tx_before


def test_same_seed_same_motion():
    a, b = Robot(seed=5), Robot(seed=5)
    for k in range(20):
        cmd = np.array([0.3 * math.sin(k), 0.2, 3.0])
        a.step(cmd, 0.1)
        b.step(cmd, 0.1)
    np.testing.assert_array_equal(a.q, b.q)
    p, r = a.tip_pose()
    assert p.shape == (3,) and r.shape == (3, 3)


def test_bad_command_is_a_clear_error():
    with pytest.raises(ValueError, match="qdot_cmd"):
        Robot().step(np.array([0.0, np.nan, 0.0]), 0.1)
