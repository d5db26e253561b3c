"""The field of view on realistic borders (deploy.fov, issue 26 part 1): cost, accuracy, and the
issue's reproduction. Writes benchmarks/results/fov_borders.json.

1. cost: ``fov_of_frame`` (one still, the whole detection) per frame size, one OpenCV thread,
   median of ``--iters`` calls; and the held tracker's per-frame cost (a video after learning);
2. accuracy on the synthetic borders of tests/helpers/fov_frames.py (ours: circle, octagon,
   rounded rectangle, bars, clipped circle, none x clean, noise, dither, JPEG, GIF, text/logo):
   FOV pixels more than 2 px outside the true FOV (must be 0) and the share of the FOV kept;
3. with ``--synth``: the issue's reproduction, ``lumenseg-synth out=X cases=6 frames=40
   seed=11``, case synth_003 (octagon border, haze, fluid spilling into the border) through
   ``models/reference``: per frame found / reason and lumen pixels more than 2 px outside the
   renderer's octagon (frames 25-26 show no lumen).

    python benchmarks/fov_borders.py [--synth] [--iters 30]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from deploy import LumenDetector
from deploy.fov.detect import fov_of_frame
from deploy.fov.shapes import scope_border
from deploy.fov.tracker import FovTracker
from deploy.sources import read_image
from tests.helpers.fov_frames import DEGRADATIONS, KINDS, frame

ROOT = Path(__file__).resolve().parents[1]

RESULTS = ROOT / "benchmarks" / "results" / "fov_borders.json"
SIZES = ((72, 96), (240, 320), (480, 640), (1080, 1920))


def outside(mask: np.ndarray, fov: np.ndarray, tol: int = 2) -> int:
    near = cv2.dilate(fov, np.ones((2 * tol + 1, 2 * tol + 1), np.uint8))
    return int(((mask > 0) & (near == 0)).sum())


def cost(iters: int) -> list[dict]:
    rows = []
    for shape in SIZES:
        img, _ = frame(shape, "octagon", "jpeg", seed=1)
        ts = []
        for _ in range(iters):
            t0 = time.perf_counter()
            fov_of_frame(img)
            ts.append(time.perf_counter() - t0)
        tr = FovTracker()
        for _ in range(tr.rule.frames):
            tr.current(img)
        held = []
        for _ in range(iters):
            t0 = time.perf_counter()
            tr.current(img)
            held.append(time.perf_counter() - t0)
        rows.append({"size": f"{shape[1]}x{shape[0]}", "still_p50_ms": 1e3 * float(np.median(ts)),
                     "still_min_ms": 1e3 * float(np.min(ts)),
                     "held_p50_ms": 1e3 * float(np.median(held))})
    return rows


def accuracy() -> list[dict]:
    rows = []
    for shape in SIZES:
        for kind in KINDS:
            for how in DEGRADATIONS:
                img, fov = frame(shape, kind, how, seed=11)
                est = fov_of_frame(img)
                rows.append({"size": f"{shape[1]}x{shape[0]}", "kind": kind, "degradation": how,
                             "outside_px": outside(est, fov),
                             "kept": round(float((est & fov).sum() / fov.sum()), 4)})
    return rows


def synth_repro(tmp: Path) -> dict:
    out = tmp / "synth"
    subprocess.run([sys.executable, "-c", "from lumenseg.cli import synth_main; synth_main()",
                    f"out={out}", "cases=6", "frames=40", "seed=11"], check=True, cwd=ROOT,
                   env={**os.environ, "PYTHONPATH": str(ROOT)}, stdout=subprocess.DEVNULL)

    case = json.loads((out / "synth_003" / "case.json").read_text())
    cam = case["camera"]
    det = LumenDetector("reference")
    frames = []
    for p in sorted((out / "synth_003" / "images").glob("*.png")):
        img = read_image(p)
        true = (~scope_border(img.shape[:2], cam["border"], cam["border_radius"])).astype(np.uint8)
        d = det.update(img)
        frames.append({"frame": int(p.stem), "found": d.found, "reason": d.reason,
                       "outside_px": outside(d.mask, true)})
    return {"command": "lumenseg-synth out=X cases=6 frames=40 seed=11; case synth_003, "
                       "models/reference", "border": cam, "frames": frames,
            "frames_25_26": [f for f in frames if f["frame"] in (25, 26)],
            "max_outside_px": max(f["outside_px"] for f in frames)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--iters", type=int, default=30)
    ap.add_argument("--synth", action="store_true", help="also run the issue's reproduction")
    ap.add_argument("--out", type=Path, default=RESULTS)
    a = ap.parse_args()
    cv2.setNumThreads(1)
    load0 = os.getloadavg()
    res = {"benchmark": "deploy.fov on realistic borders", "cv_threads": 1,
           "cpu": platform.processor() or platform.machine(), "cpu_count": os.cpu_count(),
           "date_utc": time.strftime("%Y-%m-%d %H:%M", time.gmtime()), "cost": cost(a.iters)}
    acc = accuracy()
    res["accuracy"] = {"frames": len(acc), "max_outside_px": max(r["outside_px"] for r in acc),
                       "min_kept": min(r["kept"] for r in acc if r["kind"] != "none"),
                       "rows": acc}
    if a.synth:
        with tempfile.TemporaryDirectory() as tmp:
            res["synth_repro"] = synth_repro(Path(tmp))
    res["loadavg_start"], res["loadavg_end"] = load0, os.getloadavg()
    print("| frame | one still p50 (ms) | min (ms) | held tracker p50 (ms) |\n|---|---|---|---|")
    for r in res["cost"]:
        print(f"| {r['size']} | {r['still_p50_ms']:.2f} | {r['still_min_ms']:.2f} | "
              f"{r['held_p50_ms']:.3f} |")
    print(f"accuracy: {res['accuracy']['frames']} frames, max px outside (> 2 px) "
          f"{res['accuracy']['max_outside_px']}, min share kept {res['accuracy']['min_kept']}")
    if a.synth:
        s = res["synth_repro"]
        print(f"synth_003: max lumen px > 2 px outside the octagon {s['max_outside_px']}; "
              f"frames 25-26: {s['frames_25_26']}")
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(res, indent=2) + "\n")
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
