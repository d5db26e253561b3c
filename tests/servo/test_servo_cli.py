"""lumenseg-servo: configs compose and validate, renamed keys, errors, the hardware dry run."""

import subprocess
import sys

import cv2
import numpy as np
import pytest

from deploy.plumbing.commands import config_error
from servo.cli import main
from servo.control.jacobian import CalibrationConfig
from servo.control.law import split_controller
from servo.loop.types import LoopConfig
from servo.loop.validate import check_servo_config
from servo.rigs.emulator import ControllerEmulator, PtyServer
from servo.tasks import servo_main
from tests.helpers.config import compose

pytestmark = pytest.mark.cli  # lumenseg-servo's main and servo_main (`make test-fast` skips them)


def cfg_with(*overrides):
    return compose("servo", *overrides)


@pytest.mark.parametrize("old, new", [("model=runs/x/model.onnx", "model_path="),
                                      ("phantom=D", "phantom_id=")])
def test_removed_shorthands_name_the_new_key(old, new, tmp_path):
    r = subprocess.run([sys.executable, "-m", "servo.cli", old, f"runs_dir={tmp_path}"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and new in r.stderr and len(r.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("overrides", [[], ["rig=hardware"], ["controller=extended"]])
def test_configs_compose_and_validate(overrides):
    from omegaconf import OmegaConf

    cfg = OmegaConf.to_container(cfg_with(*overrides), resolve=True)
    ctrl, ju = split_controller(cfg["controller"])
    LoopConfig.from_dict({**cfg["loop"], "jacobian_update": ju})
    CalibrationConfig.from_dict(cfg["calibration"])
    assert cfg["out_dir"].endswith("servo/run")
    if overrides == ["rig=hardware"]:
        assert cfg["rig"]["kind"] == "hardware" and cfg["rig"]["motors"]["watchdog_ms"] > 0
    else:
        assert cfg["rig"]["robot"]["max_speed_rev_s"] == 0.5 and cfg["rig"]["camera"]["width"] > 0
    if overrides == ["controller=extended"]:
        assert ju["enabled"] and ctrl.gain_xy is not None and ctrl.continuity_tau_s > 0


def test_cli_errors_exit_nonzero(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "argv", ["lumenseg-servo", f"runs_dir={tmp_path}", "detector=onnx"])
    with pytest.raises(SystemExit) as e:
        main()
    assert e.value.code == 2 and "needs model_path=PATH" in capsys.readouterr().err
    assert servo_main(cfg_with("dry_run=true")) == 2
    assert servo_main(cfg_with(f"runs_dir={tmp_path}", "detector=magic")) == 2


def test_hardware_dry_run_moves_nothing(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr("servo.rigs.hardware.FPS_WINDOW_S", 0.2)  # 1 s on the rig
    video = tmp_path / "cam.avi"
    w = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 30, (64, 48))
    for i in range(120):
        w.write(np.full((48, 64, 3), i % 255, np.uint8))
    w.release()
    emu = ControllerEmulator()
    srv = PtyServer(emu)
    try:
        code = servo_main(cfg_with("rig=hardware", "dry_run=true", f"rig.camera.source={video}",
                                   f"rig.motors.port={srv.port}"))
    finally:
        srv.close()
    err = capsys.readouterr().err
    assert code == 0, err
    assert "lumenseg-emu" in err and "'size': [64, 48]" in err
    assert np.all(emu.q == 0) and np.all(emu.qdot == 0)
    code = servo_main(cfg_with("rig=hardware", "dry_run=true", f"rig.camera.source={video}",
                               "rig.motors.port=/dev/nonexistent-port"))
    assert code == 1  # a device failed its check (exit codes: docs/contracts.md)


@pytest.mark.slow
def test_console_end_to_end(tmp_path, dark_model_dir):
    r = subprocess.run([sys.executable, "-m", "servo.cli", f"model_path={dark_model_dir}", "phantom_id=A",
                        f"runs_dir={tmp_path}", "name=sh", "rig.camera.width=160",
                        "rig.camera.height=120", "rig.goal_mm=15", "controller.qdot_step=5",
                        "rig.q0=[0.01,0.0,0.0]"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    import json

    s = json.loads((tmp_path / "sh" / "servo" / "run" / "summary.json").read_text())
    assert s["outcome"] == "DONE" and s["detector"] == "onnx" and s["phantom"] == "A"
    assert s["model"] == str(dark_model_dir)


@pytest.mark.parametrize(("override", "msg"), [
    ("precision=int4", "precision='int4': expected one of auto, fp32, bf16, int8"),
    ("backend=tensorrt", "backend='tensorrt': expected one of auto, onnxruntime, openvino"),
])
def test_the_detector_runtime_is_checked_before_the_rig_opens(override, msg):
    with pytest.raises(ValueError, match=msg):
        check_servo_config(compose("servo", "task=centering", override))
    check_servo_config(compose("servo", "task=centering", "precision=fp32", "backend=openvino"))


def test_a_key_inside_a_mapping_value_is_named_whole():
    """experiments.models={ref: X} into the empty mapping: the unknown key is the inner one."""
    try:
        compose("servo", "experiments.models={ref: models/reference}")
    except Exception as e:  # Hydra's ConfigCompositionException
        line = config_error("lumenseg-servo", e)
    else:
        pytest.fail("composing an unknown inner key should fail")
    assert line.startswith("unknown key 'experiments.models.ref'") and "+experiments.models.ref=VALUE" in line
