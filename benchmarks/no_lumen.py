"""How often a model reports a lumen where there is none (issue 12's acceptance check).

    python benchmarks/no_lumen.py MODEL_FOLDER [--frames 200] [--size 320 240] \
        [--out benchmarks/results/no_lumen.json]

Renders views of the simulated phantoms (lumenseg.collection.wall_views: the camera inside the tube, offset
towards the wall and turned 60-90 degrees from the axis), keeps those whose ground-truth mask is
empty (no lumen in view; all eleven hues), and runs deploy.LumenDetector on each (the same frame pushed
T times, a static view); plus uniform frames of 27 colours. Writes the found fraction and the
reasons. Torch-free. A measurement, not a test: the acceptance asks found=False on >= 99 % of
the no-lumen frames and on every uniform frame. Torch is not imported.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

from deploy import LumenDetector  # noqa: E402
from deploy.plumbing.fileio import write_json_atomic  # noqa: E402
from lumenseg.collection.wall_views import empty_wall_views  # noqa: E402  (servo.world only, no torch)
from servo.world.appearance import HELD_OUT_HUE, TRAIN_HUES  # noqa: E402


def run(model: str, frames: int, size: tuple[int, int], seed: int = 0) -> dict:
    det = LumenDetector(model)
    T = int(det.T)

    def detect(frame):
        det.reset()
        for _ in range(T):
            d = det.update(frame)
        return d

    reasons: dict[str, int] = {}
    found = n = 0
    t0 = time.perf_counter()
    for frame, _ in empty_wall_views(frames, size, seed, hues=[*TRAIN_HUES, HELD_OUT_HUE]):
        d = detect(frame)
        n += 1
        found += bool(d.found)
        reasons[d.reason] = reasons.get(d.reason, 0) + 1
    uni_found, uni_reasons = [], {}
    for b in (0, 128, 255):
        for g in (0, 128, 255):
            for r in (0, 128, 255):
                d = detect(np.full((size[1], size[0], 3), (b, g, r), np.uint8))
                uni_reasons[d.reason] = uni_reasons.get(d.reason, 0) + 1
                if d.found:
                    uni_found.append([b, g, r])
    return {"benchmark": "no_lumen", "model": str(model), "frames": n,
            "found_fraction": found / n if n else None, "reasons": reasons,
            "uniform_frames": 27, "uniform_found_bgr": uni_found, "uniform_reasons": uni_reasons,
            "size": list(size), "seed": seed, "seconds": time.perf_counter() - t0,
            "when": time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime()),
            "machine": platform.machine()}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("model")
    p.add_argument("--frames", type=int, default=200)
    p.add_argument("--size", type=int, nargs=2, default=[320, 240], metavar=("W", "H"))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "no_lumen.json")
    a = p.parse_args(argv)
    res = run(a.model, a.frames, tuple(a.size), a.seed)
    write_json_atomic(a.out, res, sort_keys=False)
    print(json.dumps({k: res[k] for k in ("frames", "found_fraction", "reasons",
                                          "uniform_found_bgr")}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
