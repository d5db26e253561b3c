"""The HIL bench's emulated firmware (servo.rigs.hil_firmware.SimFirmware): the serial side replies at
once with the latest encoders; the physics thread steps the world with the velocities commanded
over each step (commands, the watchdog's trip and a stall fault at their bench times)."""

import time

import numpy as np
import pytest

from servo.loop.run import build_rig
from servo.rigs import protocol as P
from servo.rigs.hil_firmware import HilWorld, SimFirmware
from servo.world.phantom import paper_phantom
from servo.world.render import Renderer
from servo.world.robot import Robot, RobotParams
from servo.world.world import SimWorld
from tests.helpers.rigs import HandClock


def _firmware(q0=None, watchdog_ms=300):
    ph = paper_phantom("A")
    world = SimWorld(ph, Robot(RobotParams(), seed=0), Renderer(ph, 32, 24))
    if q0 is not None:
        world.reset(np.asarray(q0, float))
    clk = HandClock()
    hw = HilWorld(world, clk, 0.02)
    fw = SimFirmware(hw, watchdog_ms, stage_range_mm=(-30.0, 200.0))
    steps = []
    real_step = world.step

    def step(qdot, dt):                       # what the physics applied, piece by piece
        steps.append((clk.t, tuple(np.asarray(qdot, float)), dt))
        real_step(qdot, dt)

    world.step = step
    return fw, clk, steps


def _ack(fw, kind, seq, *fields):
    return P.parse_ack(P.decode(fw.handle(P.encode(kind, seq, *fields))))


def test_replies_never_step_the_world_and_carry_the_published_encoders():
    fw, clk, steps = _firmware()
    q_start = fw.q.copy()
    _ack(fw, "V", 1, 0.2, 0.0, 4.0)
    clk.t = 0.1                                 # bench time runs on, the physics has not
    q, flags = _ack(fw, "Q", 2)
    assert steps == [] and q == pytest.approx(q_start.tolist()) and flags == 0
    for _ in range(5):                          # the physics catches up: 5 steps of 20 ms
        fw.step_physics()
    q, _ = _ack(fw, "Q", 3)
    assert fw.hw.t == pytest.approx(0.1) and q[2] > 0.05 and q[0] > 0.0
    assert q == pytest.approx(fw.hw.world.robot.q.tolist(), abs=1e-5)   # 5 decimals on the line
    assert fw.lag_s == pytest.approx(0.0) and fw.steps == 5     # the clock did not move


def test_a_command_takes_effect_at_its_bench_time_within_a_step():
    fw, clk, steps = _firmware()
    clk.t = 0.013
    _ack(fw, "V", 1, 0.0, 0.0, 2.0)
    clk.t = 0.05                                # the physics is behind: it catches up
    fw.step_physics()
    fw.step_physics()
    assert [(v, round(dt, 9)) for _, v, dt in steps] == [
        ((0.0, 0.0, 0.0), 0.013), ((0.0, 0.0, 2.0), 0.007), ((0.0, 0.0, 2.0), 0.02)]
    assert fw.lag_s == pytest.approx(0.01) and fw.worst_lag_s == pytest.approx(0.03)


def test_watchdog_stops_at_its_trip_time_and_a_stall_fault_holds_a_motor():
    fw, clk, steps = _firmware()
    _ack(fw, "V", 1, 0.1, 0.0, 1.0)
    clk.t = 0.5                                 # no command for 0.5 s (watchdog 0.3 s)
    while fw.hw.t < 0.5 - 1e-9:
        fw.step_physics()
    moving = [(t, dt) for t, v, dt in steps if any(v)]
    assert sum(dt for _, dt in moving) == pytest.approx(0.3)     # moved until the trip only
    q, flags = _ack(fw, "Q", 2)
    assert flags & P.FLAG_WATCHDOG and not fw.qdot.any()
    _, flags = _ack(fw, "V", 3, 0.1, 0.1, 0.0)  # a new V clears the flag and moves again
    assert not flags & P.FLAG_WATCHDOG
    fw.set_fault("stall", motor=1)
    steps.clear()
    clk.t = 0.54
    fw.step_physics()
    fw.step_physics()
    assert {v for _, v, _ in steps} == {(0.1, 0.0, 0.0)}           # motor 1 held
    fw.set_fault(None)
    clk.t = 0.56
    fw.step_physics()
    assert steps[-1][1] == (0.1, 0.1, 0.0)


def test_stage_limit_flag_and_fault_modes_on_the_serial_side():
    fw, clk, _ = _firmware(q0=[0.0, 0.0, -30.0])
    q, flags = _ack(fw, "Q", 1)
    assert q[2] == pytest.approx(-30.0) and flags & P.FLAG_STAGE_MIN
    fw.set_fault("nan_encoders")
    assert "nan" in fw.handle(P.encode("Q", 2)).decode()
    fw.set_fault("silent")
    assert fw.handle(P.encode("V", 3, 0.1, 0.0, 0.0)) is None and fw.qdot[0] == pytest.approx(0.1)
    fw.set_fault("dead")
    assert fw.handle(P.encode("S", 4)) is None and fw.qdot[0] == pytest.approx(0.1)
    fw.set_fault(None)


def test_a_failed_physics_step_is_a_motor_fault_and_stops_the_thread():
    fw, clk, _ = _firmware()

    def broken(qdot, dt):
        raise FloatingPointError("contact solve diverged")

    fw.hw.world.step = broken
    clk.t = 1.0
    fw._run()                                   # returns after the failure
    assert "contact solve diverged" in fw.error
    _, flags = _ack(fw, "Q", 1)
    assert flags & P.FLAG_MOTOR_FAULT


def test_open_hil_runs_the_physics_thread_and_close_stops_it(tmp_path):
    from omegaconf import OmegaConf

    from tests.helpers.config import compose

    plain = OmegaConf.to_container(
        compose("servo", f"runs_dir={tmp_path}", "rig=hil", "rig.camera.width=32",
                "rig.camera.height=24", "rig.tracker.enabled=false"), resolve=True)
    rig = build_rig(plain, "A")
    fw = rig.bench["firmware"]
    try:
        q0 = rig.joints()
        deadline = time.monotonic() + 20.0
        while time.monotonic() < deadline and rig.joints()[2] <= q0[2] + 0.05:
            rig.command(np.array([0.0, 0.0, 2.0]))   # the 10 Hz loop's requests
            time.sleep(0.1)
        assert rig.joints()[2] > q0[2] + 0.05 and fw.steps > 0
        assert rig.motors.last_ok and "phys_lag_s" in rig.telemetry()
    finally:
        rig.close()
    assert not fw._thread.is_alive()


def test_a_physics_thread_behind_the_clock_catches_up_in_longer_steps():
    fw, clk, steps = _firmware()
    fw.max_step_s = 0.1                          # rig.dt_phys_max_s
    _ack(fw, "V", 1, 0.0, 0.0, 2.0)
    clk.t = 0.23                                 # 11 steps due
    fw.step_physics()
    fw.step_physics()
    fw.step_physics()
    assert [round(dt, 9) for _, _, dt in steps] == [0.1, 0.1, 0.02]
    assert fw.long_steps == 2 and fw.hw.t == pytest.approx(0.22)
    assert fw.worst_lag_s == pytest.approx(0.13) and fw.lag_s == pytest.approx(0.01)
    with pytest.raises(ValueError, match="dt_phys_max_s"):
        SimFirmware(fw.hw, max_step_s=0.01)
