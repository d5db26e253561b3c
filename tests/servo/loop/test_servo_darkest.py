"""detector=darkest (the classical dark-region baseline) closes the loop on the simulated path A."""

import pytest
from test_servo_sim import run_once, servo_cfg


@pytest.mark.slow
def test_darkest_detector_servos_path_A(tmp_path):
    cfg = servo_cfg(tmp_path, "detector=darkest", "phantom_id=A", "controller.qdot_step=5",
                    "rig.q0=[0.015,-0.01,0.0]")
    s = run_once(cfg)
    assert s["outcome"] == "DONE" and s["reason"] == "goal reached", s
    assert s["metrics"]["progress_mm"] >= 130.0 and s["metrics"]["mae"] < 2.5
