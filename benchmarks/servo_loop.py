"""Real-time factor of the servo loop, its per-step time split, and its tick period.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/servo_loop.py [--model MODEL_DIR] [--path A]
        [--rig sim|hil] [--rate HZ] [--max-time S]

One navigation trial (path A by default, opening -> goal plane, default sim rig: 320x240 camera,
10 Hz) steered by the oracle detector, so the trajectory does not depend on a trained network.
With --model (an export folder) the control uses that network instead; without it an untrained
ensemble (random init, 256x256, exported like lumenseg-export does) runs as a shadow detector on
every frame, so its cost is in the split. Split per control step: render (camera frame),
detect (oracle moments + ONNX), physics (world stepping), control (the rest of the tick; sim
only: on the HIL bench rendering and physics run in the emulator's threads).

Per tick (issue 29): ``tick_period_ms`` (between tick starts on the rig's clock: simulated time
on the sim rig, the bench clock (real time) on the HIL rig) and ``tick_work_ms`` (wall time from
the frame read to the command sent), p50/p95/p99/max, ``tick_process_cpu_ms`` (the process's
CPU time over the same span, every thread: what the tick costs without other jobs' load, the
emulator's threads included on the HIL rig); ``overruns``: ticks whose work took longer
than the period (the next tick starts late) and periods over 1.5x the nominal one (a slot
missed). ``--rig hil`` runs the real HardwareRig code path against the emulated devices in real
time on the same cores (``--max-time``: bench seconds, then the run ends DONE).
Writes benchmarks/results/servo_loop.json (or --out).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

import servo.loop.run as servo_run
from deploy import LumenDetector
from deploy.plumbing.config import CONFIG_DIR, plain_config
from deploy.plumbing.fileio import write_json_atomic
from servo.loop.detection import OracleDetector
from servo.loop.run import build_rig, run_loop
from servo.loop.telemetry import read_telemetry

RESULTS = Path(__file__).resolve().parent / "results" / "servo_loop.json"


class Timed:
    """Accumulates the wall time of calls to ``fn`` under ``key``."""

    def __init__(self, fn, acc: dict, key: str):
        self.fn, self.acc, self.key = fn, acc, key

    def __call__(self, *a, **k):
        t0 = time.perf_counter()
        try:
            return self.fn(*a, **k)
        finally:
            self.acc[self.key] = self.acc.get(self.key, 0.0) + time.perf_counter() - t0


def untrained_ensemble(folder: Path, size: int = 256) -> Path:
    import torch

    from lumenseg.export.export import export_onnx
    from lumenseg.export.folder import build_manifest, onnx_opset, save_onnx, write_manifest
    from lumenseg.models import build_model

    torch.manual_seed(0)
    model = build_model("ensemble").eval()
    folder.mkdir(parents=True, exist_ok=True)
    proto = export_onnx(model, folder / "raw.onnx", 3, (size, size))
    m = build_manifest(T=3, height=size, width=size, model_kind="ensemble", opset=onnx_opset(proto),
                       source_run="benchmark (random init)", precision="fp32")
    save_onnx(proto, folder / "model.onnx", m)
    (folder / "raw.onnx").unlink()
    write_manifest(folder, m)
    return folder


def time_ticks(rig, ticks: dict) -> None:
    """Record each tick's work (s, wall): from ``rig.read_frame`` (a tick's first call) to the
    ``rig.command`` that ends it (reads without a command, e.g. the start-up rate check, drop)."""
    read, command = rig.read_frame, rig.command
    ticks.setdefault("cpu", [])

    def timed_read(*a, **k):
        ticks["start"] = (time.perf_counter(), time.process_time())
        return read(*a, **k)

    def timed_command(*a, **k):
        out = command(*a, **k)
        if ticks["start"] is not None:
            ticks["work"].append(time.perf_counter() - ticks["start"][0])
            ticks["cpu"].append(time.process_time() - ticks["start"][1])
            ticks["start"] = None
        return out

    rig.read_frame, rig.command = timed_read, timed_command


def detector_cost(detector, frame: np.ndarray, n: int = 30) -> dict:
    """``detector.update`` on one frame ``n`` times (after 3 warm-up calls): wall and process
    CPU time (ms; the CPU time counts every thread, so it is what the update costs without other
    jobs' load). The detector is reset afterwards."""
    for _ in range(3):
        detector.update(frame)
    wall, cpu = [], []
    for _ in range(n):
        t0, c0 = time.perf_counter(), time.process_time()
        detector.update(frame)
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    if hasattr(detector, "reset"):
        detector.reset()
    return {"wall_ms": _pcts(np.asarray(wall)), "process_cpu_ms": _pcts(np.asarray(cpu))}


def thread_cpu_s(task_dir: Path = Path("/proc/self/task"), names: dict | None = None) -> dict:
    """CPU time (s, user + system) used so far by each thread of this process, summed by name:
    the Python thread's name where ``names`` (native id -> name) has it, else the kernel's
    (``comm``: e.g. the runtimes' worker threads). Empty where /proc is missing."""
    names = {t.native_id: t.name for t in threading.enumerate()} if names is None else names
    out: dict = {}
    for d in sorted(task_dir.glob("[0-9]*")) if task_dir.is_dir() else []:
        try:
            stat = (d / "stat").read_text()
        except OSError:  # the thread ended meanwhile
            continue
        name = names.get(int(d.name), stat[stat.index("(") + 1:stat.rindex(")")])
        out[name] = out.get(name, 0.0) + _stat_cpu_s(stat)
    return out


def _stat_cpu_s(stat: str) -> float:
    """utime + stime (s) of a /proc/.../stat line (the fields after the ``(comm)``)."""
    rest = stat[stat.rindex(")") + 2:].split()
    tick = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100
    return (int(rest[11]) + int(rest[12])) / tick


def process_cpu_s(stat_path: Path, name: str) -> dict:
    """{name: CPU time (s)} of the process whose /proc stat file is ``stat_path`` ({} if gone)."""
    try:
        return {name: _stat_cpu_s(stat_path.read_text())}
    except (OSError, ValueError):
        return {}


def _pcts(x_s: np.ndarray) -> dict:
    if x_s.size == 0:
        return {}
    p = np.percentile(1000.0 * x_s, [50, 95, 99])
    return {"p50": float(p[0]), "p95": float(p[1]), "p99": float(p[2]),
            "max": float(1000.0 * x_s.max()), "n": int(x_s.size)}


def frame_stats(tele: dict) -> dict:
    """Of a run's telemetry (the last row, the end, left out): how many ticks had a new camera
    frame (the loop runs the detector only on those) and the age (ms) of the frame each tick
    used (tick time - the frame's delivery time on the rig's clock)."""
    fresh = np.asarray([v in (1.0, "True", "true") for v in tele.get("fresh", [])[:-1]])
    age = np.asarray(tele.get("frame_age_s", [])[:-1], dtype=float)
    age = age[np.isfinite(age)]
    return {"ticks": int(fresh.size), "fresh": int(fresh.sum()),
            "frame_age_ms": _pcts(age)}


def tick_stats(t_rig: np.ndarray, work_s: np.ndarray, period_s: float,
               cpu_s: np.ndarray | None = None) -> dict:
    """Tick period (between tick starts, rig clock) and tick work (wall) percentiles (ms), the
    process CPU time used during each tick's work (all its threads: on a shared machine, what
    the tick would cost with the cores to itself), and the overruns: work longer than the
    period, periods over 1.5x the nominal one."""
    periods = np.diff(t_rig)
    return {"period_nominal_ms": 1000.0 * period_s, "tick_period_ms": _pcts(periods),
            "tick_work_ms": _pcts(work_s),
            "tick_process_cpu_ms": _pcts(np.asarray([] if cpu_s is None else cpu_s)),
            "overruns": {"work_over_period": int(np.sum(work_s > period_s)),
                         "period_over_1.5x": int(np.sum(periods > 1.5 * period_s))}}


def main(argv: list[str] | None = None) -> int:
    from hydra import compose, initialize_config_dir

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--model", type=Path, default=None, help="export folder to steer with")
    p.add_argument("--path", default="A")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--size", type=int, default=256, help="input size of the untrained ensemble")
    p.add_argument("--rig", choices=("sim", "hil"), default="sim")
    p.add_argument("--rate", type=float, default=None, help="loop.rate_hz (default: the config's)")
    p.add_argument("--max-time", type=float, default=None, help="loop.max_time_s, then DONE")
    p.add_argument("--overrides", nargs="*", default=[], help="extra servo config overrides")
    p.add_argument("--out", type=Path, default=RESULTS)
    p.add_argument("--label", default=None, help="a name for this run in the JSON (e.g. the code "
                   "version); runs are replaced by key, the label part of it")
    a = p.parse_args(argv)
    extra = [f"rig={a.rig}"]
    if a.rate is not None:
        extra.append(f"loop.rate_hz={a.rate:g}")
    if a.max_time is not None:
        extra += [f"loop.max_time_s={a.max_time:g}", "loop.on_timeout=done"]
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose("servo", overrides=["detector=oracle", f"phantom_id={a.path}", *extra,
                                          *a.overrides])
    plain = plain_config(cfg)
    acc: dict = {}
    ticks: dict = {"start": None, "work": []}
    rate_check: dict = {}
    check = servo_run.check_detector_rate

    def measured_check(rig, detector, rate_hz, *x, **k):  # measure the loop even where refused
        try:
            p90 = check(rig, detector, rate_hz, *x, **k)
            rate_check.update(p90_ms=None if p90 is None else 1000.0 * p90, refused=None)
        except ValueError as e:
            rate_check.update(refused=str(e))

    servo_run.check_detector_rate = measured_check
    with tempfile.TemporaryDirectory(prefix="lumenseg-servo-bench-") as tmp:
        model_dir = a.model or untrained_ensemble(Path(tmp) / "ensemble", a.size)
        onnx = LumenDetector(model_dir, threads=a.threads)
        rig = build_rig(plain, a.path, 0)
        frame = None
        for _ in range(500):   # the HIL camera thread delivers its first frame after a moment
            frame = rig.read_frame()[1]
            if frame is not None:
                break
            time.sleep(0.01)
        cost = detector_cost(onnx, frame) if frame is not None else {}
        time_ticks(rig, ticks)
        if a.rig == "sim":
            rig.read_frame = Timed(rig.read_frame, acc, "render")
            rig.clock._advance = Timed(rig.clock._advance, acc, "physics")
        if a.model is None:
            oracle = OracleDetector(rig.ground_truth_mask)

            class Shadow:  # steer with the oracle, pay for the network on every frame
                def update(self, frame):
                    onnx.update(frame)
                    return oracle.update(frame)

            det = Shadow()
        else:
            det = onnx
        det.update = Timed(det.update, acc, "detect")
        t0 = time.perf_counter()
        proc = getattr(getattr(getattr(rig, "bench", {}).get("capture"), "make_frame", None),
                       "proc", None)   # HIL, rig.camera_render=process: the render process
        child = Path(f"/proc/{proc.pid}/stat") if proc is not None else None
        cpu0 = thread_cpu_s() | (process_cpu_s(child, "render-process") if child else {})
        try:
            res = run_loop(plain, rig, Path(tmp) / "telemetry.csv", 0, detector=det)
        finally:
            cpu1 = thread_cpu_s() | (process_cpu_s(child, "render-process") if child else {})
            # before close(): the emulator's threads end there
            if callable(getattr(rig, "close", None)):
                rig.close()
        wall = time.perf_counter() - t0
        tele = read_telemetry(Path(tmp) / "telemetry.csv")
        t_rig = tele["t"][:-1]  # the last row: the end
        frames = frame_stats(tele)
    steps = max(res.steps - 1, 1)
    split = {k: 1000.0 * v / steps for k, v in acc.items()}
    if a.rig == "sim":
        split["control"] = 1000.0 * wall / steps - sum(split.values())
    period_s = 1.0 / float(plain["loop"]["rate_hz"])
    out = {"label": a.label, "date_utc": time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime()),
           "path": a.path, "outcome": res.state.value, "reason": res.reason,
           "steering": "model" if a.model else "oracle (untrained ensemble as shadow detector)",
           "model": str(a.model) if a.model else f"ensemble {a.size}x{a.size} random init",
           "camera": list(rig.frame_wh), "rate_hz": plain["loop"]["rate_hz"],
           "sim_time_s": res.t_end, "wall_time_s": wall, "realtime_factor": res.t_end / wall,
           "steps": res.steps, "per_step_ms": split, "threads": a.threads, "rig": a.rig,
           "thread_cpu_share": {k: (v - cpu0.get(k, 0.0)) / wall for k, v in cpu1.items()
                                if v - cpu0.get(k, 0.0) > 0},   # cores used per thread during the loop
           "frames": frames,   # ticks with a new frame (the others run no detection), its age
           "camera_render": plain["rig"].get("camera_render"),   # HIL: process | thread
           "camera_late_frames": getattr(getattr(rig, "bench", {}).get("capture"), "late", None),
           "rate_check": rate_check,   # servo/loop/rate.py's start-up check (real-time rigs)
           "detector_update": cost,    # the network alone on a camera frame of the rig
           **tick_stats(np.asarray(t_rig, dtype=float), np.asarray(ticks["work"]), period_s,
                        np.asarray(ticks["cpu"])),
           "machine": {"cpu_count": os.cpu_count(), "platform": platform.platform(),
                       "loadavg": os.getloadavg()}}
    runs = json.loads(a.out.read_text()).get("runs", []) if a.out.is_file() else []
    def key(r: dict) -> tuple:
        return (r["model"], r["path"], tuple(r["camera"]), r["threads"], r.get("rig", "sim"),
                r["rate_hz"], r.get("camera_render"), r.get("label"))

    runs = [r for r in runs if key(r) != key(out)]
    write_json_atomic(a.out, {"runs": runs + [out]}, sort_keys=False)
    print(json.dumps(out, indent=2))
    return 0 if res.state.value == "DONE" else 1


if __name__ == "__main__":
    raise SystemExit(main())
