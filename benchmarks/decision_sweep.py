"""The detector's threshold and "no lumen" rule chosen on the TUNING split of our real frames
(ours): every (threshold, min_confidence, min_margin) of a small grid through
``deploy.LumenDetector``, scored as ``benchmarks/real_frames.py`` scores, and the best by
``within_10pct - no_lumen_fp_rate`` (the two sides of issue 26's acceptance, weighted alike; the
rule was fixed before any sweep ran), and ``best_threshold``: the best threshold under the default
rule, the part a model folder carries (``lumenseg-export threshold=``). The held-out split is refused: no choice may look at it.

    python benchmarks/decision_sweep.py --model runs/x/export/ensemble \\
        --real-root /work/realframes/data --out benchmarks/results/decision_sweep.json
"""

from __future__ import annotations

import argparse
import itertools
import sys
import time
from pathlib import Path

from benchmarks.real_frames import (
    RESULTS,
    DeployDetector,
    InputError,
    grouped,
    real_sets,
    score_cases,
)
from deploy.decision import DecisionRule
from deploy.plumbing.fileio import write_json_atomic

THRESHOLDS = (0.3, 0.4, 0.5, 0.6, 0.7, 0.8)
MIN_CONFIDENCE = (0.45, 0.65, 0.8)   # deploy.decision's default: 0.65
MIN_MARGIN = (0.2, 0.3, 0.45)        # default: 0.3
DEFAULT_RULE = (DecisionRule().min_confidence, DecisionRule().min_margin)  # the threshold alone
#   travels in a manifest (lumenseg-export threshold=); the rule is deploy.decision's default


def objective(s: dict) -> float:
    """within 10 % (frames with a lumen) minus the no-lumen false-positive rate."""
    return float(s["within_10pct"] or 0.0) - float(s["no_lumen_fp_rate"] or 0.0)


def sweep(model: str, root: str) -> dict:
    cases, info = real_sets(None, root, ["tuning"])["tuning"]
    rows = []
    for thr, conf, margin in itertools.product(THRESHOLDS, MIN_CONFIDENCE, MIN_MARGIN):
        det = DeployDetector(model, threshold=thr,
                             decision={"min_confidence": conf, "min_margin": margin})
        s = grouped(score_cases(det, cases))["overall"]
        rows.append({"threshold": thr, "min_confidence": conf, "min_margin": margin,
                     "objective": objective(s), **{k: s[k] for k in (
                         "found_rate", "within_10pct", "within_10pct_frames",
                         "center_error_pct_width_median", "dsc_lumen_median",
                         "no_lumen_fp_rate", "no_lumen_fp_frames")}})
    best = max(rows, key=lambda r: r["objective"])
    default = [r for r in rows if (r["min_confidence"], r["min_margin"]) == DEFAULT_RULE]
    return {"when": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), "model": model,
            "data": info, "split": "tuning", "rule": "max within_10pct - no_lumen_fp_rate",
            "best": best, "best_threshold": max(default, key=lambda r: r["objective"]),
            "grid": rows}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--model", required=True, help="an exported model folder")
    ap.add_argument("--real-root", required=True, help="holds the imported tuning/ dataset")
    ap.add_argument("--out", default=str(RESULTS / "decision_sweep.json"))
    a = ap.parse_args(argv)
    try:
        if not (Path(a.model) / "manifest.json").is_file():
            raise InputError(f"--model {a.model}: no manifest.json (an exported model folder)")
        out = sweep(a.model, a.real_root)
    except (InputError, OSError, ValueError) as e:
        print(f"decision_sweep: error: {e}", file=sys.stderr)
        return 2
    write_json_atomic(Path(a.out), out, sort_keys=False)
    b = out["best"]
    print(f"best on tuning: threshold {b['threshold']} min_confidence {b['min_confidence']} "
          f"min_margin {b['min_margin']}: within 10 % {b['within_10pct']}, "
          f"no-lumen FP {b['no_lumen_fp_rate']} -> {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
