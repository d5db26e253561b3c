"""Centre error and DSC of the dark-region baseline and of trained networks on a dataset's frames.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/real_frames.py --data data/cvcmini \
        --run sf_synth=runs/a/sf/final --run sf_real=runs/b/sf/final --out runs/real_frames.json

Every frame of every case, in video order, one detector state per case (as on the rig). Networks
see the window [t-2, t-1, t] (the first frame repeated at the start of a case, as the deploy
runtime's window does) through the deploy preprocessing, then the field-of-view mask
(``deploy.fov``, detected per case) like ``deploy.LumenDetector``; ``<name>_nofov`` rows show the
same network without it. Centre error: distance between the moments centres of the prediction and
of the ground truth in frame pixels, also as a percentage of the frame width. Writes JSON.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np
import torch

from deploy.darkest import DarkestRegionDetector
from deploy.fov import FovTracker
from deploy.preprocess import preprocess_window, resize_mask
from lumenseg.data.format import load_dataset, read_image, read_mask
from lumenseg.evaluation import scoring
from lumenseg.training.checkpoint import load_model


def _net_masks(model, meta, frames):
    size = tuple(meta["image_size"])
    thr = float(meta.get("threshold", 0.5))
    t = int(meta.get("n_frames", 3))
    out = []
    for i in range(len(frames)):
        win = [frames[max(0, i - k)] for k in range(t - 1, -1, -1)]
        x = torch.from_numpy(preprocess_window(win, size))
        with torch.no_grad():
            p = torch.sigmoid(model(x))[0, 0].numpy()
        out.append(resize_mask((p >= thr).astype(np.uint8), frames[i].shape[:2]))
    return out


def _summary(rows, width):
    s = scoring.summarize_rows(rows)
    ce = [r["center_error_px"] for r in rows if r["center_error_px"] is not None]
    return {"dsc_median": s["dsc"]["median"], "dsc_mean": s["dsc"]["mean"],
            "center_error_px_median": s["center_error_px"]["median"],
            "center_error_px_mean": s["center_error_px"]["mean"],
            "center_error_pct_width_median": None if not ce else 100 * float(np.median(ce)) / width,
            "frames_without_centre": s["center_error_px"]["n_missing"],
            "lumen_fraction_median": float(np.median([r["area"] for r in rows])),
            "border_marked_fraction_max": float(max(r["border_marked"] for r in rows)),
            "n_frames": len(rows)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--data", required=True)
    ap.add_argument("--run", action="append", default=[], help="NAME=run folder or checkpoint")
    ap.add_argument("--cases", help="comma-separated case ids (default: all)")
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    ds = load_dataset(a.data)
    cases = [ds.case(c) for c in a.cases.split(",")] if a.cases else ds.cases
    nets = {}
    for spec in a.run:
        name, path = spec.split("=", 1)
        nets[name] = load_model(path)
    rows: dict[str, list[dict]] = {"darkest": []}
    for n in nets:
        rows[n], rows[f"{n}_nofov"] = [], []
    t0 = time.perf_counter()
    width = None
    for c in cases:
        frames = [read_image(c.image_path(i)) for i in c.frames]
        gts = [read_mask(c.mask_path(i)) for i in c.frames]
        width = frames[0].shape[1]
        fov_t = FovTracker()
        fovs = [fov_t.update(f) for f in frames]
        fov = fovs[-1]
        preds = {"darkest": []}
        det = DarkestRegionDetector()
        preds["darkest"] = [det.update(f).mask for f in frames]
        for n, (model, meta) in nets.items():
            raw = _net_masks(model, meta, frames)
            preds[f"{n}_nofov"] = raw
            preds[n] = [m & fov for m in raw]
        for name, ms in preds.items():
            for i, (m, g) in enumerate(zip(ms, gts, strict=True)):
                r = {"case": c.case_id, "frame": i, **scoring.frame_scores(m, g),
                     "area": float(m.mean()),
                     "border_marked": float((m & (1 - fov)).sum() / max(1, (1 - fov).sum()))}
                rows[name].append(r)
    out = {"data": str(a.data), "cases": [c.case_id for c in cases],
           "runs": {n: s.split("=", 1)[1] for n, s in zip(nets, a.run, strict=True)},
           "machine": platform.platform(), "seconds": round(time.perf_counter() - t0, 1),
           "summary": {n: _summary(r, width) for n, r in rows.items()}, "rows": rows}
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(out, indent=1))
    for n, s in out["summary"].items():
        print(f"{n:>20}: median DSC {s['dsc_median']:.3f}  median centre error "
              f"{s['center_error_px_median'] if s['center_error_px_median'] is not None else float('nan'):.1f} px "
              f"({s['center_error_pct_width_median'] or float('nan'):.1f} % of width), no centre in "
              f"{s['frames_without_centre']}/{s['n_frames']}, median lumen fraction "
              f"{s['lumen_fraction_median']:.3f}, max border marked {s['border_marked_fraction_max']:.3f}")


if __name__ == "__main__":
    main()
