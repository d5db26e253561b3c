"""configs/rig/lab_example.yaml: a lab's rig file that the real-rig code accepts, loaded from the
repository or copied to a lab folder (--config-dir), with every port settable on the command line."""

import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from servo.loop.validate import check_servo_config
from servo.rigs.emulator import ControllerEmulator, PtyServer
from servo.rigs.hardware import check_hardware_config, ndi_settings
from tests.helpers.config import compose

ROOT = Path(__file__).resolve().parents[3]
EXAMPLE = ROOT / "configs/rig/lab_example.yaml"
PORTS = ["rig.motors.port=/dev/ttyACM3", "rig.tracker.serial_port=/dev/ttyUSB3",
         "rig.camera.source=/dev/video2"]


def plain(cfg) -> dict:
    from omegaconf import OmegaConf

    return OmegaConf.to_container(cfg, resolve=True)


def test_lab_example_composes_and_validates():
    cfg = plain(compose("servo", "rig=lab_example", "model_path=reference"))
    check_servo_config(cfg)  # the path every rig=hardware run takes before a device is opened
    rig = cfg["rig"]
    assert rig["kind"] == "hardware" and rig["tracker"]["enabled"]
    # the same keys as the real rig's own file: nothing a lab sets is ignored or refused
    hw = plain(compose("servo", "rig=hardware"))["rig"]
    assert set(rig) == set(hw)
    for section in ("camera", "motors", "tracker"):
        assert set(rig[section]) == set(hw[section]), section
    # every key has its comment
    for line in EXAMPLE.read_text().splitlines():
        if line.strip() and not line.lstrip().startswith("#") and ":" in line:
            assert "#" in line, f"lab_example.yaml: no comment on {line.strip()!r}"


def test_lab_folder_with_config_dir_and_ports_from_the_command_line(tmp_path):
    (tmp_path / "rig").mkdir()
    shutil.copy(EXAMPLE, tmp_path / "rig" / "mylab.yaml")
    cfg = plain(compose("servo", f"hydra.searchpath=[file://{tmp_path}]", "rig=mylab",
                        "model_path=reference", *PORTS, "rig.tracker.tool_files=[/opt/tip.rom]"))
    check_servo_config(cfg)
    rig = cfg["rig"]
    assert rig["motors"]["port"] == "/dev/ttyACM3" and rig["camera"]["source"] == "/dev/video2"
    assert ndi_settings(rig["tracker"]) == {"tracker type": "aurora", "ports to probe": 4,
                                            "serial port": "/dev/ttyUSB3",
                                            "romfiles": ["/opt/tip.rom"]}


def test_the_old_spelling_is_gone_from_the_docs():
    """rig.tracker.settings."serial port" is not an override Hydra can parse (lexer error)."""
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.errors import OverrideParseException

    with pytest.raises(OverrideParseException):
        OverridesParser.create().parse_overrides(['rig.tracker.settings."serial port"=/dev/x'])
    text = (ROOT / "docs/real-rig.md").read_text()
    assert 'settings."serial port"' not in text
    for ov in PORTS + ["--config-dir"]:
        assert ov.split("=")[0] in text
    # every rig override in the page's commands parses
    blocks = "\n".join(ln.split("#")[0] for b in re.findall(r"```bash\n(.*?)```", text, flags=re.S)
                       for ln in b.splitlines())
    overrides = [t for t in blocks.split() if t.startswith("rig.") and "=" in t]
    assert len(overrides) >= 10
    OverridesParser.create().parse_overrides(overrides)


@pytest.mark.parametrize("key, value, named", [
    ("camera", {"source": 0, "resolution": [640, 480]}, "rig.camera: unknown keys ['resolution']"),
    ("camera", {"source": -1}, "rig.camera.source=-1"),
    ("camera", {"source": 0, "width": 0}, "rig.camera.width=0"),
    ("camera", {"source": 0, "fov": "disc"}, "rig.camera.fov='disc'"),
    ("camera", {"source": 0, "fov": {"kind": "square", "cx": 1, "cy": 1, "r": 1}}, "rig.camera.fov.kind"),
    ("motors", {"port": ""}, "rig.motors.port=''"),
    ("motors", {"port": "/dev/x", "stage_range_mm": [10.0, 0.0]}, "rig.motors.stage_range_mm"),
    ("tracker", {"type": "optitrack"}, "rig.tracker.type='optitrack'"),
    ("tracker", {"settings": {"serial port": "/dev/x"}}, "rig.tracker: unknown keys ['settings']"),
    ("tracker", {"tool_files": "tip.rom"}, "rig.tracker.tool_files='tip.rom'"),
    ("tracker", {"ports_to_probe": 0}, "rig.tracker.ports_to_probe=0"),
])
def test_a_bad_rig_key_is_named(key, value, named):
    rig = plain(compose("servo", "rig=lab_example"))["rig"]
    rig[key] = value if key == "tracker" else {**value}
    if key != "motors":
        rig.setdefault("motors", {"port": "/dev/x"})
    with pytest.raises(ValueError) as e:
        check_hardware_config(rig)
    assert named in str(e.value)


@pytest.mark.slow
def test_dry_run_through_the_command_line_on_the_emulator(tmp_path):
    """lumenseg-servo --config-dir LAB rig=mylab dry_run=true with the motor port and camera given
    on the command line: the dry run reaches the (emulated) controller and reads the video."""
    cv2 = pytest.importorskip("cv2")
    (tmp_path / "lab" / "rig").mkdir(parents=True)
    shutil.copy(EXAMPLE, tmp_path / "lab" / "rig" / "mylab.yaml")
    video = tmp_path / "scope.avi"
    vw = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 30, (64, 48))
    for k in range(60):
        vw.write(np.full((48, 64, 3), k * 4, np.uint8))
    vw.release()
    emu = ControllerEmulator()
    srv = PtyServer(emu)
    try:
        res = subprocess.run(
            [sys.executable, "-m", "servo.cli", "--config-dir", str(tmp_path / "lab"), "rig=mylab",
             "dry_run=true", f"rig.motors.port={srv.port}", f"rig.camera.source={video}",
             "rig.tracker.enabled=false", f"runs_dir={tmp_path / 'runs'}"],
            cwd=ROOT, capture_output=True, text=True, timeout=60)
    finally:
        srv.close()
    out = res.stdout + res.stderr
    assert res.returncode == 0, out
    assert "lumenseg-emu" in out and "'size': [64, 48]" in out
    assert np.all(emu.qdot == 0)  # nothing moved
