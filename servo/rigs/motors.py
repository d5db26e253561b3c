"""Host side of the motor-controller link (docs/rig-protocol.md) over pyserial."""

from __future__ import annotations

import time
from collections import deque

import numpy as np

from servo.rigs import protocol as P
from servo.rigs.base import RigFault


class MotorLink:
    """Request/reply client: ``velocity(qdot)``, ``stop()``, ``query()``, ``ping()``.

    ``port`` is a device path or a pyserial URL. Each request waits for its reply (``timeout_s``);
    a closed port, ``max_errors`` consecutive failures (0: no limit, the caller decides, as
    HardwareRig does by time) or a motor-fault flag raise RigFault. A reply is checked on
    arrival: framing, checksum, sequence number (an older reply, e.g. a late one, is skipped),
    and finite encoders within ``max_abs_rev`` (motors) and ``stage_range_mm``; a failed request
    leaves ``last_ok`` False and ``last_error`` saying why. ``sent`` logs the last requests
    (time.monotonic, kind, fields) for fault-to-stop measurements.
    """

    def __init__(self, port: str, baudrate: int = 115200, timeout_s: float = 0.2,
                 max_errors: int = 3, serial_factory=None, max_abs_rev: float = 100.0,
                 stage_range_mm: tuple[float, float] = (-50.0, 400.0)):
        import serial  # pyserial

        factory = serial_factory or serial.serial_for_url
        try:
            self.ser = factory(port, baudrate=baudrate, timeout=timeout_s)
        except (serial.SerialException, OSError, ValueError) as e:
            raise RigFault(f"cannot open the motor controller at {port!r}: {e}") from e
        self._serial_error = (serial.SerialException, OSError)
        self.port = port
        self.timeout_s = float(timeout_s)
        self.seq = 0
        self.max_errors = int(max_errors)
        self.errors = 0
        self.q = np.zeros(3)
        self.flags = 0
        self.max_abs_rev = float(max_abs_rev)
        self.stage_range_mm = (float(stage_range_mm[0]), float(stage_range_mm[1]))
        self.last_ok = True
        self.last_error = ""
        self.sent: deque = deque(maxlen=4096)

    def _request(self, kind: str, *fields, timeout_s: float | None = None) -> P.Message:
        """One request and its reply, waiting ``timeout_s`` (at most, and by default, the link's)."""
        self.seq = (self.seq + 1) % P.SEQ_MOD
        seq = self.seq
        self.last_ok = False
        wait = self.timeout_s if timeout_s is None else min(float(timeout_s), self.timeout_s)
        try:
            self.sent.append((time.monotonic(), kind, fields))
            self.ser.write(P.encode(kind, seq, *fields))
            self.ser.flush()
            deadline = time.monotonic() + wait
            for k in range(4):   # skip replies to earlier requests (late ones), same deadline
                if k or wait != self.timeout_s:
                    self.ser.timeout = max(1e-3, deadline - time.monotonic())
                line = self.ser.readline()
                if k or wait != self.timeout_s:
                    self.ser.timeout = self.timeout_s
                if not line:
                    break
                try:
                    msg = P.decode(line)
                except P.ProtocolError as e:
                    return self._fail(str(e))
                if msg.seq == seq or not P.seq_newer(seq, msg.seq) or msg.kind == "E":
                    break
        except self._serial_error as e:
            raise RigFault(f"serial link to {self.port} closed: {e}") from e
        if not line:
            return self._fail(f"no reply to {kind} {seq} within the timeout")
        if msg.kind == "E":
            return self._fail(f"controller error {' '.join(msg.fields)} for {kind} {seq}")
        if msg.seq != seq:
            return self._fail(f"reply sequence {msg.seq} != request {seq}")
        self.errors, self.last_ok, self.last_error = 0, True, ""
        return msg

    def _fail(self, why: str):
        self.errors += 1
        self.last_ok, self.last_error = False, why
        if self.max_errors and self.errors >= self.max_errors:
            raise RigFault(f"motor controller: {why} ({self.errors} consecutive errors)")
        self._drain()
        return None

    def _drain(self) -> None:
        try:
            self.ser.reset_input_buffer()
        except self._serial_error:
            pass

    def _ack(self, msg: P.Message | None) -> np.ndarray:
        if msg is not None:
            try:
                q, flags = P.parse_ack(msg)
            except P.ProtocolError as e:
                self._fail(str(e))
                return self.q.copy()
            q = np.asarray(q, dtype=float)
            lo, hi = self.stage_range_mm
            if not np.all(np.isfinite(q)) or np.any(np.abs(q[:2]) > self.max_abs_rev) \
                    or not lo <= q[2] <= hi:
                self._fail(f"encoder readback {q.tolist()} is not finite or out of range "
                           f"(|q1|, |q2| <= {self.max_abs_rev} rev, q3 in [{lo}, {hi}] mm)")
                return self.q.copy()
            self.q, self.flags = q, flags
            if self.flags & P.FLAG_MOTOR_FAULT:
                raise RigFault(f"motor controller reports a motor fault (flags {self.flags:X})")
        return self.q.copy()

    def velocity(self, qdot) -> np.ndarray:
        """Send [rev/s, rev/s, mm/s]; returns the encoders [rev, rev, mm] of the reply."""
        v = np.asarray(qdot, dtype=float).reshape(3)
        if not np.all(np.isfinite(v)):
            raise ValueError(f"MotorLink.velocity: non-finite command {v}")
        return self._ack(self._request("V", *[float(x) for x in v]))

    def stop(self) -> np.ndarray:
        return self._ack(self._request("S"))

    def query(self, timeout_s: float | None = None) -> np.ndarray:
        """Read the encoders (``Q`` changes nothing); ``timeout_s``: a shorter reply wait."""
        return self._ack(self._request("Q", timeout_s=timeout_s))

    def ping(self) -> dict:
        msg = self._request("P")
        if msg is None or msg.kind != "I" or len(msg.fields) != 3:
            raise RigFault(f"motor controller at {self.port}: no valid identity reply")
        return {"name": msg.fields[0], "version": msg.fields[1], "watchdog_ms": int(msg.fields[2])}

    def set_watchdog(self, ms: int) -> None:
        self._request("W", int(ms))

    def close(self) -> None:
        try:
            self.ser.close()
        except self._serial_error:
            pass
