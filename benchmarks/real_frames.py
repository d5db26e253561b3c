"""Lumen found rate, centre error, DSC and the no-lumen false-positive rate on our real-frame
evaluation set, per split (tuning / held-out), per source and overall, for ``models/reference``
(or any model given), always beside the dark-region baseline (``detector=darkest``):

    python benchmarks/real_frames_fetch.py --mirror /work/.mirror --out data/real_frames --import
    OMP_NUM_THREADS=1 python benchmarks/real_frames.py --model reference=models/reference
    python benchmarks/real_frames.py --detector darkest --split tuning
    python benchmarks/real_frames.py --model ref=models/reference --model sf=runs/x/sf/final \\
        --real-root data/real_frames --synth data/synth --out /tmp/x.json

Real frames: the imported datasets ``--real-root``/tuning and ``--real-root``/heldout that
``benchmarks/real_frames_fetch.py --import`` builds from the public sources of
``benchmarks/data/real_frames/sources.json`` (labels: ours, labelme, one polygon per frame or
none; see the README.md there). The held-out split is for reporting only: no recipe choice may
look at it. ``--real DATA`` scores one imported dataset instead (split "real"); ``--synth DATA``
adds the ``test_cases`` of a synthetic dataset (split "synthetic_heldout").

``--model`` takes ``[NAME=]PATH``: an exported model folder (``model.onnx`` + ``manifest.json``,
e.g. ``models/reference``; run through ``deploy.LumenDetector`` exactly as on the rig: its
runtime, threshold, "no lumen" rule and field-of-view mask), or torch weights (a run folder, a
checkpoint, ``weights.pt`` + ``weights.json``: the deploy preprocessing, the checkpoint's
threshold and the FOV mask of ``deploy.fov``; found = any pixel marked).

Every case in frame order with one detector state per case (reset between cases; a real frame is
its own case, a single still that fills the 3-frame window). Per frame: found (the detector's
decision), DSC against the label, centre error between the moments centres of the detector's
mask and of the label (px and % of the frame width; only where both exist). Per group: found
rate and the fraction with the centre within 10 % of the width (both over frames with a lumen; a
frame where nothing is found counts as a miss), median/mean centre error over the found ones,
median/mean DSC over frames with a lumen (0 where nothing is found), and the no-lumen
false-positive rate (found on frames labelled empty). Writes JSON (default
``benchmarks/results/real_frames.json``); exit 2 with a one-line error on bad input.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

from deploy import LumenDetector
from deploy.darkest import DarkestRegionDetector
from deploy.fov.tracker import FovTracker
from deploy.plumbing.fileio import write_json_atomic
from deploy.preprocess import preprocess_window, resize_mask
from deploy.sources import read_image
from lumenseg.data.format import DatasetError, load_dataset, read_mask
from lumenseg.evaluation import scoring

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
LABELS = ROOT / "benchmarks" / "data" / "real_frames"
DEFAULT_REAL_ROOT = ROOT / "data" / "real_frames"
SPLITS = ("tuning", "heldout")
WITHIN_PCT = 10.0  # the issue's acceptance: centre within 10 % of the frame width


class InputError(ValueError):
    """Bad command-line input: one line, exit 2."""


# -------------------------------------------------------------------------------- detectors
class TorchDetector:
    """Torch weights through the deploy preprocessing, the checkpoint's threshold and the FOV."""

    def __init__(self, path: str) -> None:
        import torch

        from lumenseg.training.finetune import load_weights_model

        self.torch = torch
        self.model, self.meta = load_weights_model(path)
        self.size = tuple(self.meta["image_size"])
        self.thr = float(self.meta.get("threshold") or 0.5)
        self.T = int(self.meta.get("n_frames", 3))
        self.runtime = f"torch/fp32 ({self.meta.get('kind')})"
        self.reset()

    def reset(self) -> None:
        self._win: list[np.ndarray] = []
        self._fov = FovTracker()

    def update(self, frame: np.ndarray) -> tuple[bool, np.ndarray]:
        self._win = ([frame] * self.T if not self._win else self._win[1:] + [frame])
        x = self.torch.from_numpy(preprocess_window(self._win, self.size))
        with self.torch.no_grad():
            p = self.torch.sigmoid(self.model(x))[0, 0].numpy()
        m = self._fov.apply(frame, resize_mask((p >= self.thr).astype(np.uint8), frame.shape[:2]))
        return bool(m.any()), m


class DeployDetector:
    """An exported model folder through deploy.LumenDetector (mask only when a lumen is found);
    ``threshold``/``decision``: the manifest's and the default rule unless given."""

    def __init__(self, path: str, backend: str = "auto", precision: str = "auto",
                 threshold: float | None = None, decision: dict | None = None) -> None:
        self.det = LumenDetector(path, backend=backend, precision=precision,
                                 threshold=threshold, decision=decision)
        self.runtime = self.det.runtime

    def reset(self) -> None:
        self.det.reset()

    def update(self, frame: np.ndarray) -> tuple[bool, np.ndarray]:
        d = self.det.update(frame)
        return bool(d.found), (d.mask if d.found else np.zeros(frame.shape[:2], np.uint8))


class DarkestBaseline:
    runtime = "numpy/opencv"

    def __init__(self) -> None:
        self.det = DarkestRegionDetector()

    def reset(self) -> None:
        self.det.reset()

    def update(self, frame: np.ndarray) -> tuple[bool, np.ndarray]:
        d = self.det.update(frame)
        return bool(d.found), (d.mask if d.found else np.zeros(frame.shape[:2], np.uint8))


def make_detector(path: str, backend: str = "auto", precision: str = "auto"):
    p = Path(path)
    if not p.exists() and path != "reference":
        raise InputError(f"--model {path}: no such file or folder")
    if path == "reference" or (p / "manifest.json").is_file():
        return DeployDetector(path, backend, precision)
    return TorchDetector(path)


# -------------------------------------------------------------------------------- scoring
def source_of(case_id: str) -> str:
    """The source of a real-frame case: the name before the first '-' (``etis-12`` -> etis)."""
    return case_id.split("-", 1)[0]


def score_cases(det, cases, source=source_of) -> list[dict]:
    """One row per frame: found, DSC, centre error (px, % of width), the label's emptiness."""
    rows = []
    for c in cases:
        det.reset()
        fov = FovTracker()  # for the "border marked" column only
        for i in c.frames:
            img, gt = read_image(c.image_path(i)), read_mask(c.mask_path(i))
            found, m = det.update(img)
            border = 1 - fov.update(img)
            sc = scoring.frame_scores(m, gt)
            ce = sc["center_error_px"]
            rows.append({"case": c.case_id, "frame": i, "source": source(c.case_id),
                         "found": bool(found), **sc,
                         "center_error_pct": None if ce is None else 100 * ce / img.shape[1],
                         "area": float(m.mean()), "width": int(img.shape[1]),
                         "border_marked": float((m & border).sum() / max(1, border.sum()))})
    return rows


def _med(v):
    return None if not v else float(np.median(v))


def _mean(v):
    return None if not v else float(np.mean(v))


def summary(rows: list[dict]) -> dict:
    """The group's scores (see the module docstring); also the older keys finetune_recipe reads."""
    s = scoring.summarize_rows(rows)
    lum = [r for r in rows if not r["gt_empty"]]
    emp = [r for r in rows if r["gt_empty"]]
    hit = [r for r in lum if r["found"] and r["center_error_px"] is not None]
    ce = [r["center_error_px"] for r in rows if r["center_error_px"] is not None]
    pct = [r["center_error_pct"] for r in hit]
    within = [r for r in hit if r["center_error_pct"] <= WITHIN_PCT]
    dsc_l = [r["dsc"] if r["found"] else 0.0 for r in lum]
    return {"n_frames": len(rows), "n_lumen": len(lum), "n_empty": len(emp),
            "found_rate": None if not lum else sum(r["found"] for r in lum) / len(lum),
            "within_10pct": None if not lum else len(within) / len(lum),
            "within_10pct_frames": len(within),
            "center_error_pct_width_median": _med(pct), "center_error_pct_width_mean": _mean(pct),
            "dsc_lumen_median": _med(dsc_l), "dsc_lumen_mean": _mean(dsc_l),
            "no_lumen_fp_rate": None if not emp else sum(r["found"] for r in emp) / len(emp),
            "no_lumen_fp_frames": sum(r["found"] for r in emp),
            # the older keys (all frames; benchmarks/finetune_recipe.py reads them)
            "dsc_median": s["dsc"]["median"], "dsc_mean": s["dsc"]["mean"],
            "dsc_iqr": s["dsc"].get("iqr"),
            "center_error_px_median": _med(ce), "center_error_px_mean": _mean(ce),
            "center_error_px_iqr": s["center_error_px"].get("iqr"),
            "frames_with_centre_error": len(ce),
            "frames_without_centre": s["center_error_px"]["n_missing"],
            "lumen_fraction_median": float(np.median([r["area"] for r in rows])) if rows else None,
            "border_marked_fraction_max": max((r["border_marked"] for r in rows), default=0.0)}


def grouped(rows: list[dict]) -> dict:
    """{"overall": summary, "sources": {source: summary}}."""
    by: dict[str, list[dict]] = {}
    for r in rows:
        by.setdefault(r["source"], []).append(r)
    return {"overall": summary(rows), "sources": {k: summary(v) for k, v in sorted(by.items())}}


# -------------------------------------------------------------------------------- data
def label_sources(labels: Path = LABELS) -> dict:
    """sources.json without the per-frame lists (for the JSON's provenance block)."""
    p = labels / "sources.json"
    if not p.is_file():
        return {}
    doc = json.loads(p.read_text())
    return {n: {k: v for k, v in s.items() if k != "frames"} for n, s in doc["sources"].items()}


def real_sets(real: str | None, root: str, splits: list[str]) -> dict[str, tuple[list, dict]]:
    """The real-frame cases per split: --real DATA as one set, else ROOT/<split> datasets."""
    if real:
        return {"real": (load_dataset(real).cases, {"data": str(real)})}
    out = {}
    for sp in splits:
        d = Path(root) / sp
        if not (d / "dataset.json").is_file():
            raise InputError(
                f"--real-root {root}: no imported dataset {d} (build it with python "
                "benchmarks/real_frames_fetch.py --mirror DIR --out "
                f"{root} --import; sources: {LABELS / 'sources.json'})")
        out[sp] = (load_dataset(d).cases, {"data": str(d)})
    return out


def synth_cases(synth: str, names: str | None):
    ds = load_dataset(synth)
    ids = names.split(",") if names else list(ds.meta.get("test_cases") or [])
    if not ids:
        raise InputError(f"--synth {synth}: dataset.json lists no test_cases; pass --synth-cases")
    return [ds.case(c) for c in ids], {"data": str(synth), "cases": ids,
                                       "held_out_hue": ds.meta.get("held_out_hue")}


# -------------------------------------------------------------------------------- main
def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--model", action="append", default=[],
                    help="[NAME=]PATH: an exported model folder (model.onnx + manifest.json, e.g. "
                         "models/reference), a run folder, a checkpoint, or weights.pt+weights.json")
    ap.add_argument("--run", action="append", default=[], help="alias of --model (older form)")
    ap.add_argument("--detector", choices=("darkest",), help="only the dark-region baseline")
    ap.add_argument("--backend", default="auto", help="deploy backend (exported folders)")
    ap.add_argument("--precision", default="auto", help="deploy precision (exported folders)")
    ap.add_argument("--real-root", default=str(DEFAULT_REAL_ROOT),
                    help="folder with the imported tuning/ and heldout/ datasets")
    ap.add_argument("--split", action="append", choices=SPLITS,
                    help="only this split (repeatable; default both)")
    ap.add_argument("--real", help="one imported real-frame dataset instead of --real-root")
    ap.add_argument("--no-real", action="store_true", help="skip the real frames")
    ap.add_argument("--synth", help="synthetic dataset whose test_cases are added")
    ap.add_argument("--synth-cases", help="comma-separated case ids instead of test_cases")
    ap.add_argument("--out", default=str(RESULTS / "real_frames.json"), help="JSON file")
    return ap


def _specs(a) -> dict[str, str]:
    specs: dict[str, str] = {}
    for s in [*a.model, *a.run]:
        name, path = s.split("=", 1) if "=" in s else (Path(s.rstrip("/")).name or s, s)
        if name in specs or name == "darkest":
            raise InputError(f"--model {s}: name {name!r} used twice (use NAME=PATH)")
        specs[name] = path
    if a.detector == "darkest" and specs:
        raise InputError("--detector darkest runs the baseline alone; drop --model or it")
    return specs


def run(a) -> dict:
    specs = _specs(a)
    sets: dict[str, tuple[list, dict]] = {}
    if not a.no_real:
        sets.update(real_sets(a.real, a.real_root, a.split or list(SPLITS)))
    if a.synth:
        sets["synthetic_heldout"] = synth_cases(a.synth, a.synth_cases)
    if not sets:
        raise InputError("nothing to measure (--no-real and no --synth)")
    dets = {"darkest": DarkestBaseline()}
    for name, path in specs.items():
        dets[name] = make_detector(path, a.backend, a.precision)
    t0 = time.perf_counter()
    results: dict[str, dict] = {}
    for set_name, (cases, info) in sets.items():
        src = source_of if set_name != "synthetic_heldout" else (lambda _c: "synthetic")
        per = {n: score_cases(d, cases, src) for n, d in dets.items()}
        results[set_name] = {"data": info, "cases": [c.case_id for c in cases],
                             "summary": {n: grouped(r) for n, r in per.items()}, "rows": per}
    return {"when": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
            "machine": f"{platform.platform()}, {os.cpu_count()} CPUs",
            "command": "python benchmarks/real_frames.py " + " ".join(sys.argv[1:]),
            "models": {n: {"path": p, "runtime": dets[n].runtime} for n, p in specs.items()},
            "labels": label_sources(), "within_pct": WITHIN_PCT,
            "seconds": round(time.perf_counter() - t0, 1), "sets": results}


def fmt_cell(v, spec=".1f"):
    return "-" if v is None else format(v, spec)


def _pct(v):
    return "-" if v is None else f"{100 * v:.0f} %"


def _line(name: str, s: dict) -> str:
    return (f"{name:>22} | {s['n_lumen']:>3}/{s['n_empty']:<3} | {_pct(s['found_rate']):>5} | "
            f"{_pct(s['within_10pct']):>5} ({s['within_10pct_frames']}) | "
            f"{fmt_cell(s['center_error_pct_width_median']):>5} | "
            f"{fmt_cell(s['dsc_lumen_median'], '.2f'):>5} | {_pct(s['no_lumen_fp_rate']):>5}")


def main(argv: list[str] | None = None) -> int:
    a = _parser().parse_args(argv)
    try:
        out = run(a)
    except (InputError, DatasetError, OSError, ValueError) as e:
        print(f"real_frames: error: {e}", file=sys.stderr)
        return 2
    path = Path(a.out)
    write_json_atomic(path, out, sort_keys=False)
    for set_name, res in out["sets"].items():
        print(f"{set_name} ({len(res['cases'])} cases): detector/source | lumen/empty | found | "
              "centre within 10 % | median centre err % width | median DSC | no-lumen FP")
        for n, g in res["summary"].items():
            print(_line(f"{n} all", g["overall"]))
            for src, s in g["sources"].items():
                print(_line(f"{n} {src}", s))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
