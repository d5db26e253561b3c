"""What the loop rate buys: the centring (Table II) and navigation metrics of the same trials at
several ``loop.rate_hz``, gathered from the experiments' results.json (issue 29).

    python benchmarks/loop_rate.py --centering 10=runs/a/servo/centering 30=runs/b/servo/centering \
        --navigation 10=runs/c/servo/navigation 30=runs/d/servo/navigation [--out JSON] [--note TEXT]

Each folder is one ``lumenseg-servo task=centering|navigation ... loop.rate_hz=HZ`` run (same
seeds, detectors and variants); nothing is re-run. Writes benchmarks/results/loop_rate.json (or
--out) and prints a markdown table: per rate, the mean ± std over trials of RT, ST, SSE
(centring) and MAE, MaxAE, CT (navigation), and every trial's outcome.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results" / "loop_rate.json"
KEYS = {"centering": ("rt", "st", "sse", "os_x", "os_y"), "navigation": ("mae", "maxae", "ct")}
PER_TRIAL = ("trial", "seed", "outcome", "reason", "sim_time_s")


def _pairs(items: list[str], flag: str) -> dict[float, Path]:
    out = {}
    for it in items:
        hz, sep, folder = it.partition("=")
        try:
            rate = float(hz)
        except ValueError:
            rate = float("nan")
        if not sep or not math.isfinite(rate) or rate <= 0:
            raise ValueError(f"{flag} {it!r}: expected HZ=FOLDER (e.g. 30=runs/x/servo/centering)")
        if not (Path(folder) / "results.json").is_file():
            raise ValueError(f"{flag} {it!r}: no results.json in {folder}")
        out[rate] = Path(folder)
    return out


def _stats(values: list[float]) -> dict:
    v = [float(x) for x in values if x is not None and math.isfinite(float(x))]
    if not v:
        return {"mean": None, "std": None, "n": 0}
    m = sum(v) / len(v)
    sd = math.sqrt(sum((x - m) ** 2 for x in v) / (len(v) - 1)) if len(v) > 1 else 0.0
    return {"mean": m, "std": sd, "n": len(v)}


def summarise(task: str, folder: Path) -> dict:
    """Per-trial metrics and their mean/std of one experiment folder."""
    res = json.loads((folder / "results.json").read_text())
    cfg = folder / "config.yaml"
    trials = [{k: t.get(k) for k in (*PER_TRIAL, *KEYS[task])} for t in res["trials"]]
    return {"folder": str(folder), "frame_wh": res.get("frame_wh"), "trials": trials,
            "config": cfg.read_text() if cfg.is_file() else None,
            **{k: _stats([t.get(k) for t in res["trials"]]) for k in KEYS[task]}}


def _fmt(s: dict) -> str:
    return "n/a" if s["mean"] is None else f"{s['mean']:.3g} ± {s['std']:.2g} (n={s['n']})"


def table(out: dict) -> str:
    lines = []
    for task, by_rate in out["tasks"].items():
        rates = sorted(by_rate, key=float)
        lines += [f"| {task} | " + " | ".join(f"{float(r):g} Hz" for r in rates) + " |",
                  "|---|" + "---|" * len(rates)]
        for k in KEYS[task]:
            lines.append(f"| {k} | " + " | ".join(_fmt(by_rate[r][k]) for r in rates) + " |")
        lines.append("| outcomes | " + " | ".join(
            ", ".join(str(t["outcome"]) for t in by_rate[r]["trials"]) for r in rates) + " |")
        lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    from deploy.plumbing.fileio import write_json_atomic

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--centering", nargs="*", default=[], metavar="HZ=FOLDER")
    p.add_argument("--navigation", nargs="*", default=[], metavar="HZ=FOLDER")
    p.add_argument("--note", default="", help="how the runs were made (commands, UTC, load)")
    p.add_argument("--out", type=Path, default=RESULTS)
    a = p.parse_args(argv)
    tasks = {}
    try:
        for task, items in (("centering", a.centering), ("navigation", a.navigation)):
            if items:
                tasks[task] = {f"{hz:g}": summarise(task, f)
                               for hz, f in _pairs(items, f"--{task}").items()}
        if not tasks:
            raise ValueError("give --centering and/or --navigation HZ=FOLDER")
    except ValueError as e:
        print(f"loop_rate: {e}", file=sys.stderr)
        return 2
    out = {"tasks": tasks, "note": a.note,
           "machine": {"cpu_count": os.cpu_count(), "platform": platform.platform(),
                       "loadavg_at_summary": os.getloadavg()}}
    write_json_atomic(a.out, out, sort_keys=False)
    print(table(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
