"""The controller's settings are per second: the loop rate does not change the law (issue 29).

``trial_commands`` runs one closed-loop trial on the linear toy rig (calibration, centring,
insertion) and returns its command sequence. ``data/commands_10hz_7650687.json`` holds the
sequences the same function gave at commit 7650687, when the calibration moves' gain was per
tick (0.7 of the error per tick) and the lost-lumen rule counted ticks (3): written by
``python tests/servo/control/test_rate_independence.py OUT.json`` run on that commit's tree.
"""

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from servo.control.jacobian import CalibrationConfig
from servo.control.law import ControlConfig
from servo.loop.detection import OracleDetector
from servo.loop.servo_loop import ServoLoop
from servo.loop.telemetry import read_telemetry
from servo.loop.types import LoopConfig, State
from tests.helpers.rigs import LinearRig

J_TRUE = np.array([[120.0, 10.0], [-15.0, 100.0]])
BEFORE = Path(__file__).parent / "data" / "commands_10hz_7650687.json"

#: controller settings of the recorded trials (the defaults: paper.yaml's huber well; the paper's
#: integrated well; the online J_hat update)
CASES = {"huber": {}, "paper": {"potential": "paper"},
         "paper_online": {"potential": "paper", "jacobian_update": {"enabled": True}}}


def _loop(rig, tmp: Path, rate_hz: float, case: str, **loop) -> tuple:
    ctrl = dict(CASES[case])
    ju = ctrl.pop("jacobian_update", {})
    lp = ServoLoop(rig, OracleDetector(rig.ground_truth_mask), ControlConfig(**ctrl),
                   LoopConfig(rate_hz=rate_hz, jacobian_update=ju, **loop),
                   CalibrationConfig(backlash_rev=0.04, step_rev=0.1), telemetry_path=tmp)
    return lp.run(), read_telemetry(tmp)


def trial_commands(tmp: Path, case: str, rate_hz: float = 10.0) -> dict:
    """One calibrate -> centre -> insert trial on LinearRig: every command as sent (t s, qdot
    [rev/s, rev/s, mm/s], full float precision), the telemetry's states and the outcome."""
    rig = LinearRig(J_TRUE, s0=(140, 20), drift_px_per_mm=(0.4, -0.3), goal_mm=15)
    sent: list = []
    command = rig.command

    def record(qdot) -> None:
        sent.append([rig.clock.t, *(float(x) for x in qdot)])
        command(qdot)

    rig.command = record
    res, tel = _loop(rig, tmp, rate_hz, case, max_time_s=80)
    a = np.asarray(sent, dtype=float)
    return {"t": a[:, 0].tolist(), "qdot": a[:, 1:].tolist(),
            "state": [str(s) for s in tel["state"]], "result": res.state.value}


@pytest.mark.parametrize("case", list(CASES))
def test_default_rate_gives_the_commands_of_before(tmp_path, case):
    before = json.loads(BEFORE.read_text())[case]
    now = trial_commands(tmp_path / "t.csv", case)
    assert now["result"] == before["result"] == "DONE"
    assert now["state"] == before["state"]
    assert len(now["t"]) == len(before["t"]) > 100
    assert np.allclose(now["t"], before["t"], rtol=0, atol=1e-9)
    assert np.allclose(now["qdot"], before["qdot"], rtol=1e-9, atol=1e-12)


def _settling(tmp: Path, rate_hz: float, window: int) -> tuple[np.ndarray, np.ndarray]:
    """Centring from 50 px off with J_hat exact (huber well): times (s), true distance (px)."""
    rig = LinearRig(J_TRUE, s0=(79.5 + 40.0, 59.5 - 30.0))
    lp = ServoLoop(rig, OracleDetector(rig.ground_truth_mask, window=window), ControlConfig(),
                   LoopConfig(rate_hz=rate_hz, insertion=False, max_time_s=12, on_timeout="done"),
                   telemetry_path=tmp, J=J_TRUE)
    assert lp.run().state == State.DONE
    tel = read_telemetry(tmp)
    t = np.asarray(tel["t"], dtype=float)
    s = np.stack([np.asarray(tel["gt_x"], dtype=float), np.asarray(tel["gt_y"], dtype=float)], 1)
    return t, np.linalg.norm(s - rig.c, axis=1)


def _time_to(t: np.ndarray, rho: np.ndarray, level: float) -> float:
    below = np.flatnonzero(rho <= level)
    return float(t[below[0]]) if below.size else float("inf")


def _tau(t: np.ndarray, rho: np.ndarray) -> float:
    """Time constant (s) of the decay inside the well: least squares of ln rho, 5 -> 0.5 px."""
    a, b = _time_to(t, rho, 5.0), _time_to(t, rho, 0.5)
    sel = (t >= a) & (t <= b)
    return float(-1.0 / np.polyfit(t[sel], np.log(rho[sel]), 1)[0])


@pytest.mark.parametrize(("window", "rel"), [(1, 0.1), (4, 0.3)])
def test_10_and_30_hz_converge_with_the_same_time_constant(tmp_path, window, rel):
    """Huber well: outside delta (6.25 px at 160 px width) the feature moves at the bounded speed
    gain x delta, inside it decays as exp(-gain t), tau = 1/gain = 1 s, at any rate. With the raw
    centre (window 1) 10 and 30 Hz agree within 10 %; with the paper's moving average of the last
    4 detections (a window in frames: 0.4 s at 10 Hz, 0.13 s at 30 Hz) its lag makes the 10 Hz
    decay faster and ringing (tau about 0.75 s against 0.92 s at 30 Hz): within 30 %. A gain per
    tick would make the 30 Hz loop 3x faster."""
    runs = {hz: _settling(tmp_path / f"{hz}.csv", hz, window) for hz in (10.0, 30.0)}
    for level in (40.0, 20.0, 6.0, 2.0):
        t10, t30 = (_time_to(*runs[hz], level) for hz in (10.0, 30.0))
        assert np.isfinite(t10) and t30 == pytest.approx(t10, rel=0.1, abs=0.2), (level, t10, t30)
    taus = [_tau(*runs[hz]) for hz in (10.0, 30.0)]
    assert taus[1] == pytest.approx(1.0, rel=0.1), taus
    assert taus[0] == pytest.approx(taus[1], rel=rel), taus


def test_lost_lumen_time_is_the_same_at_every_rate():
    for hz, ticks in ((10.0, 3), (30.0, 9), (5.0, 2), (1.0, 1)):
        assert LoopConfig(rate_hz=hz).lost_ticks() == ticks


if __name__ == "__main__":   # record the sequences of this tree (see the module docstring)
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        out = {c: trial_commands(Path(d) / f"{c}.csv", c) for c in CASES}
    Path(sys.argv[1]).write_text(json.dumps(out))
