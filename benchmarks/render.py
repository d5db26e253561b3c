"""Frames/s of the simulated endoscope renderer (servo.world.render) on one core.

    .venv/bin/python benchmarks/render.py [--frames 60] [--repeats 3]

Poses: a camera trajectory through paper phantom B (servo.world.trajectory, seed 0: insertion with
wobble, tilt, roll and a wall approach), full render() (ray casting, shading, artefacts, mask,
centre). ``fps``: each frame's wall time is the minimum over ``repeats`` passes (the machine is
shared); ``fps_all_passes``: the mean wall time of all passes; ``fps_cpu_time``: from the process
CPU time (single thread, so what one idle core would take). The load average is recorded.
Also times the robot model (Robot.step over 0.1 s) and a SimWorld step+observe at 320x240.
Writes benchmarks/results/render.json. ``--look``: the same poses with the video-endoscope look
(servo/world/endoscope.py, the look drawn from configs/endoscope/default.yaml with ``--look-seed``,
realism, blood, defocus, motion blur and JPEG all on: the dearest frame) beside the plain shading;
writes benchmarks/results/render_look.json.
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[_v] = "1"

import argparse  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from deploy.plumbing.config import CONFIG_DIR  # noqa: E402
from deploy.plumbing.fileio import write_json_atomic  # noqa: E402
from servo.world.endoscope import draw_look, look_appearance  # noqa: E402
from servo.world.phantom import paper_phantom  # noqa: E402
from servo.world.render import Renderer  # noqa: E402
from servo.world.robot import Robot  # noqa: E402
from servo.world.trajectory import camera_trajectory  # noqa: E402
from servo.world.world import SimWorld  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results" / "render.json"
SIZES = [(128, 128), (256, 256), (320, 240)]


def _dear_look(seed: int):
    """The look of configs/endoscope/default.yaml for ``seed`` with every optional effect on."""
    from omegaconf import OmegaConf

    ranges = OmegaConf.to_container(OmegaConf.load(CONFIG_DIR / "endoscope" / "default.yaml"))
    lk = draw_look(ranges["look"], seed)
    for k, v in {"border": "octagon", "realism": True, "blood": 0.4, "defocus_prob": 1.0,
                 "motion_blur_prob": 1.0, "jpeg_prob": 1.0}.items():
        setattr(lk, k, v)
    return lk


def _time_renderer(w: int, h: int, poses, repeats: int, look=None) -> dict:
    if look is None:
        rd = Renderer(paper_phantom("B", seed=0), w, h)
    else:
        rd = Renderer(paper_phantom("B", seed=0, **look_appearance(look)), w, h,
                      fov_deg=look.fov_deg, mask_depth_mm=look.mask_depth_mm, border=look.border,
                      border_radius=look.border_radius, artefacts=False, look=look)
    rd.render(*poses[0])
    wall, cpu = [], []
    for _ in range(repeats):
        tw, tc = [], []
        for i, (p, r) in enumerate(poses):
            t0, c0 = time.perf_counter(), time.process_time()
            rd.render(p, r, seed=0, t=i)
            tw.append(time.perf_counter() - t0)
            tc.append(time.process_time() - c0)
        wall.append(tw)
        cpu.append(tc)
    a = np.asarray(wall) * 1000.0            # (repeats, frames) ms
    best = a.min(axis=0)                      # per frame: the least disturbed pass
    c = np.asarray(cpu).min(axis=0) * 1000.0
    return {"width": w, "height": h, "fps": float(1000.0 / best.mean()),
            "mean_ms": float(best.mean()), "p50_ms": float(np.median(best)),
            "p95_ms": float(np.percentile(best, 95)), "fps_all_passes": float(1000.0 / a.mean()),
            "fps_cpu_time": float(1000.0 / c.mean()), "frames": len(best), "repeats": repeats}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--look", action="store_true", help="plain vs the video-endoscope look")
    ap.add_argument("--look-seed", type=int, default=0)
    args = ap.parse_args()
    cv2.setNumThreads(1)
    ph = paper_phantom("B", seed=0)
    poses = camera_trajectory(ph, args.frames, np.random.default_rng([0, 17]))
    if args.look:
        _look_main(args, poses)
        return
    args.out = args.out or RESULTS
    rows = [_time_renderer(w, h, poses, args.repeats) for w, h in SIZES]
    rob = Robot(seed=0)
    t0 = time.perf_counter()
    for k in range(200):
        rob.step(np.array([0.2 * np.sin(k / 10), 0.1, 5.0]), 0.1)
    robot_ms = (time.perf_counter() - t0) / 200 * 1000.0
    world = SimWorld(ph, Robot(seed=0), Renderer(ph, 320, 240))
    t0 = time.perf_counter()
    for _ in range(100):
        world.step(np.array([0.01, 0.0, 2.0]), 0.1)
        world.observe()
    world_ms = (time.perf_counter() - t0) / 100 * 1000.0
    out = {"renderer": rows, "robot_step_0.1s_ms": robot_ms, "world_step_observe_320x240_ms":
           world_ms, "threads": 1, "machine": platform.processor() or platform.machine(),
           "python": platform.python_version(), "numpy": np.__version__, "cpu_count": os.cpu_count(),
           "load_average": list(os.getloadavg())}
    write_json_atomic(args.out, out, sort_keys=False)
    for r in rows:
        print(f"render {r['width']}x{r['height']}: {r['fps']:.1f} frames/s "
              f"(p50 {r['p50_ms']:.2f} ms, p95 {r['p95_ms']:.2f} ms; "
              f"CPU time {r['fps_cpu_time']:.1f} frames/s)")
    print(f"robot step (0.1 s): {robot_ms:.2f} ms; world step+observe 320x240: {world_ms:.2f} ms")
    print(f"wrote {args.out}")


def _look_main(args: argparse.Namespace, poses) -> None:
    look = _dear_look(args.look_seed)
    rows = []
    for w, h in SIZES:
        plain = _time_renderer(w, h, poses, args.repeats)
        endo = _time_renderer(w, h, poses, args.repeats, look)
        rows.append({"width": w, "height": h, "plain": plain, "look": endo,
                     "cost_ratio": plain["fps"] / endo["fps"]})
        print(f"render {w}x{h}: plain {plain['fps']:.1f} frames/s, look {endo['fps']:.1f} frames/s "
              f"(x{plain['fps'] / endo['fps']:.2f} the time; look p95 {endo['p95_ms']:.1f} ms)")
    out = args.out or RESULTS.with_name("render_look.json")
    write_json_atomic(out, {"renderer": rows, "look": look.as_dict(), "threads": 1,
                            "machine": platform.processor() or platform.machine(),
                            "cpu_count": os.cpu_count(), "load_average": list(os.getloadavg())},
                      sort_keys=False)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
