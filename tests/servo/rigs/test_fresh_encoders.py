"""HardwareRig.joints() reads the encoders now, not the reply to the last command (issue 27,
the sim-vs-HIL comparison: on the HIL bench the loop saw every motion one 100 ms period late,
its calibration moves overshot and J_hat differed from the sim's by up to 35 %)."""

import time

import numpy as np
import pytest

from servo.rigs.base import RigFault
from servo.rigs.camera import CameraThread, PatternCapture
from servo.rigs.emulator import ControllerEmulator, PtyServer
from servo.rigs.hardware import HardwareRig
from servo.rigs.motors import MotorLink


@pytest.fixture
def rig():
    emu = ControllerEmulator(watchdog_ms=1000)
    srv = PtyServer(emu)
    r = HardwareRig(CameraThread(0, capture_factory=PatternCapture), MotorLink(srv.port, timeout_s=0.1))
    yield emu, srv, r
    r.camera.close()
    r.motors.close()
    srv.close()


def test_joints_are_the_encoders_now_not_the_last_commands_reply(rig):
    emu, _srv, r = rig
    r.command([0.5, 0.0, 0.0])          # its reply: the encoders before the motor moved
    time.sleep(0.1)
    q = r.joints()
    emu.advance()
    assert q[0] > 0.02                 # 0.5 rev/s for 0.1 s; the last reply said 0
    assert q[0] <= emu.q[0] + 1e-9     # no newer than the firmware's own encoders
    assert r.link_fault_since is None


def test_a_failed_readback_keeps_the_last_encoders_and_stops_at_once(rig):
    emu, srv, r = rig
    r.command([0.5, 0.0, 0.0])
    time.sleep(0.05)
    q0 = r.joints()
    emu.set_fault("silent")             # the controller stops answering
    q = r.joints()
    assert np.array_equal(q, q0)       # the last valid readback, not a made-up one
    assert r.link_fault_since is not None                      # the fault path: stop sent
    assert [s[1] for s in r.motors.sent][-2:] == ["Q", "S"]
    emu.set_fault(None)
    r.command([0.0, 0.0, 0.0])         # the link is back: the stop got through, then commands
    assert r.link_fault_since is None
    srv.close()
    with pytest.raises(RigFault):      # a link that stays away ends the run, as before
        for _ in range(20):
            r.joints()
            r.command([0.1, 0.0, 0.0])
            time.sleep(0.05)
