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


def _insertion_speeds(params=None, cmd_mm_s=2.0, n=40, dt=0.025):
    rob = Robot(params, seed=0)
    out = []
    for _ in range(n):
        rob.step(np.array([0.0, 0.0, cmd_mm_s]), dt)
        out.append(float(rob.qdot[2]))
    return np.array(out), rob


def test_insertion_speed_does_not_step_within_one_sample():
    """The stage has dynamics (docs/world.md): a 0 -> 2 mm/s command does not show as 2 mm/s one
    25 ms tracker sample later (the stage of before, with feed-forward and no drive model, did)."""
    v, rob = _insertion_speeds()
    assert v[0] < 0.5 * 2.0                      # well short of the step after one sample
    assert np.all(np.abs(np.diff(v)) / 0.025 <= rob.params.stage_max_accel_mm_s2 + 1e-9)
    assert v[-1] == pytest.approx(2.0, abs=0.01)  # and it gets there (the P loop, no offset)
    assert np.max(v) < 1.1 * 2.0                 # with little overshoot


def test_stage_jerk_does_not_grow_with_the_sample_rate():
    """A second-order drive: the start's jerk energy is the same sampled at 40 Hz or 200 Hz."""
    def jerk_energy(dt):
        v, _ = _insertion_speeds(n=int(round(1.0 / dt)), dt=dt)
        v = np.concatenate([[0.0, 0.0], v])
        return float(np.sum((np.diff(v, 2) / dt**2) ** 2) * dt)

    e40, e200 = jerk_energy(0.025), jerk_energy(0.005)
    assert e200 < 2.0 * e40                       # a velocity step would give 5x


def test_stage_params_out_of_range_are_refused():
    for key, bad in (("stage_kp", -1.0), ("stage_max_accel_mm_s2", 0.0),
                     ("stage_bandwidth_hz", 0.0), ("stage_damping", -0.5),
                     ("stage_feedforward", 1.5), ("stage_bandwidth_hz", 500.0)):
        with pytest.raises(ValueError, match=key):
            RobotParams.from_dict({key: bad})
