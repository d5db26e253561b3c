"""LumenDetector.update() without the network: preprocessing + post-processing of each
``postprocess`` path ("legacy" = the code before the speed work, benchmarks/legacy_detector.py;
"camera" = the default; "network"), interleaved, with the session replaced by one that returns a fixed probability map
(a soft disc, as a trained model gives). Isolates the part of update() that is not inference,
so machine load on the network does not hide it.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/detector_postprocess.py [--sizes 128 256]
        [--iters 300] [--camera 640x480] [--cv-threads 1]

Times are the calling thread's CPU time (OpenCV is set to ``--cv-threads`` threads, 1 by
default, so that its resize is counted in full). Writes benchmarks/results/detector_postprocess.json.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
import torch

from benchmarks.detector import make_folder
from benchmarks.detector_timing import FixedSession
from benchmarks.legacy_detector import make_detector
from lumenseg.data.toy import toy_frames
from lumenseg.models import build_model

RESULTS = Path(__file__).resolve().parent / "results" / "detector_postprocess.json"
PATHS = ("legacy", "camera", "network")


def soft_disc(size: int) -> np.ndarray:
    yy, xx = np.mgrid[0:size, 0:size]
    r2 = ((xx - 0.55 * size) ** 2 + (yy - 0.45 * size) ** 2) / (0.2 * size) ** 2
    return (1.0 / (1.0 + np.exp(4.0 * r2 - 4.0))).astype(np.float32)[None, None]


def bench(size: int, frames: list[np.ndarray], tmp: Path, iters: int) -> list[dict]:
    torch.manual_seed(0)
    folder = make_folder(build_model("sf").eval(), "sf", size, tmp / f"sf{size}")
    dets = {p: make_detector(folder, postprocess=p) for p in PATHS}
    for d in dets.values():
        d.session = FixedSession(soft_disc(size))
    ts = {p: [] for p in PATHS}
    lazy = []
    for i in range(-20, iters):  # 20 warm-up rounds: the FOV tracker learns over 8 frames
        for p, d in dets.items():
            c0 = time.thread_time()
            det = d.update(frames[i % len(frames)])
            dt = time.thread_time() - c0
            if i >= 0:
                ts[p].append(dt)
                if p == "network":
                    c0 = time.thread_time()
                    _ = det.mask
                    lazy.append(time.thread_time() - c0)
    base = float(np.median(ts["legacy"]))
    rows = []
    for p in PATHS:
        a = np.asarray(ts[p]) * 1000.0
        rows.append({"size": size, "postprocess": p, "p50_ms": float(np.median(a)),
                     "p10_ms": float(np.percentile(a, 10)), "p90_ms": float(np.percentile(a, 90)),
                     "x_vs_legacy": base * 1000.0 / float(np.median(a)), "n": len(a)})
    rows[-1]["lazy_mask_p50_ms"] = float(np.median(lazy) * 1000.0)
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[128, 256])
    ap.add_argument("--iters", type=int, default=300)
    ap.add_argument("--camera", default="640x480", help="camera frame WxH px")
    ap.add_argument("--cv-threads", type=int, default=1)
    ap.add_argument("--note", default="")
    ap.add_argument("--out", type=Path, default=RESULTS)
    a = ap.parse_args(argv)
    cv2.setNumThreads(a.cv_threads)
    cw, ch = (int(v) for v in a.camera.lower().split("x"))
    frames, _ = toy_frames(48, (ch, cw), np.random.default_rng(0))
    load0 = os.getloadavg()
    rows = []
    with tempfile.TemporaryDirectory(prefix="lumenseg-post-") as tmp:
        for size in a.sizes:
            rows += bench(size, frames, Path(tmp), a.iters)
    print("| input | postprocess | update() without inference p50 (ms) | x vs legacy |")
    print("|---|---|---|---|")
    for r in rows:
        extra = (f" (lazy mask when read: {r['lazy_mask_p50_ms']:.2f} ms)"
                 if "lazy_mask_p50_ms" in r else "")
        print(f"| {r['size']} | {r['postprocess']} | {r['p50_ms']:.2f}{extra} | "
              f"x{r['x_vs_legacy']:.2f} |")
    out = {"benchmark": "LumenDetector.update() with a fixed probability map (no inference)",
           "camera": [cw, ch], "iters": a.iters, "cv_threads": a.cv_threads,
           "cpu": platform.processor() or platform.machine(), "cpu_count": os.cpu_count(),
           "loadavg_start": load0, "loadavg_end": os.getloadavg(), "note": a.note, "rows": rows}
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
