"""Fault injection for the servo side, as tables (MONAI-style): for each fault, the input that
produces it, the expected outcome (exit code / loop state) and message fragment, and what must
still be intact afterwards (motors at zero by a command, not only by the firmware watchdog; the
telemetry closed with an ABORT row; summary.json written)."""

from __future__ import annotations

import json
import os
import signal
import time

import numpy as np
import pytest

from deploy.detector import Detection
from servo.control.law import ControlConfig
from servo.loop import signals
from servo.loop.servo_loop import ServoLoop
from servo.loop.telemetry import read_telemetry
from servo.loop.types import LoopConfig, State
from servo.rigs import protocol as P
from servo.rigs.base import RigFault, SimClock
from servo.rigs.camera import CameraThread, PatternCapture
from servo.rigs.emulator import ControllerEmulator, PtyServer
from servo.rigs.hardware import HardwareRig, dry_run
from servo.rigs.motors import MotorLink
from servo.rigs.ndi import EMTracker
from servo.tasks import servo_main
from tests.helpers.config import compose

T_FAULT = 0.3      # s after the start of the loop


@pytest.fixture(autouse=True)
def _fresh_signals():
    signals.reset()
    yield
    signals.reset()


def run_hardware(inject, tmp_path, max_time_s=3.0, stall_s=1.5, clear_after_s=None):
    """The loop on HardwareRig (fake camera, emulated controller over a pty) with a detector
    that always sees the lumen right of centre (the loop keeps bending motor 1); ``inject(emu)``
    is called once, T_FAULT s in. Returns (result, emulator, link, t_fault, telemetry)."""
    emu = ControllerEmulator(watchdog_ms=300)
    srv = PtyServer(emu)
    ml = MotorLink(srv.port, timeout_s=0.2)
    rig = HardwareRig(CameraThread(0, capture_factory=PatternCapture), ml, link_timeout_s=0.5)
    when = {}

    class Center:
        def update(self, frame):
            t = time.monotonic() - t0
            if t > T_FAULT and "fault" not in when:
                when["fault"] = time.monotonic()
                inject(emu)
            if clear_after_s and "fault" in when and "clear" not in when \
                    and time.monotonic() - when["fault"] > clear_after_s:
                when["clear"] = True
                emu.set_fault(None)
            return Detection(True, (50.0, 24.0), (50.0, 24.0), None, 0.1, 0.0)

    t0 = time.monotonic()
    loop = ServoLoop(rig, Center(), ControlConfig(),
                     LoopConfig(rate_hz=10, max_time_s=max_time_s, stall_s=stall_s),
                     telemetry_path=tmp_path / "hw.csv", J=np.eye(2) * -100.0)
    try:
        res = loop.run()
    finally:
        rig.camera.close()
        ml.close()
        srv.close()
    return res, emu, ml, when.get("fault"), read_telemetry(tmp_path / "hw.csv")


def _motor_fault(emu):
    emu.flags |= P.FLAG_MOTOR_FAULT


def _signal(sig):
    return lambda emu: os.kill(os.getpid(), sig)


# fault, injection, expected final state, reason fragment, motors stopped by a command (not
# only by the firmware watchdog)
LINK_FAULTS = [
    ("no replies (controller executes)", lambda e: e.set_fault("silent"), State.ABORT,
     "not back within 0.5 s", True),
    ("no replies (controller dead)", lambda e: e.set_fault("dead"), State.ABORT,
     "no reply to", False),
    ("late replies (0.3 s)", lambda e: e.set_fault("late", late_s=0.3), State.ABORT,
     "not back within", True),
    ("garbage replies", lambda e: e.set_fault("garbage"), State.ABORT, "non-ASCII", True),
    ("bad checksum", lambda e: e.set_fault("bad_checksum"), State.ABORT, "bad checksum", True),
    ("error replies", lambda e: e.set_fault("error"), State.ABORT, "controller error FAULT", True),
    ("NaN encoders, valid checksum", lambda e: e.set_fault("nan_encoders"), State.ABORT,
     "is not finite or out of range", True),
    ("motor-fault flag", _motor_fault, State.ABORT, "motor fault", True),
    ("stalled motor", lambda e: e.set_fault("stall"), State.ABORT, "stalled", True),
    ("SIGTERM", _signal(signal.SIGTERM), State.ABORT, "signal SIGTERM", True),
    ("SIGHUP", _signal(signal.SIGHUP), State.ABORT, "signal SIGHUP", True),
    ("SIGINT", _signal(signal.SIGINT), State.ABORT, "signal SIGINT", True),
]


@pytest.mark.parametrize("fault, inject, state, fragment, by_command", LINK_FAULTS,
                         ids=[f[0] for f in LINK_FAULTS])
def test_hardware_fault_stops_the_motors(fault, inject, state, fragment, by_command,
                                         tmp_path) -> None:
    res, emu, ml, t_fault, tel = run_hardware(inject, tmp_path,
                                              stall_s=0.6 if fault == "stalled motor" else 3.0)
    assert res.state == state and fragment in res.reason, res.reason
    assert tel["state"][-1] == "ABORT" and tel["event"][-1].startswith("end:")
    assert tel["qdot1"][-1] == 0 and len(tel["t"]) == res.steps
    time.sleep(0.35)                               # past the firmware watchdog in any case
    emu.advance()
    assert np.all(emu.qdot == 0)
    assert t_fault is not None
    if not (fault.startswith("SIG") or fault == "stalled motor"):
        # the host sent at most the one non-zero command that was in flight, then zero
        after = [(k, f) for t, k, f in ml.sent if t >= t_fault]
        nonzero = [k for k, f in after if k == "V" and any(f)]
        first_zero = next(i for i, (k, f) in enumerate(after) if k == "S" or not any(f))
        assert len(nonzero) <= 1 and first_zero <= 1, after[:4]
    if by_command:    # the controller executed the stop: motors at zero before the watchdog
        assert emu.first_zero_after(t_fault) is not None and not emu.flags & P.FLAG_WATCHDOG


def test_transient_link_fault_recovers(tmp_path) -> None:
    """A fault shorter than link_timeout_s: zero while it lasts, then the run goes on."""
    res, emu, ml, t_fault, tel = run_hardware(lambda e: e.set_fault("bad_checksum"), tmp_path,
                                              max_time_s=1.5, clear_after_s=0.15)
    assert res.state == State.ABORT and "time limit" in res.reason      # not the link
    assert 1 in tel["link_fault"] and tel["link_fault"][-2] == 0
    assert emu.first_zero_after(t_fault) is not None


# --- the loop on any rig: values validated on arrival -------------------------------------------

class ToyRig:
    """A minimal rig whose readings can be corrupted: joints, frame."""

    def __init__(self, q=(0.0, 0.0, 0.0), frame=None, size=(32, 24)):
        self.clock = SimClock(lambda t: None)
        self.frame_wh = size
        self.q, self.frame = np.asarray(q, float), frame
        self.commands, self.stopped = [], 0

    def read_frame(self):
        f = self.frame if self.frame is not None else np.zeros((24, 32, 3), np.uint8)
        return self.clock.now(), f

    def command(self, qdot):
        self.commands.append(np.asarray(qdot).copy())

    def joints(self):
        return self.q.copy()

    def stop(self):
        self.stopped += 1


class Seen:
    def update(self, frame):
        return Detection(True, (20.0, 12.0), (20.0, 12.0), None, 0.1, 0.0)


ARRIVAL = [
    ("NaN encoder", dict(q=(np.nan, 0.0, 0.0)), "encoder readback"),
    ("frame of the wrong size", dict(frame=np.zeros((10, 10, 3), np.uint8)), "expected uint8 24x32x3"),
    ("float frame", dict(frame=np.zeros((24, 32, 3), np.float32)), "camera frame float32"),
    ("grey frame", dict(frame=np.zeros((24, 32), np.uint8)), "camera frame"),
]


@pytest.mark.parametrize("fault, kw, fragment", ARRIVAL, ids=[a[0] for a in ARRIVAL])
def test_bad_value_on_arrival_is_a_rig_fault(fault, kw, fragment, tmp_path) -> None:
    rig = ToyRig(**kw)
    res = ServoLoop(rig, Seen(), ControlConfig(), LoopConfig(max_time_s=2.0),
                    telemetry_path=tmp_path / "t.csv", J=np.eye(2) * -100.0).run()
    assert res.state == State.ABORT and "rig fault" in res.reason and fragment in res.reason
    assert rig.commands == [] and rig.stopped >= 1          # never commanded, stopped


def test_tracker_out_of_range_is_a_rig_fault(monkeypatch) -> None:
    import sys
    import types

    class NDITracker:
        def __init__(self, settings):
            pass

        def start_tracking(self):
            pass

        def get_frame(self):
            T = np.eye(4)
            T[:3, 3] = [1e5, 0, 0]
            return [0], [0.0], [1], [T], [1.0]

    mod = types.ModuleType("sksurgerynditracker.nditracker")
    mod.NDITracker = NDITracker
    monkeypatch.setitem(sys.modules, "sksurgerynditracker", types.ModuleType("sksurgerynditracker"))
    monkeypatch.setitem(sys.modules, "sksurgerynditracker.nditracker", mod)
    with pytest.raises(RigFault, match="outside the 2000 mm measurement range"):
        EMTracker({}).pose()


def test_api_rejects_nan_velocity_limit(tmp_path) -> None:
    """Through the Python API too (issue 14.7: gain 1e6 commanded 4347 rev/s with NaN limits)."""
    with pytest.raises(ValueError, match=r"controller.qdot_max\[0\]=nan"):
        ServoLoop(ToyRig(), Seen(), ControlConfig(gain=1e6, qdot_max=(np.nan,) * 3), LoopConfig(),
                  telemetry_path=tmp_path / "t.csv", J=np.eye(2))


# --- lumenseg-servo: config checked before the rig opens; summary.json on every exit path ---------

def cfg_with(*overrides):
    return compose("servo", *overrides)


CONFIG_FAULTS = [
    ("controller.gain=abc", "controller.gain='abc': expected a number"),
    ("controller.gain=-1", "controller.gain=-1"),
    ("controller.qdot_max=[nan,nan,nan]", "controller.qdot_max[0]=nan: expected a finite"),
    ("loop.stale_frame_s=nan", "loop.stale_frame_s=nan"),
    ("loop.lost_s=0", "loop.lost_s=0"),
    ("calibration.n_avg=0", "calibration.n_avg=0"),
    ("rig.drop_prob=2", "rig.drop_prob=2"),
    ("J=[[1,2]]", "J=[[1, 2]]"),
    ("tta=d8", "tta='d8': expected one of none, hflip, hvflip"),
]


@pytest.mark.parametrize("override, fragment", CONFIG_FAULTS, ids=[c[0] for c in CONFIG_FAULTS])
def test_bad_servo_config_exits_2_before_the_rig_opens(override, fragment, tmp_path, monkeypatch,
                                                       capsys) -> None:
    def no_rig(*a, **k):
        raise AssertionError("the rig was opened")

    monkeypatch.setattr("servo.loop.run.build_rig", no_rig)
    code = servo_main(cfg_with(f"runs_dir={tmp_path}", "detector=oracle", override))
    err = capsys.readouterr().err
    assert code == 2 and fragment in err, err
    assert not (tmp_path / "default" / "servo" / "run" / "telemetry.csv").exists()


def test_nan_jacobian_aborts_on_the_first_tick_with_a_summary(tmp_path) -> None:
    code = servo_main(cfg_with(f"runs_dir={tmp_path}", "detector=oracle", "J=[[nan,0],[0,nan]]",
                               "rig.camera.width=64", "rig.camera.height=48"))
    out = tmp_path / "default" / "servo" / "run"
    s = json.loads((out / "summary.json").read_text())
    assert code == 3 and s["outcome"] == "ABORT" and "J_hat is not finite" in s["reason"]
    assert read_telemetry(out / "telemetry.csv")["state"][-1] == "ABORT"


@pytest.mark.parametrize("sig", ["SIGTERM", "SIGHUP", "SIGINT"])
def test_signal_on_the_sim_rig_exits_3_with_summary(sig, tmp_path, monkeypatch) -> None:
    import servo.loop.run as run

    real = run.make_detector

    def detector(*a, **k):
        det = real(*a, **k)
        n = {"k": 0}
        upd = det.update

        def update(frame):
            n["k"] += 1
            if n["k"] == 25:
                os.kill(os.getpid(), getattr(signal, sig))
            return upd(frame)

        det.update = update
        return det

    monkeypatch.setattr(run, "make_detector", detector)
    code = servo_main(cfg_with(f"runs_dir={tmp_path}", "detector=oracle", "J=[[-100,0],[0,-100]]",
                               "rig.camera.width=64", "rig.camera.height=48"))
    out = tmp_path / "default" / "servo" / "run"
    s = json.loads((out / "summary.json").read_text())
    tel = read_telemetry(out / "telemetry.csv")
    assert code == 3 and s["outcome"] == "ABORT" and s["signal"] == sig
    assert tel["state"][-1] == "ABORT" and f"signal {sig}" in tel["event"][-1]
    assert tel["qdot3"][-1] == 0 and tel["qdot3"][-2] == 0   # the tick that saw it sent zero


def test_dry_run_reports_nan_encoders(monkeypatch) -> None:
    emu = ControllerEmulator()
    emu.set_fault("nan_encoders")
    srv = PtyServer(emu)
    monkeypatch.setattr("servo.rigs.hardware.CameraThread",
                        lambda *a, **k: CameraThread(0, capture_factory=PatternCapture))
    monkeypatch.setattr("servo.rigs.hardware.FPS_WINDOW_S", 0.2)  # 1 s on the rig
    try:
        rep = dry_run({"camera": {"source": 0}, "motors": {"port": srv.port}}, log=lambda m: None)
    finally:
        srv.close()
    assert not rep["ok"] and "not finite" in rep["motors"]["error"]


def test_a_late_reply_due_after_close_is_never_written():
    """The "late" fault's pending reply is cancelled by close (it could land in the next test's
    pseudo-terminal, whose fd number may be the same)."""
    server = PtyServer(ControllerEmulator())
    server.emu.set_fault("late", late_s=0.2)
    written = []
    write = server._write
    server._write = lambda data: written.append(data) or write(data)
    os.write(server._slave, P.encode("Q", 1))
    deadline = time.monotonic() + 1.0
    while not server._timers and time.monotonic() < deadline:
        time.sleep(0.01)
    assert server._timers  # the reply is pending
    server.close()
    time.sleep(0.3)
    assert written == [] and not any(t.is_alive() for t in server._timers)
