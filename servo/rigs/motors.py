"""Host side of the motor-controller link (docs/rig-protocol.md) over pyserial."""

from __future__ import annotations

import numpy as np

from servo.rigs import protocol as P
from servo.rigs.base import RigFault


class MotorLink:
    """Request/reply client: ``velocity(qdot)``, ``stop()``, ``query()``, ``ping()``.

    ``port`` is a device path or a pyserial URL. Each request waits for its reply (``timeout_s``);
    a closed port, ``max_errors`` consecutive failures or a motor-fault flag raise RigFault.
    """

    def __init__(self, port: str, baudrate: int = 115200, timeout_s: float = 0.2,
                 max_errors: int = 3, serial_factory=None):
        import serial  # pyserial

        factory = serial_factory or serial.serial_for_url
        try:
            self.ser = factory(port, baudrate=baudrate, timeout=timeout_s)
        except (serial.SerialException, OSError, ValueError) as e:
            raise RigFault(f"cannot open the motor controller at {port!r}: {e}") from e
        self._serial_error = (serial.SerialException, OSError)
        self.port = port
        self.seq = 0
        self.max_errors = int(max_errors)
        self.errors = 0
        self.q = np.zeros(3)
        self.flags = 0

    def _request(self, kind: str, *fields) -> P.Message:
        self.seq = (self.seq + 1) % P.SEQ_MOD
        seq = self.seq
        try:
            self.ser.write(P.encode(kind, seq, *fields))
            self.ser.flush()
            line = self.ser.readline()
        except self._serial_error as e:
            raise RigFault(f"serial link to {self.port} closed: {e}") from e
        if not line:
            return self._fail(f"no reply to {kind} {seq} within the timeout")
        try:
            msg = P.decode(line)
        except P.ProtocolError as e:
            return self._fail(str(e))
        if msg.kind == "E":
            return self._fail(f"controller error {' '.join(msg.fields)} for {kind} {seq}")
        if msg.seq != seq:
            return self._fail(f"reply sequence {msg.seq} != request {seq}")
        self.errors = 0
        return msg

    def _fail(self, why: str):
        self.errors += 1
        if self.errors >= self.max_errors:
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
            q, self.flags = P.parse_ack(msg)
            self.q = np.asarray(q)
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

    def query(self) -> np.ndarray:
        return self._ack(self._request("Q"))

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
