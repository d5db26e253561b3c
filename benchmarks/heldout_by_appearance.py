"""Held-out DSC split by appearance: every test frame, the plain renders, and the cases rendered
with the real-frame effects (servo/world/realism.py) or a field-of-view border.

    python benchmarks/heldout_by_appearance.py v4=runs/heldout12_v4 v5=runs/heldout12_v5r0 \
        [--out benchmarks/results/heldout_by_appearance.json]

Each argument is ``NAME=RUN`` where RUN is an evaluated run folder (``lumenseg-evaluate``'s
``evaluation/summary.json``); the dataset is the one its summary names, whose ``case.json``
files say which cases had the effects. Writes JSON and a Markdown table (median DSC over frames
per model and subset, with the frame counts). A measurement, not a test. Torch-free.

The larger held-out-hue set of docs/results/detector.md is made with
``lumenseg-synth out=data/heldout12 cases=15 frames=40 test_cases=12 seed=1007`` (the last 12
cases show the held-out hue) and scored with ``lumenseg-evaluate experiment=reference
name=heldout12_X data.root=data/heldout12 evaluate.models.sf=RUN/sf/final ...``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

from deploy.plumbing.fileio import write_json_atomic, write_text_atomic  # noqa: E402

SUBSETS = ("all", "plain", "realism", "border")


def case_appearance(data_root: Path, case: str) -> set[str]:
    """The subsets a case belongs to: 'all', and 'realism' / 'border' / 'plain'."""
    meta = json.loads((data_root / case / "case.json").read_text())
    tags = {"all"}
    if meta.get("realism"):
        tags.add("realism")
    if meta.get("border"):
        tags.add("border")
    if not (tags & {"realism", "border"}):
        tags.add("plain")
    return tags


def by_appearance(summary: dict, data_root: Path) -> dict:
    """{model: {subset: {"median_dsc", "frames", "cases"}}} from a summary's per-frame rows."""
    tags: dict[str, set[str]] = {}
    out: dict = {}
    for model, rows in summary["rows"].items():
        out[model] = {}
        for sub in SUBSETS:
            sel = []
            for r in rows:
                c = r["case"]
                if c not in tags:
                    tags[c] = case_appearance(data_root, c)
                if sub in tags[c]:
                    sel.append(r)
            out[model][sub] = {
                "median_dsc": statistics.median(r["dsc"] for r in sel) if sel else None,
                "frames": len(sel), "cases": len({r["case"] for r in sel})}
    return out


def _table(results: dict) -> str:
    lines = ["| run | model | " + " | ".join(f"{s} (frames)" for s in SUBSETS) + " |",
             "|---|---|" + "---|" * len(SUBSETS)]
    for name, per_model in results.items():
        for model, subs in per_model.items():
            cells = [("n/a" if v["median_dsc"] is None else f"{v['median_dsc']:.3f}")
                     + f" ({v['frames']})" for v in (subs[s] for s in SUBSETS)]
            lines.append(f"| {name} | {model} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("runs", nargs="+", help="NAME=RUN (an evaluated run folder)")
    p.add_argument("--out", type=Path,
                   default=ROOT / "benchmarks" / "results" / "heldout_by_appearance.json")
    a = p.parse_args(argv)
    results = {}
    for spec in a.runs:
        name, _, run = spec.rpartition("=")
        run_p = Path(run)
        f = run_p / "evaluation" / "summary.json"
        if not f.is_file():
            print(f"heldout_by_appearance: {f}: missing (run lumenseg-evaluate first)",
                  file=sys.stderr)
            return 2
        summary = json.loads(f.read_text())
        root = Path(summary["dataset"])
        if not root.is_absolute():
            root = ROOT / root
        results[name or run_p.name] = by_appearance(summary, root)
    write_json_atomic(a.out, {"results": results})
    write_text_atomic(a.out.with_suffix(".md"), _table(results))
    print(_table(results), end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
