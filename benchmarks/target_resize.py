"""How much DSC the training target loses to the resize alone: every ground-truth mask of a
dataset's test cases taken to the network size and back to its own size, then scored against
itself (median DSC over frames). ``nearest``: the {0,1} target of ``data.mask_resize=nearest``,
resized back with nearest neighbour; ``area``: the coverage target of ``data.mask_resize=area``,
resized back bilinearly and thresholded at 0.5 (``deploy.preprocess.probability_mask``, the
detector's rule). A perfect network trained on the target could score no higher than this.

    python benchmarks/target_resize.py --data data/reference [--sizes 128 256] [--out FILE]

Writes benchmarks/results/target_resize.json. A measurement, not a test.
"""

from __future__ import annotations

import argparse
import statistics
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

from deploy.plumbing.fileio import write_json_atomic  # noqa: E402
from deploy.preprocess import image_hw, probability_mask, resize_mask  # noqa: E402
from lumenseg.data.dataset import resize_mask_area  # noqa: E402
from lumenseg.data.format import load_dataset, read_mask  # noqa: E402
from lumenseg.metrics import segmentation_scores  # noqa: E402

OUT = ROOT / "benchmarks" / "results" / "target_resize.json"


def round_trip_dsc(data: str | Path, size: int | list[int]) -> dict:
    """{nearest, area}: median DSC of the test masks after the round trip at ``size`` px."""
    ds = load_dataset(data)
    cases = ds.meta.get("test_cases") or [c.case_id for c in ds.cases]
    hw = image_hw(size)
    scores: dict[str, list[float]] = {"nearest": [], "area": []}
    for cid in cases:
        case = ds.case(cid)
        for f in case.frames:
            gt = (read_mask(case.mask_path(f)) > 0).astype("uint8")
            back = resize_mask(resize_mask(gt, hw), gt.shape[:2])
            scores["nearest"].append(float(segmentation_scores(back, gt)["dsc"]))
            cover = resize_mask_area(gt, hw).astype("float32") / 255.0
            back = probability_mask(cover, gt.shape[:2], 0.5)
            scores["area"].append(float(segmentation_scores(back, gt)["dsc"]))
    return {"size_px": list(hw), "frames": len(scores["area"]),
            **{k: statistics.median(v) for k, v in scores.items()}}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True, help="dataset folder (dataset.json)")
    ap.add_argument("--sizes", type=int, nargs="+", default=[128, 256])
    ap.add_argument("--out", type=Path, default=OUT)
    a = ap.parse_args(argv)
    rows = [round_trip_dsc(a.data, s) for s in a.sizes]
    for r in rows:
        print(f"{r['size_px']}: nearest {r['nearest']:.4f}, area {r['area']:.4f} "
              f"({r['frames']} frames)")
    write_json_atomic(a.out, {"benchmark": "target_resize", "data": str(a.data), "rows": rows})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
