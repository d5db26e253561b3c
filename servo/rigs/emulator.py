"""An emulated motor controller speaking docs/rig-protocol.md (tests and dry runs, no hardware).

``ControllerEmulator.handle(line) -> reply`` is the firmware logic (velocity integration,
encoders, sequence checks, checksum errors, the watchdog); ``serve_pty()`` runs it on a
pseudo-terminal in a thread so the real serial client can be tested end to end.

Fault modes (``set_fault(mode)``, for tests and benchmarks/link_faults.py): ``silent`` (commands
are executed but never answered), ``dead`` (nothing is executed or answered), ``late`` (replies
``late_s`` late), ``garbage`` (a non-protocol line), ``bad_checksum``, ``error`` (E replies),
``nan_encoders`` (A replies with NaN encoders and a valid checksum), ``stall`` (a motor does not
move; replies stay valid). ``commands`` logs every executed command (t, kind, velocities).
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable

import numpy as np

from servo.rigs import protocol as P

NAME, VERSION = "lumenseg-emu", "1.0"
FAULT_MODES = ("silent", "dead", "late", "garbage", "bad_checksum", "error", "nan_encoders",
               "stall")


class ControllerEmulator:
    """Firmware model: V sets velocities (clipped to limits), S stops, Q reads encoders."""

    def __init__(self, watchdog_ms: int = 300, qdot_max=(0.5, 0.5, 5.0),
                 stage_range_mm=(0.0, 200.0), clock: Callable[[], float] = time.monotonic):
        self.watchdog_s = watchdog_ms / 1000.0
        self.qdot_max = np.asarray(qdot_max, dtype=float)
        self.stage_range = stage_range_mm
        self.clock = clock
        self.q = np.zeros(3)
        self.qdot = np.zeros(3)
        self.flags = 0
        self.last_seq: int | None = None
        self.t_last_cmd = clock()
        self.t_sim = clock()
        self.stall_motor: int | None = None   # fault injection
        self.fault: str | None = None
        self.t_fault: float | None = None
        self.late_s = 0.3
        self.commands: list[tuple[float, str, tuple]] = []   # executed V/S: (t, kind, qdot)
        self.lock = threading.Lock()

    def set_fault(self, mode: str | None, late_s: float = 0.3, motor: int = 0) -> None:
        """Start fault ``mode`` (one of FAULT_MODES) now; None clears it."""
        if mode is not None and mode not in FAULT_MODES:
            raise ValueError(f"emulator fault: expected one of {FAULT_MODES}, got {mode!r}")
        with self.lock:
            self.fault, self.t_fault, self.late_s = mode, self.clock(), float(late_s)
            self.stall_motor = motor if mode == "stall" else None

    def first_zero_after(self, t: float) -> float | None:
        """Time of the first executed zero-velocity command (S or V 0 0 0) at or after ``t``."""
        for tc, _kind, v in self.commands:
            if tc >= t and not any(v):
                return tc
        return None

    def advance(self) -> None:
        """Integrate the velocities up to now; trip the watchdog when commands stopped."""
        now = self.clock()
        if self.qdot.any() and now - self.t_last_cmd > self.watchdog_s:
            t_trip = self.t_last_cmd + self.watchdog_s
            self._integrate(max(0.0, t_trip - self.t_sim))
            self.t_sim = max(self.t_sim, t_trip)
            self.qdot[:] = 0.0
            self.flags |= P.FLAG_WATCHDOG
        self._integrate(now - self.t_sim)
        self.t_sim = now

    def _integrate(self, dt: float) -> None:
        if dt <= 0:
            return
        self._advance(self._motor_velocity(), dt)
        self._limit_stage()

    def _motor_velocity(self) -> np.ndarray:
        """The commanded velocity as the motors run it (a stalled motor does not move)."""
        v = self.qdot.copy()
        if self.stall_motor is not None:
            v[self.stall_motor] = 0.0
        return v

    def _limit_stage(self) -> None:
        """Clamp the stage to its range and set the limit-switch flags."""
        lo, hi = self.stage_range
        self.flags &= ~(P.FLAG_STAGE_MIN | P.FLAG_STAGE_MAX)
        if self.q[2] <= lo + 1e-9:
            self.q[2], self.flags = lo, self.flags | P.FLAG_STAGE_MIN
        elif self.q[2] >= hi - 1e-9:
            self.q[2], self.flags = hi, self.flags | P.FLAG_STAGE_MAX

    def _advance(self, v: np.ndarray, dt: float) -> None:
        """Move the joints at velocity ``v`` (rev/s, rev/s, mm/s) for ``dt`` s (ideal motors)."""
        self.q += v * dt

    def _ack(self, seq: int) -> bytes:
        if self.fault == "nan_encoders":
            return P.encode("A", seq, "nan", "nan", "nan", f"{self.flags:X}")
        return P.encode("A", seq, *[float(x) for x in self.q], f"{self.flags:X}")

    def handle(self, line: bytes) -> bytes | None:
        """One request line -> one reply line (None: no reply, in the silent/dead modes)."""
        with self.lock:
            if self.fault == "dead":
                self.advance()
                return None
            reply = self._handle(line)
            if self.fault == "silent":
                return None
            if self.fault == "garbage":
                return b"\x7f#@!garbage \xff\n"
            if self.fault == "bad_checksum":
                body = reply.decode("ascii").rsplit("*", 1)[0]
                bad = f"{(int(P.checksum(body), 16) ^ 0x5A):02X}"
                return f"{body}*{bad}\n".encode("ascii")
            if self.fault == "error":
                return P.encode("E", P.decode(reply).seq, "FAULT")
            return reply

    def _handle(self, line: bytes) -> bytes:
        self.advance()
        try:
            msg = P.decode(line)
        except P.ProtocolError:
            return P.encode("E", 0, "CKSUM")
        if msg.kind in ("V", "S") and not P.seq_newer(msg.seq, self.last_seq):
            return P.encode("E", msg.seq, "SEQ")
        if msg.kind == "V":
            if len(msg.fields) != 3:
                return P.encode("E", msg.seq, "ARGS")
            try:
                v = np.array([float(x) for x in msg.fields])
            except ValueError:
                return P.encode("E", msg.seq, "ARGS")
            if not np.all(np.isfinite(v)):
                return P.encode("E", msg.seq, "ARGS")
            self.qdot = np.clip(v, -self.qdot_max, self.qdot_max)
            self.commands.append((self.clock(), "V", tuple(float(x) for x in self.qdot)))
        elif msg.kind == "S":
            self.qdot[:] = 0.0
            self.commands.append((self.clock(), "S", (0.0, 0.0, 0.0)))
        elif msg.kind == "Q":
            return self._ack(msg.seq)
        elif msg.kind == "P":
            return P.encode("I", msg.seq, NAME, VERSION, round(self.watchdog_s * 1000))
        elif msg.kind == "W":
            try:
                self.watchdog_s = max(0.05, int(msg.fields[0]) / 1000.0)
            except (IndexError, ValueError):
                return P.encode("E", msg.seq, "ARGS")
            return P.encode("I", msg.seq, NAME, VERSION, round(self.watchdog_s * 1000))
        else:
            return P.encode("E", msg.seq, "CMD")
        self.last_seq = msg.seq
        self.t_last_cmd = self.clock()
        if msg.kind == "V":
            self.flags &= ~P.FLAG_WATCHDOG
        return self._ack(msg.seq)


def split_lines(buf: bytes) -> tuple[list[bytes], bytes]:
    """The complete request lines in ``buf`` (blank ones dropped) and the incomplete rest: the
    framing of docs/rig-protocol.md, as firmware/motor_controller/protocol.c does it."""
    *lines, rest = buf.split(b"\n")
    return [ln for ln in lines if ln.strip()], rest


class PtyServer:
    """Runs an emulator on a pseudo-terminal; ``port`` is the device path for pyserial."""

    def __init__(self, emulator: ControllerEmulator):
        self.emu = emulator
        self.master, slave = os.openpty()
        self.port = os.ttyname(slave)
        self._slave = slave
        import tty

        tty.setraw(slave)
        self._stop = threading.Event()
        self._timers: list[threading.Timer] = []   # the "late" fault's pending replies
        self.thread = threading.Thread(target=self._serve, daemon=True, name="firmware-pty")
        self.thread.start()

    def _serve(self) -> None:
        import select

        buf = b""
        while not self._stop.is_set():
            r, _, _ = select.select([self.master], [], [], 0.02)
            if not r:
                with self.emu.lock:
                    self.emu.advance()    # the watchdog runs without traffic too
                continue
            try:
                data = os.read(self.master, 1024)
            except OSError:
                break
            lines, buf = split_lines(buf + data)
            for line in lines:
                reply = self.emu.handle(line)
                if reply is None:
                    continue
                if self.emu.fault == "late":
                    timer = threading.Timer(self.emu.late_s, self._write, (reply,))
                    self._timers = [t for t in self._timers if t.is_alive()] + [timer]
                    timer.start()
                    continue
                if not self._write(reply):
                    return

    def _write(self, data: bytes) -> bool:
        if self._stop.is_set():  # a late reply due after close: never written (the fd may be reused)
            return False
        try:
            os.write(self.master, data)
            return True
        except OSError:
            return False

    def close(self) -> None:
        """Stop serving and close both ends (the host then sees the link closing)."""
        self._stop.set()
        for t in self._timers:
            t.cancel()
        self.thread.join(timeout=1.0)
        for fd in (self.master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass
