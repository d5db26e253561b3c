"""How far the tracker's noise alone moves a trial's navigation metrics (issue 27).

    python benchmarks/tracker_noise_spread.py RUN_FOLDER [--draws 20] [--noise-mm 0.28] \
        [--lowpass-hz 2.0] [--out benchmarks/results/tracker_noise_spread.json]

For every sim trial of RUN_FOLDER (an experiment folder: telemetry/<trial>.tracker.csv with the
sim's ground truth, config.yaml for the phantom), the true tip path is measured again ``draws``
times with fresh Gaussian noise of ``noise_mm`` per axis (the EM tracker's, as the sim and the HIL
bench record it) and put through the one metric pipeline (servo.analysis.tracked_metrics,
low-pass ``lowpass_hz``). Writes, per trial and metric, the clean value (the truth, unfiltered
and filtered), the mean and std over the draws and the largest difference between two draws: a
sim and a HIL trial of the same seed measure the same path with different noise, so this is how
close their metrics can be at best. A measurement, not a test.
"""

from __future__ import annotations

import argparse
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import yaml  # noqa: E402

from deploy.plumbing.fileio import write_json_atomic  # noqa: E402
from servo.analysis.report import trial_files  # noqa: E402
from servo.analysis.tracked_metrics import tracked_navigation_metrics  # noqa: E402
from servo.analysis.trial_metrics import sim_geometry  # noqa: E402
from servo.loop.telemetry import read_telemetry  # noqa: E402
from servo.rigs.tracker_record import is_sim_record, read_record, record_path  # noqa: E402

KEYS = ("mae", "maxae", "ldlj", "ldlj_paper", "sparc", "np_count", "np_per_m")


def spread(rec: dict, t_end: float, centerline, noise_mm: float, lowpass_hz, draws: int,
           seed: int) -> dict:
    truth = np.stack([rec["tip_x"], rec["tip_y"], rec["tip_z"]], axis=1)
    base = {"t": rec["t"]}

    def metrics(p, fc):
        return tracked_navigation_metrics({**base, "x": p[:, 0], "y": p[:, 1], "z": p[:, 2]},
                                          t_end, centerline, fc)

    clean_raw, clean_f = metrics(truth, None), metrics(truth, lowpass_hz)
    rng = np.random.default_rng(seed)
    got = [metrics(truth + noise_mm * rng.standard_normal(truth.shape), lowpass_hz)
           for _ in range(draws)]
    out = {}
    for k in KEYS:
        v = np.array([g[k] for g in got], dtype=float)
        out[k] = {"clean_unfiltered": clean_raw[k], "clean_filtered": clean_f[k],
                  "mean": float(v.mean()), "std": float(v.std(ddof=1)),
                  "max_pair_diff": float(v.max() - v.min())}
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", type=Path)
    ap.add_argument("--draws", type=int, default=20)
    ap.add_argument("--noise-mm", type=float, default=0.28)
    ap.add_argument("--lowpass-hz", type=float, default=2.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/tracker_noise_spread.json")
    a = ap.parse_args()
    conf = yaml.safe_load((a.runs / "config.yaml").read_text())
    trials = {}
    t0 = time.perf_counter()
    for f in trial_files(a.runs / "telemetry"):
        rec_f = record_path(f)
        if not rec_f.is_file() or not is_sim_record(rec_f):
            continue
        tel = read_telemetry(f)
        path = f.stem.split("_")[-2]
        geo = sim_geometry(conf["rig"], path)
        trials[f.stem] = spread(read_record(rec_f), float(tel["t"][-1]), geo["centerline"],
                                a.noise_mm, a.lowpass_hz, a.draws, a.seed)
    res = {"runs": str(a.runs), "draws": a.draws, "noise_mm": a.noise_mm,
           "lowpass_hz": a.lowpass_hz, "trials": trials,
           "date_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
           "wall_s": time.perf_counter() - t0, "machine": platform.node()}
    write_json_atomic(a.out, res)
    for t, m in trials.items():
        print(t, {k: f"std {v['std']:.3g}, max diff {v['max_pair_diff']:.3g}" for k, v in m.items()})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
