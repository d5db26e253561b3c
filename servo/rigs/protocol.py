"""The motor-controller line protocol (docs/rig-protocol.md): framing, checksum, messages.

A line is ``<TYPE> <seq> [fields...]*<CK>\\n`` in ASCII, CK = XOR of every byte before '*',
two upper-case hex digits. seq is 0..65535 and wraps. Host -> controller: V (velocities),
S (stop), Q (query encoders), P (ping), W (watchdog timeout). Controller -> host: A (ack with
encoders and flags), I (identity), E (error).
"""

from __future__ import annotations

from dataclasses import dataclass

SEQ_MOD = 65536

# status flags in A replies (hex)
FLAG_WATCHDOG = 0x1     # the firmware watchdog stopped the motors since the last command
FLAG_STAGE_MIN = 0x2    # stage at its lower limit switch
FLAG_STAGE_MAX = 0x4    # stage at its upper limit switch
FLAG_MOTOR_FAULT = 0x8  # a motor driver reports a fault (over-current, encoder lost)


class ProtocolError(ValueError):
    """A malformed line, a bad checksum or an unexpected reply."""


def checksum(body: str) -> str:
    """XOR of the ASCII bytes of ``body`` as two upper-case hex digits."""
    c = 0
    for b in body.encode("ascii"):
        c ^= b
    return f"{c:02X}"


def encode(kind: str, seq: int, *fields) -> bytes:
    """One framed line: ``kind seq fields*CK\\n``; floats with 5 decimals."""
    parts = [kind, str(int(seq) % SEQ_MOD)]
    for f in fields:
        parts.append(f"{f:.5f}" if isinstance(f, float) else str(f))
    body = " ".join(parts)
    return f"{body}*{checksum(body)}\n".encode("ascii")


@dataclass
class Message:
    kind: str
    seq: int
    fields: list[str]


def decode(line: bytes | str) -> Message:
    """Parse and verify one line; ProtocolError names what is wrong."""
    if isinstance(line, bytes):
        try:
            line = line.decode("ascii")
        except UnicodeDecodeError as e:
            raise ProtocolError(f"non-ASCII line {line!r}") from e
    line = line.strip()
    if "*" not in line:
        raise ProtocolError(f"no checksum in line {line!r}")
    body, ck = line.rsplit("*", 1)
    if checksum(body) != ck.upper():
        raise ProtocolError(f"bad checksum in line {line!r}: expected {checksum(body)}")
    parts = body.split()
    if len(parts) < 2:
        raise ProtocolError(f"line {line!r}: expected '<TYPE> <seq> ...'")
    try:
        seq = int(parts[1])
    except ValueError as e:
        raise ProtocolError(f"line {line!r}: sequence number {parts[1]!r} is not an integer") from e
    if not 0 <= seq < SEQ_MOD:
        raise ProtocolError(f"line {line!r}: sequence number out of range")
    return Message(parts[0], seq, parts[2:])


def seq_newer(seq: int, last: int | None) -> bool:
    """True when ``seq`` comes after ``last`` (mod 2^16, within half the range)."""
    if last is None:
        return True
    d = (seq - last) % SEQ_MOD
    return 0 < d < SEQ_MOD // 2


def parse_ack(msg: Message) -> tuple[list[float], int]:
    """Encoders [rev, rev, mm] and flags from an A reply."""
    if msg.kind != "A" or len(msg.fields) != 4:
        raise ProtocolError(f"expected 'A seq q1 q2 q3 flags', got {msg.kind} {msg.fields}")
    try:
        return [float(x) for x in msg.fields[:3]], int(msg.fields[3], 16)
    except ValueError as e:
        raise ProtocolError(f"bad A fields {msg.fields}") from e
