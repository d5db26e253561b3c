"""Time from a fault to the first zero-velocity command, per fault, on the hardware code path.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/link_faults.py [--trials 5] [--timeout 0.2]

The servo loop (10 Hz) drives HardwareRig: a fake camera and the firmware emulator
(servo/rigs/emulator.py) on a pseudo-terminal, spoken to by the real serial client. The
detector always sees the lumen right of centre, so every tick commands a non-zero velocity. A
timer thread starts the fault at a random phase of the control period, 0.5 s into the run. Per
fault and trial it records (time.monotonic, s, relative to the fault start):

- ``host_zero_s``: the host sends its first zero command (S, or V 0 0 0),
- ``motors_zero_s``: the controller executes a zero command (None when it executes nothing:
  then the firmware watchdog, ``watchdog_ms``, stops the motors),
- ``abort_s``: the loop ends in ABORT (link_timeout_s, the stall window or the signal).

Writes benchmarks/results/link_faults.json (or --out).
"""

from __future__ import annotations

import argparse
import os
import platform
import signal
import statistics
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from deploy.detector import Detection
from deploy.plumbing.fileio import write_json_atomic
from servo.control.law import ControlConfig
from servo.loop import signals
from servo.loop.servo_loop import ServoLoop
from servo.loop.types import LoopConfig
from servo.rigs import protocol as P
from servo.rigs.camera import CameraThread, PatternCapture
from servo.rigs.emulator import ControllerEmulator, PtyServer
from servo.rigs.hardware import LINK_TIMEOUT_S, HardwareRig
from servo.rigs.motors import MotorLink

RESULTS = Path(__file__).resolve().parent / "results" / "link_faults.json"
RATE_HZ = 10.0
T_FAULT = 0.5


def _capture(source):
    return PatternCapture(source, period_s=0.01)  # a 100 fps camera


class Right:
    def update(self, frame):
        return Detection(True, (50.0, 24.0), (50.0, 24.0), None, 0.1, 0.0)


def _inject(mode: str, emu: ControllerEmulator) -> None:
    if mode == "motor_fault_flag":
        with emu.lock:
            emu.flags |= P.FLAG_MOTOR_FAULT
            emu.t_fault = emu.clock()
    elif mode.startswith("SIG"):
        emu.t_fault = emu.clock()
        os.kill(os.getpid(), getattr(signal, mode))
    elif mode == "late":
        emu.set_fault("late", late_s=0.3)
    else:
        emu.set_fault(mode)


def trial(mode: str, timeout_s: float, rng: np.random.Generator) -> dict:
    signals.reset()
    emu = ControllerEmulator(watchdog_ms=300)
    srv = PtyServer(emu)
    ml = MotorLink(srv.port, timeout_s=timeout_s)
    rig = HardwareRig(CameraThread(0, capture_factory=_capture), ml, link_timeout_s=LINK_TIMEOUT_S)
    t_fault = {}
    delay = T_FAULT + float(rng.uniform(0, 1.0 / RATE_HZ))

    def fire():
        t_fault["t"] = time.monotonic()
        _inject(mode, emu)

    if mode.startswith("SIG"):
        # signals are delivered to the main thread: raise it from there, at the same phase
        class Det(Right):
            def update(self, frame):
                if "t" not in t_fault and time.monotonic() - t0 >= delay:
                    fire()
                return super().update(frame)
        det, timer = Det(), None
    else:
        det, timer = Right(), threading.Timer(delay, fire)
    with tempfile.TemporaryDirectory() as d:
        loop = ServoLoop(rig, det, ControlConfig(), LoopConfig(rate_hz=RATE_HZ, max_time_s=6.0),
                         telemetry_path=Path(d) / "t.csv", J=np.eye(2) * -100.0)
        t0 = time.monotonic()
        if timer is not None:
            timer.start()
        res = loop.run()
        t_end = time.monotonic()
    rig.camera.close()
    ml.close()
    time.sleep(0.4)
    emu.advance()
    srv.close()
    tf = t_fault["t"]
    host = next((t for t, k, f in ml.sent if t >= tf and (k == "S" or (k == "V" and not any(f)))),
                None)
    motors = emu.first_zero_after(tf)
    signals.reset()
    return {"host_zero_s": None if host is None else host - tf,
            "motors_zero_s": None if motors is None else motors - tf,
            "watchdog_tripped": bool(emu.flags & P.FLAG_WATCHDOG),
            "abort_s": t_end - tf, "outcome": res.state.value, "reason": res.reason}


def _stats(xs: list) -> dict:
    v = [x for x in xs if x is not None]
    if not v:
        return {"median": None, "max": None, "n": 0}
    return {"median": round(statistics.median(v), 4), "max": round(max(v), 4), "n": len(v)}


MODES = ["silent", "dead", "late", "garbage", "bad_checksum", "error", "nan_encoders",
         "motor_fault_flag", "stall", "SIGTERM", "SIGHUP", "SIGINT"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=5)
    ap.add_argument("--timeout", type=float, default=0.2, help="rig.motors.timeout_s (s)")
    ap.add_argument("--modes", nargs="*", default=MODES)
    ap.add_argument("--out", type=Path, default=RESULTS, help="JSON to write")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    out = {"when": time.strftime("%Y-%m-%d %H:%M:%S %Z"), "machine": platform.node(),
           "cpu": platform.processor() or platform.machine(), "rate_hz": RATE_HZ,
           "reply_timeout_s": args.timeout, "link_timeout_s": LINK_TIMEOUT_S,
           "watchdog_ms": 300, "trials": args.trials, "faults": {}}
    for mode in args.modes:
        rows = [trial(mode, args.timeout, rng) for _ in range(args.trials)]
        out["faults"][mode] = {
            "host_zero_s": _stats([r["host_zero_s"] for r in rows]),
            "motors_zero_s": _stats([r["motors_zero_s"] for r in rows]),
            "abort_s": _stats([r["abort_s"] for r in rows]),
            "watchdog_tripped": sum(r["watchdog_tripped"] for r in rows),
            "reasons": sorted({r["reason"] for r in rows}),
        }
        f = out["faults"][mode]
        print(f"{mode:18s} host zero {f['host_zero_s']}  motors zero {f['motors_zero_s']}  "
              f"abort {f['abort_s']['median']} s  {f['reasons'][0][:60]}", flush=True)
    write_json_atomic(args.out, out, sort_keys=False)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
