"""How sharply the synthetic lumen label is defined, and where a model's boundary lies.

The simulated bench labels as lumen every ray that travels farther than ``mask_depth_mm``
(25 mm) before it meets the wall (servo/world/render.py): an iso-depth line, not an edge of the
image. Rendering the same dataset with another ``camera.mask_depth_mm`` changes the masks and
nothing else (same seed: the images are byte for byte the same), so

- the default masks scored against those at depth d say what a boundary misplaced by
  (d - 25) mm of depth costs in DSC;
- a model scored against every depth says which iso-depth line its boundary follows (the depth
  of its highest median DSC) and how far 0.95 is from what the images define.

    for d in 22 24 26 28; do lumenseg-synth out=data/fresh_d$d cases=15 frames=40 test_cases=12 \
        seed=2112 camera.mask_depth_mm=$d; done
    python benchmarks/label_depth.py --data 25=data/heldout_fresh --data 22=data/fresh_d22 \
        --data 24=data/fresh_d24 --data 26=data/fresh_d26 --data 28=data/fresh_d28 \
        --splits runs/heldout/heldout_fresh_splits.json --split test \
        v6=models/reference [--out benchmarks/results/label_depth.json]

The first ``--data`` is the reference labelling (its images are the ones the models see). Median
DSC over the split's frames, masks at the frames' size; models' probability maps resized and
thresholded as in the detector (``deploy.preprocess.probability_mask``). A measurement, not a
test; writes JSON.
"""

from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

import torch  # noqa: E402

from deploy.plumbing.fileio import write_json_atomic  # noqa: E402
from deploy.preprocess import probability_mask  # noqa: E402
from lumenseg.data.format import load_dataset, read_mask  # noqa: E402
from lumenseg.data.splits import load_splits, split_items  # noqa: E402
from lumenseg.evaluation.evaluate import predict_model  # noqa: E402
from lumenseg.metrics import segmentation_scores  # noqa: E402
from lumenseg.training.finetune import load_weights_model  # noqa: E402

OUT = ROOT / "benchmarks" / "results" / "label_depth.json"


def _labels(sets: dict[str, Path], frames: list[tuple[str, int]]) -> dict[str, list]:
    """{depth name: [mask per frame]} for every labelling; the frames must exist in each."""
    out = {}
    for name, root in sets.items():
        ds = load_dataset(root)
        out[name] = [(read_mask(ds.case(c).mask_path(f)) > 0).astype("uint8") for c, f in frames]
    return out


def label_depth(sets: dict[str, Path], splits: Path, split: str = "test",
                models: dict[str, str] | None = None) -> dict:
    """Median DSC of the reference labelling (the first of ``sets``) and of each model against
    every labelling: {"frames", "reference", "labels": {d: median}, "models": {m: {d: median},
    "best"}}. Frames whose two masks are both empty count as 1."""
    ref_name = next(iter(sets))
    ds = load_dataset(sets[ref_name])
    _, frames = split_items(load_splits(splits), ds, split)
    labels = _labels(sets, frames)

    def medians(preds) -> dict[str, float]:
        return {d: statistics.median(float(segmentation_scores(p, m[i])["dsc"])
                                     for i, p in enumerate(preds)) for d, m in labels.items()}

    res = {"frames": len(frames), "reference": ref_name, "labels": medians(labels[ref_name]),
           "models": {}}
    for name, spec in (models or {}).items():
        model, meta = load_weights_model(spec)
        thr = float(meta.get("threshold", 0.5))
        order = {cf: i for i, cf in enumerate(frames)}
        preds: list = [None] * len(frames)
        for (c, f), p, _ in predict_model({"model": model, "meta": meta}, ds, list(frames), 16,
                                          torch.device("cpu")):
            preds[order[(c, f)]] = probability_mask(p, labels[ref_name][order[(c, f)]].shape, thr)
        med = medians(preds)
        res["models"][name] = {"by_label": med, "best": max(med, key=med.get)}
    return res


def _pair(s: str, what: str) -> tuple[str, str]:
    name, _, path = s.partition("=")
    if not name or not path:
        raise ValueError(f"{what} {s!r}: expected NAME=PATH")
    return name, path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("models", nargs="*", help="NAME=MODEL (a run folder, checkpoint or published folder)")
    ap.add_argument("--data", action="append", required=True,
                    help="DEPTH=DATASET, the first one the reference labelling (repeat)")
    ap.add_argument("--splits", required=True, type=Path)
    ap.add_argument("--split", default="test")
    ap.add_argument("--out", type=Path, default=OUT)
    a = ap.parse_args(argv)
    torch.set_num_threads(1)
    try:
        sets = dict(_pair(s, "--data") for s in a.data)
        models = dict(_pair(s, "model") for s in a.models)
        res = label_depth({k: Path(v) for k, v in sets.items()}, a.splits, a.split, models)
    except (OSError, ValueError, KeyError) as e:  # bad input: one line, exit 2
        print(f"error: {e}", file=sys.stderr)
        return 2
    ref = res["reference"]
    print(f"{res['frames']} frames; the labels at {ref} scored against the others: "
          + ", ".join(f"{d} {v:.4f}" for d, v in res["labels"].items()))
    for name, r in res["models"].items():
        print(f"{name}: " + ", ".join(f"{d} {v:.4f}" for d, v in r["by_label"].items())
              + f"; best against {r['best']}")
    write_json_atomic(a.out, {"benchmark": "label_depth", "data": sets, "splits": str(a.splits),
                              "split": a.split, **res})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
