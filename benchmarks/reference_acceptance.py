"""Issue 12's acceptance of a detector (e.g. models/reference), read from the runs' own files.

    python benchmarks/reference_acceptance.py --detector reference \
        --navigation runs/acc_nav/servo/navigation/results.json \
        --centering runs/acc_cen/servo/centering/results.json \
        --rounds runs/reference/rounds/rounds.json --no-lumen benchmarks/results/no_lumen.json \
        [--out benchmarks/results/reference_acceptance.json]

Criteria (ours, from the issue; each one reported as pass / fail / missing with its numbers):
- centring (the paper's protocol): every trial of the detector settles (a finite settling time),
  mean SSE <= 3 %;
- navigation: every trial of the detector reaches the goal on every path; per path, mean contact
  time per trial <= the oracle's + 20 % (the oracle's trials in the same results file, or
  --oracle-navigation) and mean MAE <= the oracle's + 0.3 mm;
- held-out-hue test set: the ensemble's median DSC >= 0.95 and the jointly trained ensemble >= both
  members (rounds.json of ``lumenseg-collect task=rounds``; the round given by --round, default
  the last);
- no lumen in view: found=False on >= 99 % of the frames and on every uniform frame
  (benchmarks/no_lumen.py's JSON).
A measurement, not a test: it reads JSON and writes JSON plus a Markdown table. Torch-free.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

from deploy.plumbing.fileio import write_json_atomic, write_text_atomic  # noqa: E402

CONTACT_TIME_FACTOR = 1.2   # <= oracle's contact time per trial + 20 %
MAE_MARGIN_MM = 0.3         # <= oracle's MAE + 0.3 mm
SSE_MAX_PCT = 3.0
DSC_MIN = 0.95
NO_LUMEN_MAX_FOUND = 0.01


def _trials(results: dict, detector: str) -> list[dict]:
    return [t for t in results.get("trials", []) if t.get("detector") == detector]


def _mean(rows: list[dict], key: str) -> float:
    v = [float(r[key]) for r in rows if r.get(key) is not None and math.isfinite(float(r[key]))]
    return sum(v) / len(v) if v else float("nan")


def _item(name: str, ok: bool | None, **numbers) -> dict:
    return {"criterion": name, "result": "missing" if ok is None else ("pass" if ok else "fail"),
            **numbers}


def check_centering(res: dict | None, detector: str) -> list[dict]:
    if res is None:
        return [_item("centring: all settle, SSE <= 3 %", None)]
    rows = _trials(res, detector)
    settled = sum(r.get("st") is not None and math.isfinite(float(r["st"])) for r in rows)
    sse = _mean(rows, "sse")
    ok = bool(rows) and settled == len(rows) and sse <= SSE_MAX_PCT
    return [_item("centring: all settle, SSE <= 3 %", ok, settled=settled, trials=len(rows),
                  sse_pct=sse)]


def check_navigation(res: dict | None, detector: str, oracle_res: dict | None) -> list[dict]:
    if res is None:
        return [_item("navigation: all reach the goal; contact time, MAE vs oracle", None)]
    oracle_res = oracle_res or res
    out = []
    rows = _trials(res, detector)
    paths = sorted({r["path"] for r in rows})
    for p in paths:
        mine = [r for r in rows if r["path"] == p]
        orc = [r for r in _trials(oracle_res, "oracle") if r["path"] == p]
        goal = sum(bool(r.get("success")) for r in mine)
        out.append(_item(f"navigation {p}: all reach the goal", goal == len(mine), goal=goal,
                         trials=len(mine)))
        ct, ct_o = _mean(mine, "contact_time_s"), _mean(orc, "contact_time_s")
        mae, mae_o = _mean(mine, "mae"), _mean(orc, "mae")
        have = bool(orc)
        out.append(_item(f"navigation {p}: contact time <= oracle + 20 %",
                         (ct <= CONTACT_TIME_FACTOR * ct_o + 1e-9) if have else None,
                         contact_time_s=ct, oracle_contact_time_s=ct_o, oracle_trials=len(orc)))
        out.append(_item(f"navigation {p}: MAE <= oracle + 0.3 mm",
                         (mae <= mae_o + MAE_MARGIN_MM) if have else None, mae_mm=mae,
                         oracle_mae_mm=mae_o))
    return out or [_item("navigation: trials of the detector", False, trials=0)]


def check_heldout(rounds: dict | None, round_k: int | None) -> list[dict]:
    if rounds is None:
        return [_item("held-out DSC", None)]
    rows = rounds["rounds"]
    row = rows[-1] if round_k is None else next(r for r in rows if r["round"] == round_k)
    d = row.get("heldout_median_dsc") or {}
    ens, sf, mf = d.get("ensemble"), d.get("sf"), d.get("mf")
    return [
        _item("held-out hue: ensemble median DSC >= 0.95",
              None if ens is None else ens >= DSC_MIN, round=row["round"], ensemble=ens,
              average=d.get("average")),
        _item("held-out hue: joint ensemble >= both members",
              None if None in (ens, sf, mf) else ens >= max(sf, mf), ensemble=ens, sf=sf, mf=mf),
    ]


def check_no_lumen(nl: dict | None) -> list[dict]:
    if nl is None:
        return [_item("no lumen: found=False on >= 99 %, never on a uniform frame", None)]
    return [_item("no lumen: found=False on >= 99 % of no-lumen frames",
                  nl["found_fraction"] <= NO_LUMEN_MAX_FOUND, found_fraction=nl["found_fraction"],
                  frames=nl["frames"]),
            _item("no lumen: never on a uniform frame", not nl["uniform_found_bgr"],
                  uniform_found=len(nl["uniform_found_bgr"]), uniform_frames=nl["uniform_frames"])]


def _load(path: Path | None) -> dict | None:
    if path is None:
        return None
    try:
        return json.loads(Path(path).read_text())
    except (OSError, ValueError) as e:  # bad input: one line, exit 2 (docs/contracts.md)
        print(f"error: {path}: {e}", file=sys.stderr)
        raise SystemExit(2) from None


def to_markdown(items: list[dict]) -> str:
    def fmt(v):
        return f"{v:.3g}" if isinstance(v, float) else str(v)
    lines = ["| criterion | result | numbers |", "|---|---|---|"]
    for it in items:
        nums = ", ".join(f"{k} {fmt(v)}" for k, v in it.items() if k not in ("criterion", "result"))
        lines.append(f"| {it['criterion']} | {it['result']} | {nums} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--detector", default="reference", help="the detector name in the results")
    p.add_argument("--navigation", type=Path)
    p.add_argument("--oracle-navigation", type=Path, help="default: the oracle rows of --navigation")
    p.add_argument("--centering", type=Path)
    p.add_argument("--rounds", type=Path)
    p.add_argument("--round", type=int, default=None)
    p.add_argument("--no-lumen", type=Path)
    p.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" /
                   "reference_acceptance.json")
    a = p.parse_args(argv)
    items = [*check_centering(_load(a.centering), a.detector),
             *check_navigation(_load(a.navigation), a.detector, _load(a.oracle_navigation)),
             *check_heldout(_load(a.rounds), a.round), *check_no_lumen(_load(a.no_lumen))]
    res = {"benchmark": "reference_acceptance", "detector": a.detector,
           "inputs": {k: str(v) for k, v in vars(a).items() if isinstance(v, Path)},
           "when": time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime()), "criteria": items,
           "all_pass": all(it["result"] == "pass" for it in items)}
    write_json_atomic(a.out, res, sort_keys=False)
    md = to_markdown(items)
    write_text_atomic(a.out.with_suffix(".md"), md)
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
