"""The HIL bench's clock, world and emulated motor firmware (servo.rigs.hil builds the bench).

``ScaledClock``: bench time (``time_scale`` bench s per wall s). ``HilWorld``: the SimWorld stepped
on that clock with a pose history for the camera and tracker. ``SimFirmware``: the protocol
emulator (docs/rig-protocol.md) whose motors are the simulated robot's: the serial side replies at
once with the latest published encoders while a physics thread steps the world at ``dt_phys_s``
(docs/real-rig.md, "The HIL bench"). ``FirmwareServer``: its pseudo-terminal server.
"""

from __future__ import annotations

import sys
import threading
import time
from collections import deque

import numpy as np

from servo.rigs import protocol as P
from servo.rigs.emulator import ControllerEmulator, PtyServer


class ScaledClock:
    """Bench time (s) = ``speed`` x wall time since creation; a Clock and a callable."""

    def __init__(self, speed: float = 1.0):
        if not speed > 0:
            raise ValueError(f"rig.time_scale must be > 0, got {speed}")
        self.speed = float(speed)
        self._m0 = time.monotonic()

    def __call__(self) -> float:
        return (time.monotonic() - self._m0) * self.speed

    def now(self) -> float:
        return self()

    def sleep_until(self, t: float) -> None:
        dt = (t - self()) / self.speed
        if dt > 0:
            time.sleep(dt)


class HilWorld:
    """A SimWorld stepped on the bench clock, with a pose history for the camera and tracker."""

    def __init__(self, world, clock: ScaledClock, dt_phys_s: float = 0.02):
        self.world, self.clock, self.dt = world, clock, float(dt_phys_s)
        if not self.dt > 0:
            raise ValueError(f"rig.dt_phys_s must be > 0 s, got {dt_phys_s}")
        self.lock = threading.RLock()
        self.t = clock()
        self.poses: deque = deque(maxlen=4096)
        self._record()

    def _record(self) -> None:
        p, R = self.world.tip_pose()
        self.poses.append((self.t, p.copy(), R.copy()))

    def step_pieces(self, t_end: float, pieces) -> None:
        """Step the robot from the world's time to ``t_end`` through ``pieces`` [(dt s, qdot
        [rev/s, rev/s, mm/s])], one world step each (pieces under 1 ns are skipped)."""
        with self.lock:
            for dt, qdot in pieces:
                if dt > 1e-9:
                    self.world.step(qdot, dt)
            self.t = t_end
            self._record()

    def pose_at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Tip pose (world frame) at bench time t (the latest recorded at or before t)."""
        with self.lock:
            for tp, p, R in reversed(self.poses):
                if tp <= t + 1e-9:
                    return p, R
            return self.poses[0][1], self.poses[0][2]


class SimFirmware(ControllerEmulator):
    """The protocol emulator whose motors are the simulated robot's (encoders = robot.q).

    The serial side (``handle``, on the pty server's thread) only checks the watchdog, executes
    the request and replies with the latest published encoders and flags: it never waits for
    the physics. The physics thread (``start``/``stop``) steps the world every ``hw.dt`` of bench
    time with the velocities commanded over that step (``_vel``: the firmware's velocity over
    bench time, a new entry at each V/S, watchdog trip or stall fault), then publishes the
    encoders and the stage-limit flags. ``lag_s``: how old (bench s) the encoders were when
    published (the step's compute time, or more when the physics fell behind the bench clock);
    ``worst_lag_s`` its maximum. Behind by whole steps, the next step spans them, up to
    ``max_step_s`` (``rig.dt_phys_max_s``; the robot still sub-steps, commands still split it,
    the contact is solved once per piece), so an overloaded machine gets a coarser contact
    solve rather than an ever older robot; ``long_steps`` counts them. A failed physics step
    raises the MOTOR_FAULT flag (the host aborts) and stops the thread; ``error`` says why."""

    def __init__(self, hw: HilWorld, watchdog_ms: int = 300, qdot_max=(0.5, 0.5, 5.0),
                 stage_range_mm=(0.0, 200.0), max_step_s: float | None = None):
        super().__init__(watchdog_ms, qdot_max, stage_range_mm, clock=hw.clock)
        self.lock = threading.RLock()      # set_fault and handle take it around the base's
        self.hw = hw
        self.max_step_s = hw.dt if max_step_s is None else float(max_step_s)
        if not self.max_step_s >= hw.dt:
            raise ValueError(f"rig.dt_phys_max_s must be >= rig.dt_phys_s ({hw.dt} s), got "
                             f"{max_step_s}")
        self.long_steps = 0                # steps longer than dt: catching up after a lag
        self._vel: deque = deque([(hw.t, np.zeros(3))])
        self._publish(hw.world.robot.q.copy())
        self.lag_s = 0.0
        self.worst_lag_s = 0.0
        self.steps = 0
        self.step_wall_s = 0.0             # wall time spent stepping (s), all steps
        self.error: str | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    # -- serial side (the pty server's thread) --------------------------------------------------
    def advance(self) -> None:
        """The watchdog (bench clock): once no command came for watchdog_ms, zero velocities from
        the trip time on and the WATCHDOG flag. The motors move on the physics thread."""
        with self.lock:
            if self.qdot.any() and self.clock() - self.t_last_cmd > self.watchdog_s:
                self.qdot[:] = 0.0
                self.flags |= P.FLAG_WATCHDOG
                self._note_velocity(self.t_last_cmd + self.watchdog_s)

    def handle(self, line: bytes) -> bytes | None:
        with self.lock:
            reply = super().handle(line)
            self._note_velocity(self.clock())
        return reply

    def set_fault(self, mode: str | None, late_s: float = 0.3, motor: int = 0) -> None:
        with self.lock:
            self.advance()
            super().set_fault(mode, late_s, motor)
            self._note_velocity(self.t_fault)

    def _note_velocity(self, t: float) -> None:
        """The velocity the motors get from bench time ``t`` on (the stalled motor's zero), if
        it changed (under the lock)."""
        v = self._motor_velocity()
        t_last, v_last = self._vel[-1]
        if not np.array_equal(v, v_last):
            self._vel.append((max(float(t), t_last), v))

    def _publish(self, q: np.ndarray) -> None:
        """New encoders (under the lock) and the stage's limit switches (as the base's)."""
        self.q = q
        self._limit_stage()

    # -- physics side (its own thread) ----------------------------------------------------------
    def _pieces(self, t0: float, t1: float) -> list[tuple[float, np.ndarray]]:
        """[(dt, velocity)] covering [t0, t1] from the velocity timeline (under the lock); the
        entries before t0 but the one in force at t0 are dropped."""
        vel = self._vel
        while len(vel) > 1 and vel[1][0] <= t0:
            vel.popleft()
        out, ta, v = [], t0, vel[0][1]
        for tc, vc in list(vel)[1:]:
            if tc >= t1:
                break
            out.append((tc - ta, v))
            ta, v = tc, vc
        out.append((t1 - ta, v))
        return out

    def step_physics(self) -> None:
        """One physics step: the world from its time to + dt_phys_s, with the velocities
        commanded over it; then the encoders are published. (The thread's body; callable
        directly for a test.)"""
        hw = self.hw
        behind = int((self.clock() - hw.t) / hw.dt + 1e-9)      # whole steps due
        k = max(1, min(behind, int(self.max_step_s / hw.dt + 1e-9)))
        t_end = hw.t + k * hw.dt           # several steps' span in one when behind
        self.long_steps += k > 1
        with self.lock:
            self.advance()                 # the watchdog's trip, with or without traffic
            pieces = self._pieces(hw.t, t_end)
        w0 = time.perf_counter()
        hw.step_pieces(t_end, pieces)
        self.step_wall_s += time.perf_counter() - w0
        q = hw.world.robot.q.copy()
        with self.lock:
            self._publish(q)
        self.steps += 1
        self.lag_s = self.clock() - t_end
        self.worst_lag_s = max(self.worst_lag_s, self.lag_s)

    def _run(self) -> None:
        clock = self.clock
        while not self._stop.is_set():
            wait = (self.hw.t + self.hw.dt - clock()) / clock.speed
            if wait > 0:                   # the next step is not due yet (bench clock)
                self._stop.wait(wait)
                continue
            try:
                self.step_physics()
            except Exception as e:         # a motor driver fault, as the host sees one
                self.error = f"{type(e).__name__}: {e}"
                with self.lock:
                    self.flags |= P.FLAG_MOTOR_FAULT
                print(f"[servo] hil bench: the emulated physics failed ({self.error}); "
                      f"MOTOR_FAULT raised", file=sys.stderr, flush=True)
                return

    def start(self) -> None:
        """Start the physics thread (daemon)."""
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="hil-physics", daemon=True)
            self._thread.start()

    def stop(self) -> None:
        """Stop the physics thread (waits for the step in progress)."""
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=5.0)

    def stats(self) -> dict:
        """Physics steps so far, mean wall time per step (ms), worst encoder lag (bench s)."""
        n = max(self.steps, 1)
        return {"steps": self.steps, "long_steps": self.long_steps,
                "step_wall_ms": 1e3 * self.step_wall_s / n, "worst_lag_s": self.worst_lag_s,
                "error": self.error}


class FirmwareServer(PtyServer):
    """The pty server of the bench's firmware; closing it also stops the physics thread."""

    def close(self) -> None:
        try:
            super().close()
        finally:
            self.emu.stop()
