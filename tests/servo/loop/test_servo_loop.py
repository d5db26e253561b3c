"""The loop on the linear toy rig: calibration, centring, the insertion gate, lost lumen, faults."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from deploy.detector import Detection
from servo.control.jacobian import CalibrationConfig, OnlineJacobian
from servo.control.law import ControlConfig
from servo.loop.detection import OracleDetector
from servo.loop.servo_loop import ServoLoop
from servo.loop.telemetry import read_telemetry
from servo.loop.types import LoopConfig, State
from tests.helpers.rigs import FaultyRig, LinearRig

J_TRUE = np.array([[120.0, 10.0], [-15.0, 100.0]])


def run(tmp_path, rig=None, detector=None, J=None, name="t.csv", control=None, calib=None, **loop):
    rig = rig or LinearRig(J_TRUE, s0=(130, 30))
    det = detector or OracleDetector(rig.ground_truth_mask)
    lp = ServoLoop(rig, det, control or ControlConfig(), LoopConfig(**loop), calib,
                   telemetry_path=tmp_path / name, J=J)
    res = lp.run()
    return res, read_telemetry(tmp_path / name), rig


@pytest.mark.parametrize("play", [0.0, 0.03])
def test_calibration_recovers_J(tmp_path, play):
    rig = LinearRig(J_TRUE, s0=(80, 60), play_rev=play)
    res, tel, _ = run(tmp_path, rig, insertion=False, max_time_s=12, on_timeout="done",
                      calib=CalibrationConfig(backlash_rev=0.04, step_rev=0.1))
    assert res.calibration["ok"], res.calibration
    J = np.asarray(res.calibration["J"])
    assert np.allclose(J, J_TRUE, rtol=0.05, atol=3.0), J
    assert res.calibration["cond"] < 3


def test_calibration_rejects_motion_below_noise(tmp_path):
    rig = LinearRig([[0.5, 0.0], [0.0, 0.5]], s0=(80, 60))
    det = OracleDetector(rig.ground_truth_mask, noise_px=2.0, seed=1)
    res, tel, _ = run(tmp_path, rig, det, max_time_s=60)
    assert res.state == State.ABORT and "below the detector noise" in res.reason
    assert tel["state"][-1] == "ABORT"


@pytest.mark.parametrize("s0", [(2, 2), (158, 5), (20, 110), (150, 100), (80, 100)])
def test_loop_centers_from_any_start(tmp_path, s0):
    rig = LinearRig(J_TRUE, s0=s0)
    res, tel, _ = run(tmp_path, rig, J=J_TRUE, insertion=False, max_time_s=30, on_timeout="done")
    assert res.state == State.DONE
    rho = np.asarray(tel["rho"])
    assert np.nanmean(rho[-10:]) < 2.0
    q = np.stack([tel["qdot1"], tel["qdot2"], tel["qdot3"]], axis=1)
    assert np.all(np.abs(q) <= np.array([0.5, 0.5, 5.0]) + 1e-9)


def test_insertion_gate_and_goal(tmp_path):
    rig = LinearRig(J_TRUE, s0=(140, 20), drift_px_per_mm=(0.4, -0.3), goal_mm=25)
    res, tel, _ = run(tmp_path, rig, max_time_s=120)
    assert res.state == State.DONE and res.reason == "goal reached"
    states = np.asarray(tel["state"])
    rho = np.asarray(tel["rho"], dtype=float)
    qd = np.stack([tel["qdot1"], tel["qdot2"], tel["qdot3"]], axis=1).astype(float)
    adv = states == "ADVANCE"
    assert adv.sum() > 10 and (states == "CENTER").sum() > 10
    delta_c = 0.6 * 25 * 160 / 640
    assert np.all(rho[adv] < delta_c)                 # advance only inside delta_c
    assert np.all(qd[qd[:, 2] != 0][:, :2] == 0)      # never bend while inserting
    assert np.all(qd[~adv, 2] <= 0)                   # insertion only in ADVANCE


def test_lost_lumen_wait_then_abort(tmp_path):
    rig = LinearRig(J_TRUE, s0=(80, 60))
    inner = OracleDetector(rig.ground_truth_mask)

    class Blind:
        def update(self, frame):
            d = inner.update(frame)
            if rig.clock.now() > 3.0:
                return Detection(False, None, None, None, 0.0, 0.0)
            return d

    res, tel, _ = run(tmp_path, rig, Blind(), J=J_TRUE, lost_timeout_s=2.0)
    assert res.state == State.ABORT and "lumen lost" in res.reason
    states = np.asarray(tel["state"])
    lost = states == "LOST"
    assert lost.any()
    q3 = np.asarray(tel["qdot3"], dtype=float)
    t = np.asarray(tel["t"], dtype=float)
    assert np.all(q3[t > 3.05] <= 0) and np.all(np.asarray(tel["qdot1"], dtype=float)[lost] == 0)


def test_full_frame_mask_is_a_miss_never_an_advance(tmp_path):
    """A network that marks the whole frame as lumen (wall close up) must not make the loop
    insert: the centroid of a full-frame mask is the image centre, i.e. zero error."""
    rig = LinearRig(J_TRUE, s0=(80, 60), goal_mm=1e9)
    inner = OracleDetector(rig.ground_truth_mask)

    class FullFrame:
        def update(self, frame):
            d = inner.update(frame)
            if rig.clock.now() > 3.0:
                h, w = frame.shape[:2]
                c = ((w - 1) / 2.0, (h - 1) / 2.0)
                return Detection(True, c, c, np.ones((h, w), np.uint8), 1.0, 0.0)
            return d

    res, tel, _ = run(tmp_path, rig, FullFrame(), J=J_TRUE, lost_timeout_s=2.0, max_time_s=30)
    assert res.state == State.ABORT and "lumen lost" in res.reason
    t = np.asarray(tel["t"], dtype=float)
    q3 = np.asarray(tel["qdot3"], dtype=float)
    assert np.all(q3[t > 3.05] <= 0)
    assert "LOST" in set(np.asarray(tel["state"])[t > 3.05].tolist())


def test_lost_lumen_retract_until_found(tmp_path):
    rig = LinearRig(J_TRUE, s0=(80, 60), goal_mm=1e9)
    inner = OracleDetector(rig.ground_truth_mask)

    class Gap:  # blind between 3 s and 5 s
        def update(self, frame):
            d = inner.update(frame)
            return Detection(False, None, None, None, 0.0, 0.0) if 3.0 < rig.clock.now() < 5.0 else d

    res, tel, _ = run(tmp_path, rig, Gap(), J=J_TRUE, lost_policy="retract", retract_speed=1.0,
                      max_time_s=8, on_timeout="done")
    states = np.asarray(tel["state"])
    q3 = np.asarray(tel["qdot3"], dtype=float)
    assert np.any(q3[states == "LOST"] < 0)
    i_lost = np.nonzero(states == "LOST")[0]
    assert "CENTER" in states[i_lost[-1]:] or "ADVANCE" in states[i_lost[-1]:]
    assert res.state == State.DONE


def test_online_broyden_converges_to_true_J():
    oj = OnlineJacobian(J_TRUE * np.array([[0.6, 1.0], [1.0, 1.5]]), alpha=0.5)
    rng = np.random.default_rng(0)
    for _ in range(200):
        dq = rng.normal(0, 0.05, 2)
        oj.update(dq, J_TRUE @ dq)
    assert np.allclose(oj.J, J_TRUE, rtol=0.02, atol=1.0)
    rls = OnlineJacobian(np.eye(2) * 50, method="rls")
    for _ in range(100):
        dq = rng.normal(0, 0.05, 2)
        rls.update(dq, J_TRUE @ dq)
    assert np.allclose(rls.J, J_TRUE, rtol=0.02, atol=1.0)
    assert not oj.update(np.array([1e-4, 0.0]), np.array([5.0, 0.0]))  # too little excitation


def test_loop_with_online_update_still_reaches_goal(tmp_path):
    rig = LinearRig(J_TRUE, s0=(140, 20), drift_px_per_mm=(0.4, -0.3), goal_mm=20)
    res, _, _ = run(tmp_path, rig, J=J_TRUE * 0.7, max_time_s=120,
                    jacobian_update={"enabled": True, "method": "broyden", "alpha": 0.3})
    assert res.state == State.DONE and res.jacobian_updates > 0


class Scripted:
    """A detector replaying a script of centres (None = nothing found)."""

    def __init__(self, centers):
        self.centers, self.i = list(centers), 0

    def update(self, frame):
        c = self.centers[min(self.i, len(self.centers) - 1)]
        self.i += 1
        if c is None:
            return Detection(False, None, None, None, 0.0, 0.0)
        return Detection(True, c, c, None, 0.05, 0.0)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.one_of(st.none(), st.tuples(st.floats(-1e6, 1e6), st.floats(-1e6, 1e6)),
                          st.sampled_from([(0.0, 0.0), (159.0, 119.0), (79.5, 59.5)])),
                min_size=1, max_size=40))
def test_loop_commands_finite_and_limited_for_any_detections(tmp_path_factory, centers):
    tmp = tmp_path_factory.mktemp("prop")
    rig = LinearRig(J_TRUE)
    sent = []
    orig = rig.command
    rig.command = lambda q: (sent.append(np.asarray(q, dtype=float)), orig(q))
    res, tel, _ = run(tmp, rig, Scripted(centers), J=J_TRUE, max_time_s=len(centers) * 0.1,
                      lost_timeout_s=1.0)
    assert res.state in (State.DONE, State.ABORT) and res.reason
    for q in sent:
        assert np.all(np.isfinite(q)) and np.all(np.abs(q) <= np.array([0.5, 0.5, 5.0]) + 1e-9)
    assert tel["state"][-1] == res.state.value


# ---- fault injection -------------------------------------------------------------------------
def _stopped_after_end(rig):
    return np.all(rig.qdot == 0)


def _watchdog_timing(res, tel):
    assert tel["event"][-1].startswith("end: stale camera frame")
    assert 4.0 < tel["t"][-1] < 6.0


def _telemetry_kept(res, tel):
    assert len(tel["t"]) == res.steps and tel["state"][-1] == "ABORT"
    assert tel["t"][-2] >= 1.9


# (fault, FaultyRig arguments, start s0, J given (else calibrate), the reason names,
#  motors checked stopped, further checks of (result, telemetry))
LOOP_FAULTS = [
    ("frames stop arriving (watchdog)", {"drop_prob": 0.2, "drop_after_s": 4.0}, (120, 40), True,
     "stale camera frame", True, _watchdog_timing),
    ("stalled motor", {"stall_motor": 0}, (150, 20), True, "joint 1 stalled", True, None),
    ("stalled motor during calibration", {"stall_motor": 1}, (80, 60), False, "stalled", False,
     None),
    ("link closes", {"fail_after_s": 2.0}, (150, 20), True, "rig fault: serial link closed", True,
     _telemetry_kept),
]


@pytest.mark.parametrize("faults, s0, given_J, fragment, stopped, check",
                         [f[1:] for f in LOOP_FAULTS], ids=[f[0] for f in LOOP_FAULTS])
def test_rig_fault_aborts(tmp_path, faults, s0, given_J, fragment, stopped, check):
    rig = FaultyRig(LinearRig(J_TRUE, s0=s0), **faults)
    res, tel, _ = run(tmp_path, rig, OracleDetector(rig.ground_truth_mask),
                      J=J_TRUE if given_J else None)
    assert res.state == State.ABORT and fragment in res.reason
    if stopped:
        assert _stopped_after_end(rig.rig)
    if check is not None:
        check(res, tel)


@pytest.mark.parametrize("exc", [KeyboardInterrupt, ZeroDivisionError])
def test_interrupt_and_exception_stop_motors_first(tmp_path, exc):
    rig = LinearRig(J_TRUE, s0=(150, 20))
    inner = OracleDetector(rig.ground_truth_mask)

    class Boom:
        def update(self, frame):
            if rig.clock.now() > 1.0:
                raise exc("boom")
            return inner.update(frame)

    res, tel, _ = run(tmp_path, rig, Boom(), J=J_TRUE)
    assert res.state == State.ABORT and np.all(rig.qdot == 0)
    assert ("Ctrl-C" in res.reason) if exc is KeyboardInterrupt else ("ZeroDivisionError" in res.reason)
    assert tel["state"][-1] == "ABORT"
