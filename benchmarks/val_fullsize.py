"""Median val DSC of trained models at the frames' own size: the model-selection rule between
reference candidates whose input sizes or training targets differ (their own val DSC is taken at
their input size against their own targets, so it does not compare across them).

Each model predicts the val frames of a run's ``final`` split (no augmentation); its probability
map is resized to the frame size and thresholded (``deploy.preprocess.probability_mask``, the
detector's and the evaluation's rule) and scored against the full-size ground truth.

    python benchmarks/val_fullsize.py --data runs/reference7/rounds/data_0 \
        --splits runs/reference7/rounds/round_0/splits.json \
        v6=models/reference v7=runs/reference7/rounds/round_0/ensemble/final \
        [--thresholds 0.4 0.45 0.5 0.55 0.6] [--out FILE]

With two or more models, each is compared with the first frame by frame: the paired median
difference and its 95 % bootstrap interval (2,000 resamples of the frames). Writes JSON (default
benchmarks/results/val_fullsize.json, with every frame's DSC). A measurement, not a test.
"""

from __future__ import annotations

import argparse
import statistics
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

import numpy as np  # noqa: E402
import torch  # noqa: E402

from deploy.plumbing.fileio import write_json_atomic  # noqa: E402
from deploy.preprocess import image_hw, probability_mask  # noqa: E402
from lumenseg.data.format import load_dataset, read_mask  # noqa: E402
from lumenseg.data.splits import load_splits, split_items  # noqa: E402
from lumenseg.evaluation.evaluate import predict_model  # noqa: E402
from lumenseg.metrics import segmentation_scores  # noqa: E402
from lumenseg.training.finetune import load_weights_model  # noqa: E402

OUT = ROOT / "benchmarks" / "results" / "val_fullsize.json"


def score_frames(model, meta: dict, ds, items: list, thresholds: list[float],
                 batch: int = 16) -> dict[float, list]:
    """{threshold: [DSC per item]}: ``model`` (meta: its input size, T) on ``items`` of ``ds``,
    each probability map resized to the frame and thresholded (the detector's rule)."""
    by: dict[float, list[float]] = {t: [] for t in thresholds}
    entry = {"model": model, "meta": meta}  # the evaluation's own prediction loop
    for (c, f), p, _ in predict_model(entry, ds, list(items), batch, torch.device("cpu")):
        gt = (read_mask(ds.case(c).mask_path(f)) > 0).astype("uint8")
        for t in thresholds:
            by[t].append(float(segmentation_scores(probability_mask(p, gt.shape[:2], t), gt)["dsc"]))
    return by


def paired_median_diff(scores: list[float], base: list[float], rng: np.random.Generator) -> dict:
    """The median of ``scores - base`` frame by frame and its 95 % bootstrap interval (2,000
    resamples of the frames drawn from ``rng``; one rng, seed 0, per run of comparisons)."""
    d = np.asarray(scores) - np.asarray(base)
    boot = np.median(d[rng.integers(0, len(d), (2000, len(d)))], axis=1)
    lo, hi = np.percentile(boot, [2.5, 97.5])
    return {"median_paired_diff": float(np.median(d)), "ci95": [float(lo), float(hi)]}


def val_dsc(spec: str, data: str | Path, splits: str | Path, split: str = "final",
            batch: int = 16, thresholds: list[float] | None = None) -> dict:
    """{median, mean, frames, image_size} of model ``spec`` on the val frames of ``split`` at
    its own threshold; with ``thresholds``, also ``by_threshold`` {t: median} and ``best``
    (the threshold of the highest median, the lowest on a tie)."""
    model, meta = load_weights_model(spec)
    ds = load_dataset(data)
    _, val = split_items(load_splits(splits), ds, split)
    size = image_hw(meta["image_size"])
    thr = float(meta.get("threshold", 0.5))
    grid = sorted({thr, *(thresholds or [])})
    by = score_frames(model, meta, ds, val, grid, batch)
    scores = by[thr]
    out = {"median_dsc": statistics.median(scores), "mean_dsc": statistics.fmean(scores),
           "frames": len(scores), "image_size": list(size), "threshold": thr,
           "model": str(meta.get("path", spec)), "per_frame": scores}
    if thresholds:
        med = {t: statistics.median(v) for t, v in by.items()}
        out["by_threshold"] = {f"{t:g}": m for t, m in med.items()}
        out["best"] = {"threshold": max(grid, key=lambda t: (med[t], -t)),
                       "median_dsc": max(med.values())}
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("models", nargs="+", help="NAME=MODEL (a run folder, checkpoint or published folder)")
    ap.add_argument("--data", required=True)
    ap.add_argument("--splits", required=True)
    ap.add_argument("--split", default="final")
    ap.add_argument("--thresholds", type=float, nargs="*", default=None,
                    help="also score at these thresholds and name the best")
    ap.add_argument("--out", type=Path, default=OUT)
    a = ap.parse_args(argv)
    torch.set_num_threads(1)
    res = {}
    for spec in a.models:
        name, _, path = spec.partition("=")
        if not path:
            ap.error(f"{spec!r}: expected NAME=MODEL")
        r = res[name] = val_dsc(path, a.data, a.splits, a.split, thresholds=a.thresholds)
        print(f"{name}: median val DSC {r['median_dsc']:.4f} at {r['threshold']:g} "
              f"(mean {r['mean_dsc']:.4f}, {r['frames']} frames, {r['image_size']} px)"
              + (f"; best {r['best']['median_dsc']:.4f} at {r['best']['threshold']:g}"
                 if "best" in r else ""))
    names = list(res)
    rng = np.random.default_rng(0)
    for name in names[1:]:  # paired bootstrap of the median difference, every model vs the first
        vs = res[name]["vs_" + names[0]] = paired_median_diff(res[name]["per_frame"],
                                                              res[names[0]]["per_frame"], rng)
        lo, hi = vs["ci95"]
        print(f"{name} - {names[0]}: paired median difference {vs['median_paired_diff']:+.4f} "
              f"(95 % bootstrap CI {lo:+.4f} .. {hi:+.4f})")
    write_json_atomic(a.out, {"benchmark": "val_fullsize", "data": str(a.data),
                              "splits": str(a.splits), "split": a.split, "results": res})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
