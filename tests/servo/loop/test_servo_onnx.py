"""detector=onnx end to end: a hand-built ONNX 'dark-lumen' segmenter drives the sim rig."""

import pytest

from servo.loop.run import run_once
from tests.helpers.config import compose


@pytest.mark.slow
def test_servo_with_exported_onnx_model(tmp_path, dark_model_dir):
    cfg = compose(
        "servo", f"runs_dir={tmp_path}", "name=onnx", "detector=onnx", f"model_path={dark_model_dir}",
        "phantom_id=A", "rig.camera.width=160", "rig.camera.height=120", "rig.goal_mm=40",
        "controller.qdot_step=5", "rig.q0=[0.015,-0.01,0.0]")
    s = run_once(cfg)
    assert s["outcome"] == "DONE", s
    assert s["calibration"]["ok"] and s["metrics"]["progress_mm"] >= 40.0
    assert s["metrics"]["maxae"] < 2.5
