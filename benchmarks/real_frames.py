"""Centre error and DSC on real endoscopy frames and on a synthetic held-out set, for a model
folder and for the dark-region baseline (``detector=darkest``), in one command:

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/real_frames.py --model models/reference
    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/real_frames.py --detector darkest
    .venv/bin/python benchmarks/real_frames.py --model ref=runs/reference/rounds/round_0/export/ensemble \\
        --model sf=runs/x/sf/final --synth data/synth --out benchmarks/results/real_frames_x.json

``--model`` takes ``[NAME=]PATH``: an exported model folder (``model.onnx`` + ``manifest.json``,
e.g. ``models/reference`` or a rounds export; run through ``deploy.LumenDetector`` exactly as on
the rig: its runtime choice, threshold, "no lumen" rule and field-of-view mask), or torch weights
(a run folder, a checkpoint, a folder with ``weights.pt`` + ``weights.json``; the deploy
preprocessing, the threshold of the checkpoint and the FOV mask of ``deploy.fov``). The
dark-region baseline is always reported beside them.

Real frames: by default the 24 CVC-EndoSceneStill frames listed in ``REAL_SOURCE`` (not in the
repository: fetch them into ``--frames``, see docs/results/2026-12-13-real-frames.md) with our
lumen polygons ``benchmarks/data/endoscene_mini_lumen_via.csv``, imported with the VIA importer
(``--empty skip``: the 9 frames with a visible lumen); ``--real DATA`` takes an imported dataset
instead. Synthetic held-out set: the ``test_cases`` of ``--synth`` (default ``data/synth``).

Every frame of every case in video order, one detector state per case (reset between cases, as
at the start of a video; the first frame fills the 3-frame window). Centre error: distance
between the moments centres of the detector's mask and of the ground truth in frame pixels (also
as a percentage of the frame width); a frame where the detector reports no lumen, or whose
ground truth is empty, has none and is counted. Writes JSON (default
``benchmarks/results/real_frames_<names>.json``); exit 2 with a one-line error on bad input.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from deploy.darkest import DarkestRegionDetector  # noqa: E402
from deploy.fov import FovTracker  # noqa: E402
from deploy.plumbing.fileio import write_json_atomic  # noqa: E402
from lumenseg.data.format import DatasetError, load_dataset, read_image, read_mask  # noqa: E402
from lumenseg.evaluation import scoring  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results"
ANNOTATIONS = ROOT / "benchmarks" / "data" / "endoscene_mini_lumen_via.csv"
DEFAULT_FRAMES = ROOT / "data" / "real_frames" / "endoscene_mini"
REAL_SOURCE = {
    "what": "24 CVC-EndoSceneStill colonoscopy frames (Vazquez et al. 2017, from CVC-ClinicDB / "
            "CVC-ColonDB, Hospital Clinic Barcelona / CVC), resized to 512x512 px by the "
            "repository below",
    "repository": "https://github.com/sarah-antillia/Tensorflow-Image-Segmentation-Pre-Augmented-"
                  "CVC-EndoSceneStill",
    "path": "projects/TensorflowSlightlyFlexibleUNet/EndoScene/mini_test/images/",
    "commit": "4c260cb",
    "licence": "repository: Apache-2.0; CVC-EndoSceneStill: research use with citation. The "
               "images are not committed here",
    "annotation": "benchmarks/data/endoscene_mini_lumen_via.csv: our lumen polygons (VIA 2 CSV), "
                  "one per frame on the 9 frames with a visible lumen, about +/-25 px at 512 px; "
                  "the repository's masks are polyp masks, not lumen masks",
}


class InputError(ValueError):
    """Bad command-line input: one line, exit 2."""


# -------------------------------------------------------------------------------- detectors
class _TorchDetector:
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

    def update(self, frame: np.ndarray) -> np.ndarray:
        from deploy.preprocess import preprocess_window, resize_mask

        self._win = ([frame] * self.T if not self._win else self._win[1:] + [frame])
        x = self.torch.from_numpy(preprocess_window(self._win, self.size))
        with self.torch.no_grad():
            p = self.torch.sigmoid(self.model(x))[0, 0].numpy()
        m = resize_mask((p >= self.thr).astype(np.uint8), frame.shape[:2])
        return self._fov.apply(frame, m)


class _DeployDetector:
    """An exported model folder through deploy.LumenDetector (mask only when a lumen is found)."""

    def __init__(self, path: str, backend: str, precision: str) -> None:
        from deploy import LumenDetector

        self.det = LumenDetector(path, backend=backend, precision=precision)
        self.runtime = self.det.runtime

    def reset(self) -> None:
        self.det.reset()

    def update(self, frame: np.ndarray) -> np.ndarray:
        d = self.det.update(frame)
        return d.mask if d.found else np.zeros(frame.shape[:2], np.uint8)


class _Darkest:
    runtime = "numpy/opencv"

    def __init__(self) -> None:
        self.det = DarkestRegionDetector()

    def reset(self) -> None:
        self.det.reset()

    def update(self, frame: np.ndarray) -> np.ndarray:
        d = self.det.update(frame)
        return d.mask if d.found else np.zeros(frame.shape[:2], np.uint8)


def make_detector(path: str, backend: str = "auto", precision: str = "auto"):
    p = Path(path)
    if not p.exists() and path != "reference":
        raise InputError(f"--model {path}: no such file or folder")
    if path == "reference" or (p / "manifest.json").is_file():
        return _DeployDetector(path, backend, precision)
    return _TorchDetector(path)


# -------------------------------------------------------------------------------- scoring
def score_cases(det, cases) -> list[dict]:
    rows = []
    for c in cases:
        det.reset()
        fov = FovTracker()  # for the "border marked" column only
        for i in c.frames:
            img, gt = read_image(c.image_path(i)), read_mask(c.mask_path(i))
            m = det.update(img)
            border = 1 - fov.update(img)
            rows.append({"case": c.case_id, "frame": i, **scoring.frame_scores(m, gt),
                         "area": float(m.mean()), "width": int(img.shape[1]),
                         "border_marked": float((m & border).sum() / max(1, border.sum()))})
    return rows


def summary(rows: list[dict]) -> dict:
    s = scoring.summarize_rows(rows)
    ce = [r["center_error_px"] for r in rows if r["center_error_px"] is not None]
    pct = [100 * r["center_error_px"] / r["width"] for r in rows
           if r["center_error_px"] is not None]
    return {"dsc_median": s["dsc"]["median"], "dsc_mean": s["dsc"]["mean"],
            "center_error_px_median": None if not ce else float(np.median(ce)),
            "center_error_px_mean": None if not ce else float(np.mean(ce)),
            "center_error_pct_width_median": None if not pct else float(np.median(pct)),
            "frames_with_centre_error": len(ce),
            "frames_without_centre": s["center_error_px"]["n_missing"],
            "detector_found_nothing": s["center_error_px"]["pred_empty_only"],
            "gt_empty": sum(1 for r in rows if r["gt_empty"]),
            "lumen_fraction_median": float(np.median([r["area"] for r in rows])),
            "border_marked_fraction_max": float(max(r["border_marked"] for r in rows)),
            "n_frames": len(rows)}


# -------------------------------------------------------------------------------- data
def real_cases(real: str | None, frames: str, annotations: str, tmp: Path):
    """The real-frame cases: an imported dataset, or the default frames + VIA polygons."""
    if real:
        return load_dataset(real).cases, {"data": str(real)}
    fdir = Path(frames)
    if not fdir.is_dir():
        raise InputError(
            f"--frames {fdir}: no such folder. Put the 24 jpgs of {REAL_SOURCE['path']} of "
            f"{REAL_SOURCE['repository']} (commit {REAL_SOURCE['commit']}) there, pass "
            "--real DATA (an imported dataset), or --no-real")
    from lumenseg.data.annotation_import import import_annotations

    out = tmp / "real"
    import_annotations("via", annotations, out, "skip", images=fdir, case="real")
    return load_dataset(out).cases, {"frames": str(fdir), "annotations": str(annotations),
                                     **REAL_SOURCE}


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
    ap.add_argument("--frames", default=str(DEFAULT_FRAMES), help="folder of the real frames")
    ap.add_argument("--annotations", default=str(ANNOTATIONS), help="VIA CSV of their lumen")
    ap.add_argument("--real", help="an imported real-frame dataset instead of --frames")
    ap.add_argument("--no-real", action="store_true", help="skip the real frames")
    ap.add_argument("--synth", default=str(ROOT / "data" / "synth"),
                    help="synthetic dataset whose test_cases are the held-out set")
    ap.add_argument("--synth-cases", help="comma-separated case ids instead of test_cases")
    ap.add_argument("--no-synth", action="store_true", help="skip the synthetic held-out set")
    ap.add_argument("--out", help="JSON file (default benchmarks/results/real_frames_<names>.json)")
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
    dets = {"darkest": _Darkest()}
    for name, path in specs.items():
        dets[name] = make_detector(path, a.backend, a.precision)
    sets: dict[str, tuple[list, dict]] = {}
    with tempfile.TemporaryDirectory(prefix="real_frames_") as tmp:
        if not a.no_real:
            sets["real"] = real_cases(a.real, a.frames, a.annotations, Path(tmp))
        if not a.no_synth:
            if not Path(a.synth).is_dir() and a.synth == str(ROOT / "data" / "synth"):
                print(f"note: {a.synth} not found (lumenseg-synth out=data/synth makes it); "
                      "synthetic held-out set skipped", file=sys.stderr)
            else:
                sets["synthetic_heldout"] = synth_cases(a.synth, a.synth_cases)
        if not sets:
            raise InputError("nothing to measure (--no-real and --no-synth)")
        t0 = time.perf_counter()
        results: dict[str, dict] = {}
        for set_name, (cases, info) in sets.items():
            per = {n: score_cases(d, cases) for n, d in dets.items()}
            results[set_name] = {"source": info, "cases": [c.case_id for c in cases],
                                 "summary": {n: summary(r) for n, r in per.items()},
                                 "rows": per}
    return {"when": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
            "machine": f"{platform.platform()}, {os.cpu_count()} CPUs",
            "command": "python benchmarks/real_frames.py " + " ".join(sys.argv[1:]),
            "models": {n: {"path": p, "runtime": dets[n].runtime} for n, p in specs.items()},
            "seconds": round(time.perf_counter() - t0, 1), "sets": results}


def _fmt(v, spec=".1f"):
    return "-" if v is None else format(v, spec)


def main(argv: list[str] | None = None) -> int:
    a = _parser().parse_args(argv)
    try:
        out = run(a)
    except (InputError, DatasetError, OSError, ValueError) as e:
        print(f"real_frames: error: {e}", file=sys.stderr)
        return 2
    names = "_".join(n for n in out["models"]) or "darkest"
    path = Path(a.out) if a.out else RESULTS / f"real_frames_{names}.json"
    write_json_atomic(path, out, sort_keys=False)
    for set_name, res in out["sets"].items():
        print(f"{set_name} ({len(res['cases'])} cases):")
        for n, s in res["summary"].items():
            print(f"  {n:>16}: median DSC {_fmt(s['dsc_median'], '.3f')}, median centre error "
                  f"{_fmt(s['center_error_px_median'])} px ({_fmt(s['center_error_pct_width_median'])}"
                  f" % of width) over {s['frames_with_centre_error']}/{s['n_frames']} frames "
                  f"(found nothing in {s['detector_found_nothing']}), median lumen fraction "
                  f"{s['lumen_fraction_median']:.3f}, border marked max "
                  f"{s['border_marked_fraction_max']:.3f}")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
