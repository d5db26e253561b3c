"""The protocol test vectors (tests/data/rig_protocol_vectors.json) against both implementations
of docs/rig-protocol.md: the Python emulator (servo/rigs/emulator.py) and the reference firmware's
protocol logic (firmware/motor_controller/protocol.c) compiled on the host, so they cannot drift."""

import json
import shutil
import subprocess
from pathlib import Path

import pytest

from servo.rigs import protocol as P
from servo.rigs.emulator import NAME, VERSION, ControllerEmulator, split_lines

ROOT = Path(__file__).resolve().parents[3]
VECTORS = json.loads((ROOT / "tests/data/rig_protocol_vectors.json").read_text())["sessions"]
FIRMWARE = ROOT / "firmware"
IDS = [s["name"] for s in VECTORS]


def check_session(session: dict, replies: list[list[bytes]], name: str, version: str) -> None:
    """Each step got exactly its expected reply (text before '*', valid checksum) or none."""
    for step, got in zip(session["steps"], replies, strict=True):
        want = step["reply"]
        where = f"{session['name']} t={step['t_ms']} ms send={step['send']!r}"
        if want is None:
            assert got == [], where
            continue
        assert len(got) == 1 and got[0].endswith(b"\n"), (where, got)
        body, ck = got[0].decode("ascii").rstrip("\n").rsplit("*", 1)
        assert ck == P.checksum(body), (where, got)
        assert body == want.format(name=name, version=version), where


class FakeClock:
    t = 0.0

    def __call__(self) -> float:
        return self.t


def run_emulator(session: dict) -> list[list[bytes]]:
    clock = FakeClock()
    emu = ControllerEmulator(watchdog_ms=session["watchdog_ms"], clock=clock)
    out = []
    for step in session["steps"]:
        clock.t = step["t_ms"] / 1000.0
        lines, rest = split_lines((step["send"] + "\n").encode("latin-1"))
        assert rest == b""
        out.append([r for r in map(emu.handle, lines) if r is not None])
    return out


@pytest.mark.parametrize("session", VECTORS, ids=IDS)
def test_vectors_emulator(session):
    check_session(session, run_emulator(session), NAME, VERSION)


@pytest.fixture(scope="module")
def harness(tmp_path_factory) -> Path:
    cc = shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
    if cc is None:
        pytest.skip("no C compiler (cc/gcc/clang) on PATH: the firmware's protocol logic is not "
                    "compiled here (Debian: apt-get install gcc)")
    exe = tmp_path_factory.mktemp("firmware") / "harness"
    fw = FIRMWARE / "motor_controller"
    subprocess.run([cc, "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O1",
                    f"-I{fw}", str(FIRMWARE / "host/harness.c"), str(fw / "protocol.c"),
                    "-lm", "-o", str(exe)], check=True, capture_output=True, timeout=60)
    return exe


def run_firmware(exe: Path, session: dict) -> tuple[list[list[bytes]], str, str]:
    cmds = [f"RESET {session['watchdog_ms']}"]
    cmds += [f"SEND {s['t_ms']} {(s['send'] + chr(10)).encode('latin-1').hex()}"
             for s in session["steps"]]
    res = subprocess.run([str(exe)], input="\n".join(cmds) + "\n", capture_output=True,
                         text=True, timeout=30, check=True)
    lines = res.stdout.splitlines()
    _, name, version = lines[0].split()
    out, cur = [], []
    for ln in lines[1:]:
        if ln == "END":
            out.append(cur)
            cur = []
        else:
            tag, hexed = ln.split()
            assert tag == "REPLY"
            cur.append(bytes.fromhex(hexed))
    return out, name, version


@pytest.mark.parametrize("session", VECTORS, ids=IDS)
def test_vectors_firmware(harness, session):
    replies, name, version = run_firmware(harness, session)
    assert name != NAME  # the firmware identifies itself (a dry run tells it from the emulator)
    check_session(session, replies, name, version)


def test_vectors_cover_every_request_and_reply():
    """The vectors exercise every request type, reply type, error code and status flag."""
    sends = [s["send"].split()[0] for v in VECTORS for s in v["steps"] if s["send"].strip()]
    replies = [s["reply"] for v in VECTORS for s in v["steps"] if s["reply"]]
    assert {"V", "S", "Q", "P", "W"} <= set(sends)
    assert {r.split()[0] for r in replies} == {"A", "I", "E"}
    assert {r.split()[-1] for r in replies if r[0] == "E"} == {"CKSUM", "SEQ", "ARGS", "CMD"}
    flags = {int(r.split()[-1], 16) for r in replies if r[0] == "A"}
    assert {P.FLAG_WATCHDOG, P.FLAG_STAGE_MIN, P.FLAG_STAGE_MAX} <= flags


def test_sketch_compiles_and_answers_on_serial(tmp_path):
    """motor_controller.ino builds against a stub of the Arduino API (firmware/host/arduino_stub.h)
    and answers requests on its serial port through protocol.c."""
    cc, cxx = shutil.which("cc") or shutil.which("gcc"), shutil.which("c++") or shutil.which("g++")
    if cc is None or cxx is None:
        pytest.skip("no C and C++ compilers (cc, c++) on PATH: the sketch is not compiled here "
                    "(Debian: apt-get install gcc g++)")
    fw, host = FIRMWARE / "motor_controller", FIRMWARE / "host"
    obj, exe = tmp_path / "protocol.o", tmp_path / "sketch"
    subprocess.run([cc, "-std=c99", "-c", "-Wall", "-Wextra", "-Werror", str(fw / "protocol.c"),
                    "-o", str(obj)], check=True, capture_output=True, timeout=60)
    subprocess.run([cxx, "-std=c++11", "-Wall", "-Wextra", "-Werror", f"-I{fw}", f"-I{host}",
                    "-include", str(host / "arduino_stub.h"), "-x", "c++",
                    str(fw / "motor_controller.ino"), str(host / "sketch_main.cpp"), "-x", "none",
                    str(obj), "-lm", "-o", str(exe)], check=True, capture_output=True, timeout=120)
    sent = P.encode("P", 1) + P.encode("V", 2, 0.1, 0.0, 1.0) + P.encode("V", 2, 0.0, 0.0, 0.0)
    res = subprocess.run([str(exe)], input=sent, capture_output=True, timeout=30, check=True)
    replies = [P.decode(ln) for ln in res.stdout.splitlines()]
    assert [(m.kind, m.seq) for m in replies] == [("I", 1), ("A", 2), ("E", 2)]
    assert replies[0].fields == ["lumenseg-fw", "1.0", "300"] and replies[2].fields == ["SEQ"]
