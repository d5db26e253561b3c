"""The simulated rig: closed loop on path A with the oracle, camera non-idealities, faults."""

import json

import numpy as np
import pytest
import yaml

from deploy.detector import Detection
from deploy.plumbing.config import CONFIG_DIR
from servo.control.law import ControlConfig
from servo.loop.detection import OracleDetector
from servo.loop.run import run_once
from servo.loop.servo_loop import ServoLoop
from servo.loop.telemetry import read_telemetry
from servo.loop.types import LoopConfig, State
from servo.rigs.simulated import build_sim_rig
from tests.helpers.config import compose
from tests.helpers.rigs import FaultyRig

SMALL = ["rig.camera.width=160", "rig.camera.height=120"]


def small_rig(path="A", **kw):
    robot = yaml.safe_load((CONFIG_DIR / "robot" / "default.yaml").read_text())
    cam = yaml.safe_load((CONFIG_DIR / "camera" / "default.yaml").read_text())
    cam.update(width=160, height=120)
    ideal = {"dt_phys_s": 0.02, "latency_s": 0.0, "pixel_noise_std": 0.0, "drop_prob": 0.0,
             "goal_mm": 130.0, "tracker_hz": 40.0,
             "tracker_noise_mm": 0.0}  # a rig without camera non-idealities, a clean record
    return build_sim_rig({"robot": robot, "camera": cam, **ideal, **kw}, path)


def servo_cfg(tmp_path, *overrides):
    return compose("servo", f"runs_dir={tmp_path}", "name=t", *SMALL, *overrides)


@pytest.mark.slow
def test_closed_loop_oracle_path_A_reaches_goal(tmp_path):
    cfg = servo_cfg(tmp_path, "detector=oracle", "phantom_id=A", "controller.qdot_step=5",
                    "rig.q0=[0.015,-0.01,0.0]")
    s = run_once(cfg)
    out = tmp_path / "t" / "servo" / "run"
    assert s["outcome"] == "DONE" and s["reason"] == "goal reached", s
    assert s["calibration"]["ok"] and s["metrics"]["progress_mm"] >= 130.0
    assert s["metrics"]["mae"] < 2.5 and s["metrics"]["contacts"] == 0
    for f in ("config.yaml", "telemetry.csv", "summary.json", "path.png"):
        assert (out / f).is_file(), f
    assert json.loads((out / "summary.json").read_text())["outcome"] == "DONE"
    tel = read_telemetry(out / "telemetry.csv")
    assert {"CALIBRATE", "CENTER", "ADVANCE", "DONE"} <= set(tel["state"])


def test_latency_and_frame_drops():
    rig = small_rig(latency_s=0.1, drop_prob=0.5)
    rig.command([0.01, 0.0, 0.2])  # moving slowly, clear of the wall (no contact to solve)
    stamps = []
    for k in range(1, 20):
        rig.clock.sleep_until(0.1 * k)
        t, frame = rig.read_frame()
        assert frame.shape == (120, 160, 3) and frame.dtype == np.uint8
        assert t <= rig.clock.now() - 0.1 + 1e-9
        stamps.append(t)
    assert rig.frames_dropped > 5 and len(set(stamps)) < len(stamps)
    assert rig.ground_truth_mask().shape == (120, 160)


def _loop(rig, det, tmp_path, **loop):
    J = np.array([[-580.0, 0.0], [0.0, -580.0]])
    loop.setdefault("max_time_s", 20.0)
    return ServoLoop(rig, det, ControlConfig(), LoopConfig(**loop),
                     telemetry_path=tmp_path / "f.csv", J=J).run()


def test_sim_frames_stop_watchdog(tmp_path):
    inner = small_rig(q0=[0.05, 0.0, 0.0])
    rig = FaultyRig(inner, drop_after_s=0.5)
    res = _loop(rig, OracleDetector(rig.ground_truth_mask), tmp_path, stale_frame_s=0.5)
    assert res.state == State.ABORT and "stale camera frame" in res.reason
    assert np.all(inner.qdot == 0)
    tel = read_telemetry(tmp_path / "f.csv")
    assert tel["state"][-1] == "ABORT" and len(tel["t"]) == res.steps


def test_sim_detector_returns_nothing(tmp_path):
    rig = small_rig()

    class Nothing:
        def update(self, frame):
            return Detection(False, None, None, None, 0.0, 0.0)

    res = _loop(rig, Nothing(), tmp_path, lost_timeout_s=1.0)
    assert res.state == State.ABORT and "lumen lost" in res.reason
    assert np.all(rig.qdot == 0) and rig.world.robot.q[2] == pytest.approx(0.0, abs=1e-9)


def test_sim_stalled_motor(tmp_path):
    inner = small_rig(q0=[0.03, 0.0, 20.0])  # inside the tube: the lumen in view
    rig = FaultyRig(inner, stall_motor=0)
    res = _loop(rig, OracleDetector(rig.ground_truth_mask), tmp_path)
    assert res.state == State.ABORT and "joint 1 stalled" in res.reason
    assert np.all(inner.qdot == 0)
