"""Serial protocol vs the emulator (pty), camera thread and tracker with fakes, HardwareRig."""

import sys
import time
import types

import numpy as np
import pytest

from deploy.detector import Detection
from servo.control.law import ControlConfig
from servo.loop.servo_loop import ServoLoop
from servo.loop.telemetry import read_telemetry
from servo.loop.types import LoopConfig, State
from servo.rigs import protocol as P
from servo.rigs.base import RigFault
from servo.rigs.camera import CameraThread, PatternCapture
from servo.rigs.emulator import ControllerEmulator, PtyServer
from servo.rigs.hardware import HardwareRig, dry_run
from servo.rigs.motors import MotorLink
from servo.rigs.ndi import EMTracker


class FakeClock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def test_framing_and_checksum():
    line = P.encode("V", 7, 0.1, -0.2, 1.5)
    assert line.startswith(b"V 7 0.10000 -0.20000 1.50000*") and line.endswith(b"\n")
    msg = P.decode(line)
    assert (msg.kind, msg.seq, msg.fields) == ("V", 7, ["0.10000", "-0.20000", "1.50000"])
    bad = line.replace(b"0.1", b"0.9")
    with pytest.raises(P.ProtocolError, match="bad checksum"):
        P.decode(bad)
    with pytest.raises(P.ProtocolError, match="no checksum"):
        P.decode(b"V 1 0 0 0")
    assert P.seq_newer(1, 65535) and not P.seq_newer(5, 5) and not P.seq_newer(4, 5)


def test_emulator_commands_readback_errors_and_watchdog():
    clk = FakeClock()
    emu = ControllerEmulator(watchdog_ms=300, clock=clk)
    r = P.decode(emu.handle(P.encode("V", 1, 0.2, -0.1, 2.0)))
    assert r.kind == "A" and r.seq == 1
    clk.t = 0.25
    q, flags = P.parse_ack(P.decode(emu.handle(P.encode("Q", 2))))
    assert q == pytest.approx([0.05, -0.025, 0.5]) and flags == 0
    assert P.decode(emu.handle(b"V 3 1 1 1*00")).fields == ["CKSUM"]
    assert P.decode(emu.handle(P.encode("V", 1, 0.1, 0.1, 0.1))).fields == ["SEQ"]  # stale seq
    assert P.decode(emu.handle(P.encode("X", 4))).fields == ["CMD"]
    assert P.decode(emu.handle(P.encode("V", 5, 9.0, 0.0, 0.0))).kind == "A"
    assert emu.qdot[0] == pytest.approx(0.5)  # clipped to the motor limit
    clk.t = 2.0  # no command for 1.75 s: the watchdog stopped everything 0.3 s after the last one
    q, flags = P.parse_ack(P.decode(emu.handle(P.encode("Q", 6))))
    assert flags & P.FLAG_WATCHDOG and np.all(emu.qdot == 0)
    assert q[0] == pytest.approx(0.05 + 0.5 * 0.3)
    r = P.decode(emu.handle(P.encode("S", 7)))
    info = P.decode(emu.handle(P.encode("P", 8)))
    assert r.kind == "A" and info.kind == "I" and info.fields[2] == "300"


@pytest.fixture
def link():
    emu = ControllerEmulator(watchdog_ms=200)
    srv = PtyServer(emu)
    ml = MotorLink(srv.port, timeout_s=0.5)
    yield emu, srv, ml
    ml.close()
    srv.close()


def test_motor_link_over_pty(link):
    emu, srv, ml = link
    assert ml.ping()["name"] == "lumenseg-emu"
    ml.velocity([0.5, 0.0, 0.0])
    time.sleep(0.1)
    q = ml.velocity([0.5, 0.0, 0.0])
    assert 0.02 < q[0] < 0.2
    ml.stop()
    time.sleep(0.4)                        # the watchdog keeps the stopped motors stopped
    assert np.all(emu.qdot == 0)
    ml.velocity([0.0, 0.3, 1.0])
    time.sleep(0.5)                        # no commands for > watchdog: firmware stops
    assert np.all(emu.qdot == 0) and emu.flags & P.FLAG_WATCHDOG
    q = ml.query()
    assert ml.flags & P.FLAG_WATCHDOG and q[1] == pytest.approx(0.3 * 0.2, abs=0.03)
    with pytest.raises(ValueError, match="non-finite"):
        ml.velocity([np.nan, 0, 0])


def test_motor_link_open_error():
    with pytest.raises(RigFault, match="cannot open the motor controller"):
        MotorLink("/dev/does-not-exist-42")


def test_camera_thread_keeps_latest():
    cam = CameraThread(0, capture_factory=PatternCapture)
    t1, f1 = cam.latest()
    time.sleep(0.05)
    t2, f2 = cam.latest()
    assert t2 > t1 and cam.frames > 3 and cam.frame_wh == (64, 48)
    cam.close()
    with pytest.raises(RigFault, match="cannot open"):
        CameraThread(1, capture_factory=lambda s: PatternCapture(s, fail=True))


def _fake_ndi(monkeypatch, seen=True, opened=None):
    class NDITracker:
        def __init__(self, settings):
            self.settings = settings
            if opened is not None:
                opened.append(settings)

        def start_tracking(self):
            pass

        def get_frame(self):
            T = np.eye(4)
            T[:3, 3] = [1.0, 2.0, 3.0]
            return [0], [0.0], [1], [T if seen else np.full((4, 4), np.nan)], [1.0]

        def stop_tracking(self):
            pass

        def close(self):
            pass

    pkg = types.ModuleType("sksurgerynditracker")
    mod = types.ModuleType("sksurgerynditracker.nditracker")
    mod.NDITracker = NDITracker
    monkeypatch.setitem(sys.modules, "sksurgerynditracker", pkg)
    monkeypatch.setitem(sys.modules, "sksurgerynditracker.nditracker", mod)


def test_tracker_wrapper(monkeypatch):
    _fake_ndi(monkeypatch)
    p, R = EMTracker({"tracker type": "aurora"}).pose()
    assert p == pytest.approx([1, 2, 3]) and R == pytest.approx(np.eye(3))
    _fake_ndi(monkeypatch, seen=False)
    assert EMTracker({"tracker type": "aurora"}).pose() is None


def test_dry_run_moves_nothing(link, monkeypatch):
    emu, srv, _ = link
    monkeypatch.setattr("servo.rigs.hardware.CameraThread",
                        lambda *a, **k: CameraThread(0, capture_factory=PatternCapture))
    monkeypatch.setattr("servo.rigs.hardware.FPS_WINDOW_S", 0.2)  # 1 s on the rig
    opened = []
    _fake_ndi(monkeypatch, opened=opened)
    cfg = {"camera": {"source": 0}, "motors": {"port": srv.port},
           "tracker": {"enabled": True, "type": "aurora", "serial_port": "/dev/ttyUSB3",
                       "tool_files": ["/opt/tip.rom"]}}
    lines = []
    rep = dry_run(cfg, log=lines.append)
    assert rep["ok"] and rep["motors"]["name"] == "lumenseg-emu" and rep["tracker"]["seen"]
    assert opened == [{"tracker type": "aurora", "ports to probe": 4, "serial port": "/dev/ttyUSB3",
                       "romfiles": ["/opt/tip.rom"]}]  # our snake_case keys -> the NDI library's
    assert rep["camera"]["size"] == [64, 48] and rep["camera"]["fps"] > 10 and len(lines) == 3
    assert np.all(emu.q == 0) and np.all(emu.qdot == 0)


def test_loop_on_hardware_rig_link_closes(link, tmp_path):
    emu, srv, ml = link
    rig = HardwareRig(CameraThread(0, capture_factory=PatternCapture), ml)

    class Center:  # lumen to the right of the image centre: the loop bends motor 1
        def update(self, frame):
            if rig.clock.now() - t0 > 0.5:
                srv.close()      # the serial link goes away mid-run
            return Detection(True, (50.0, 24.0), (50.0, 24.0), None, 0.1, 0.0)

    t0 = rig.clock.now()
    loop = ServoLoop(rig, Center(), ControlConfig(), LoopConfig(rate_hz=20, max_time_s=5),
                     telemetry_path=tmp_path / "hw.csv", J=np.eye(2) * -100.0)
    res = loop.run()
    rig.camera.close()
    assert res.state == State.ABORT and "rig fault" in res.reason
    tel = read_telemetry(tmp_path / "hw.csv")
    assert tel["state"][-1] == "ABORT" and len(tel["t"]) == res.steps >= 5
    time.sleep(0.3)
    emu.advance()
    assert np.all(emu.qdot == 0)             # the firmware watchdog stopped the motors


def test_protocol_doc_examples_are_valid():
    from pathlib import Path

    doc = (Path(__file__).resolve().parents[3] / "docs" / "rig-protocol.md").read_text()
    frames = [ln.split(" ", 2)[2].split("  ")[0].strip() for ln in doc.splitlines()
              if ln.startswith(("host →", "ctrl ←"))]
    assert len(frames) == 6
    for f in frames:
        P.decode(f)  # raises on a wrong checksum
    assert P.decode(b"S 12*70").kind == "S"
