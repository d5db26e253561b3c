"""Shards of a simulated experiment: trial ranges run as independent, resumable jobs.

A table's trials split by trial range (``experiments.first_trial`` and ``experiments.shard_trials``:
trials first_trial .. first_trial + shard_trials - 1 of each path's protocol), e.g. through Hydra's
launchers::

    lumenseg-servo -m task=navigation experiments.first_trial=0,5,10 experiments.shard_trials=5 \\
        hydra/launcher=joblib          # or hydra/launcher=slurm on a cluster

Every job writes into the same output folder: its trials' telemetry, and each trial's row as it
ends (``rows/<trial>.json``: the row, its wall time, and the digest of the config the trial ran
with, ``config_digest``). A job run again (preempted, killed, re-submitted) takes the rows it
finds for its config instead of running those trials. Each job ends by merging every row of the
folder (under a file lock) into results.json and table.md: the trials in the table's order
(detector, variant, path, trial), re-summarised, so that once all shards have run these files
are byte for byte those of one run of the whole table (tested). Wall times stay in the row files
(they differ from run to run). ``task=report`` recomputes the same folder from its telemetry.
"""

from __future__ import annotations

import copy
import fcntl
import hashlib
import json
from collections.abc import Callable
from pathlib import Path

from deploy.plumbing.fileio import write_json_atomic
from servo.analysis.results_json import write_results_json
from servo.analysis.tables import frame_wh_of, write_table
from servo.analysis.trial_metrics import (
    CENTERING_KEYS,
    NAVIGATION_KEYS,
    summarise,
    wall_bound_summary,
)

ROWS_DIR = "rows"

#: Settings that say which trials a job runs, where, or how fast - not what a trial gives.
SHARD_FREE = {"experiments": ("first_trial", "shard_trials", "trials", "workers")}
TOP_FREE = ("out_dir", "runs_dir", "name", "registration", "runs", "threads")


def config_digest(plain: dict) -> str:
    """A digest (16 hex) of the experiment's config without SHARD_FREE / TOP_FREE settings: two
    jobs with the same digest give the same row for the same trial."""
    c = copy.deepcopy(plain)
    for k in TOP_FREE:
        c.pop(k, None)
    for sec, keys in SHARD_FREE.items():
        for k in keys:
            (c.get(sec) or {}).pop(k, None)
    text = json.dumps(c, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def trial_range(exp: dict, n: int) -> range:
    """The trial indices of this job on a path of ``n`` trials: ``shard_trials`` null - n trials
    from ``first_trial`` (the split of before); else first_trial .. min(first_trial +
    shard_trials, n) - 1 (empty past the path's protocol)."""
    k0 = int(exp.get("first_trial") or 0)
    m = exp.get("shard_trials")
    if isinstance(k0, bool) or k0 < 0:
        raise ValueError(f"experiments.first_trial={k0!r}: expected an integer >= 0")
    if m is None:
        return range(k0, k0 + n)
    if isinstance(m, bool) or not isinstance(m, int) or m < 1:
        raise ValueError(f"experiments.shard_trials={m!r}: expected null or an integer >= 1")
    return range(k0, min(k0 + m, n))


def calibration_name(path: str, first_trial: int) -> str:
    """The calibration telemetry of a job (shards calibrate side by side: one file each)."""
    return f"calibration_{path}.csv" if first_trial == 0 else \
        f"calibration_{path}_from{first_trial:02d}.csv"


def _read(f: Path, digest: str) -> dict | None:
    if not f.is_file():
        return None
    try:
        d = json.loads(f.read_text())
    except (OSError, ValueError):
        return None                      # a torn file: the trial runs again
    return d if d.get("digest") == digest else None


def load_row(out: Path, trial: str, digest: str) -> dict | None:
    """The saved row of ``trial`` for this config (its telemetry still there), else None."""
    d = _read(Path(out) / ROWS_DIR / f"{trial}.json", digest)
    if d is None or not (Path(out) / "telemetry" / d["row"]["telemetry"]).is_file():
        return None
    return d["row"]


def save_row(out: Path, trial: str, digest: str, row: dict, wall_time_s: float) -> dict:
    """Save a finished trial's row (atomically); returns the row as it reads back."""
    f = write_json_atomic(Path(out) / ROWS_DIR / f"{trial}.json",
                          {"digest": digest, "wall_time_s": wall_time_s, "row": row},
                          sort_keys=False)
    return json.loads(f.read_text())["row"]


def load_calibration(out: Path, path: str, digest: str) -> dict | None:
    return _read(Path(out) / ROWS_DIR / f"calibration_{path}.json", digest)


def save_calibration(out: Path, path: str, digest: str, J: list, calibration: dict) -> None:
    write_json_atomic(Path(out) / ROWS_DIR / f"calibration_{path}.json",
                      {"digest": digest, "J": J, "calibration": calibration}, sort_keys=False)


def _trial_index(trial: str) -> int:
    return int(trial.rsplit("_", 1)[1])


def merge_rows(out: Path, digest: str, groups: list[tuple], paths: list[str],
               build: Callable[[list[dict], dict], dict]) -> dict:
    """Every saved row of this config in ``out`` (rows/), in the order of ``groups`` (detector,
    variant, path) and trial, with the paths' calibrations: ``build(rows, calibration)``
    written to results.json and table.md (under a lock: shards end side by side)."""
    out = Path(out)
    rows_dir = out / ROWS_DIR
    rows_dir.mkdir(parents=True, exist_ok=True)
    with open(rows_dir / ".merge.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            order = {g: i for i, g in enumerate(groups)}
            rows = []
            for f in sorted(rows_dir.glob("*.json")):
                if f.name.startswith("calibration_"):
                    continue
                d = _read(f, digest)
                if d is None:
                    continue
                r = d["row"]
                g = (r["detector"], r["variant"], r["path"])
                if g in order:
                    rows.append(r)
            rows.sort(key=lambda r: (order[(r["detector"], r["variant"], r["path"])],
                                     _trial_index(r["trial"])))
            calib = {}
            for p in paths:
                c = load_calibration(out, p, digest)
                if c is not None:
                    calib[p] = c["calibration"]
            results = build(rows, calib)
            write_results_json(out / "results.json", results)  # strict JSON (NaN -> null)
            write_table(results, out / "table.md")
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)
    return results


def merge_results(inputs: list[Path], out: Path) -> dict:
    """Merge the results.json of runs of one task (e.g. split with experiments.first_trial, or one
    run per controller variant) into ``out``/results.json and table.md, re-summarised."""
    parts = [json.loads(Path(p).read_text()) for p in inputs]
    tasks = {r["task"] for r in parts}
    if len(tasks) != 1:
        raise ValueError(f"merge_results: the inputs mix tasks {sorted(tasks)}")
    task = tasks.pop()
    rows = [t for r in parts for t in r["trials"]]
    keys = CENTERING_KEYS if task == "centering" else NAVIGATION_KEYS
    order: list[tuple] = []
    for t in rows:
        g = (t["detector"], t["variant"], t["path"])
        if g not in order:
            order.append(g)
    groups = [{"detector": d, "variant": v, "path": p,
               **summarise([t for t in rows if (t["detector"], t["variant"], t["path"]) == (d, v, p)],
                           keys)} for d, v, p in order]
    res = {"task": task, "seed": parts[0].get("seed"), "trials": rows, "groups": groups,
           "wall_bound": wall_bound_summary(rows),
           "calibration": parts[0].get("calibration"), "frame_wh": frame_wh_of(parts[0]),
           "wall_time_s": float(sum(r.get("wall_time_s", 0.0) for r in parts)),
           "merged_from": [str(p) for p in inputs]}
    out.mkdir(parents=True, exist_ok=True)
    write_results_json(out / "results.json", res)
    write_table(res, out / "table.md")
    return res


if __name__ == "__main__":  # python -m servo.experiments.shards merge OUT_DIR RESULTS.json...
    import sys

    if len(sys.argv) < 4 or sys.argv[1] != "merge":
        print("usage: python -m servo.experiments.shards merge OUT_DIR RESULTS.json [RESULTS.json ...]",
              file=sys.stderr)
        raise SystemExit(2)
    r = merge_results([Path(p) for p in sys.argv[3:]], Path(sys.argv[2]))
    print(f"merged {len(r['trials'])} trials -> {sys.argv[2]}")
