"""Flip test-time augmentation (TTA) of a trained model: median DSC on a split at frame size.

The network sees each window as it is and flipped (``hflip``: left-right; ``hvflip``: the four
flips of the square input), each probability map is flipped back and the maps are averaged
before the threshold. The models were trained with flips and 90-degree rotations (the paper's
augmentations), so each view is a fair guess and the average has less boundary noise. Ours, not
the paper's. The detector's opt-in ``LumenDetector(tta=...)`` does the same average in numpy
(at 2x / 4x the inference); this script measures it on a dataset with the PyTorch model.

    python benchmarks/flip_tta.py --data data/heldout_fresh \
        --splits runs/heldout/heldout_fresh_splits.json --split test --model models/reference \
        [--out benchmarks/results/flip_tta.json]

Scores every frame at the frames' size (the detector's rule, ``deploy.preprocess.probability_mask``);
each TTA is compared with the plain model frame by frame: the paired median difference and its
95 % bootstrap interval (2,000 resamples). A measurement, not a test; writes JSON.
"""

from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

import numpy as np  # noqa: E402
import torch  # noqa: E402

from benchmarks.val_fullsize import paired_median_diff, score_frames  # noqa: E402
from deploy.detector import TTA_FLIPS  # noqa: E402
from deploy.plumbing.fileio import write_json_atomic  # noqa: E402
from lumenseg.data.format import load_dataset  # noqa: E402
from lumenseg.data.splits import load_splits, split_items  # noqa: E402
from lumenseg.training.finetune import load_weights_model  # noqa: E402

OUT = ROOT / "benchmarks" / "results" / "flip_tta.json"
# the detector's flip sets (deploy.detector.TTA_FLIPS) with the plain view first; "none" is "plain"
FLIPS: dict[str, list[tuple[int, ...]]] = {
    ("plain" if k == "none" else k): [(), *v] for k, v in TTA_FLIPS.items()}


class FlipTTA(torch.nn.Module):
    """``model`` averaged over input flips (dims of an N x C x H x W batch); returns logits."""

    def __init__(self, model: torch.nn.Module, flips: list[tuple[int, ...]]) -> None:
        super().__init__()
        self.model, self.flips = model, [tuple(f) for f in flips]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        probs = []
        for dims in self.flips:
            p = torch.sigmoid(self.model(x.flip(dims) if dims else x).float())
            probs.append(p.flip(dims) if dims else p)
        p = torch.stack(probs).mean(0).clamp(1e-6, 1.0 - 1e-6)
        return torch.log(p / (1.0 - p))


def flip_tta(spec: str, data: str | Path, splits: str | Path, split: str = "test",
             kinds: tuple[str, ...] = ("plain", "hflip", "hvflip")) -> dict:
    """{kind: {median_dsc, mean_dsc, frames, per_frame[, vs_plain]}} for model ``spec``."""
    model, meta = load_weights_model(spec)
    model.eval()
    ds = load_dataset(data)
    _, items = split_items(load_splits(splits), ds, split)
    thr = float(meta.get("threshold", 0.5))
    out: dict = {}
    for kind in kinds:
        with torch.no_grad():
            scores = score_frames(FlipTTA(model, FLIPS[kind]), meta, ds, items, [thr])[thr]
        out[kind] = {"median_dsc": statistics.median(scores), "mean_dsc": statistics.fmean(scores),
                     "frames": len(scores), "per_frame": scores}
    rng = np.random.default_rng(0)
    for kind in out:
        if kind != "plain" and "plain" in out:
            out[kind]["vs_plain"] = paired_median_diff(out[kind]["per_frame"],
                                                       out["plain"]["per_frame"], rng)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", required=True, help="a run folder, checkpoint or published folder")
    ap.add_argument("--data", required=True)
    ap.add_argument("--splits", required=True)
    ap.add_argument("--split", default="test")
    ap.add_argument("--kinds", nargs="+", default=list(FLIPS), choices=list(FLIPS))
    ap.add_argument("--out", type=Path, default=OUT)
    a = ap.parse_args(argv)
    torch.set_num_threads(1)
    try:
        res = flip_tta(a.model, a.data, a.splits, a.split, tuple(a.kinds))
    except (OSError, ValueError, KeyError) as e:  # bad input: one line, exit 2
        print(f"error: {e}", file=sys.stderr)
        return 2
    for kind, r in res.items():
        vs = r.get("vs_plain")
        print(f"{kind}: median DSC {r['median_dsc']:.4f} ({r['frames']} frames)"
              + (f"; vs plain {vs['median_paired_diff']:+.4f} (95 % CI {vs['ci95'][0]:+.4f} .. "
                 f"{vs['ci95'][1]:+.4f})" if vs else ""))
    write_json_atomic(a.out, {"benchmark": "flip_tta", "model": a.model, "data": a.data,
                              "splits": a.splits, "split": a.split, "results": res})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
