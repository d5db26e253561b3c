"""The "bring your own 200 frames" fine-tuning recipe, measured on an appearance the source model
never saw: from scratch vs ``train.init_from`` vs ``train.init_from`` + ``freeze_encoder_epochs``.

    OMP_NUM_THREADS=1 nice -n 10 .venv/bin/python benchmarks/finetune_recipe.py \\
        --model models/reference --epochs 6 --image-size 128

``--model``: the pretrained model: a published folder (``weights.pt`` + ``weights.json``, e.g.
``models/reference``), a run folder or a checkpoint; an ensemble source gives the ``--kind``
branch (default sf). What it does, all under ``--work`` (default ``runs/finetune_recipe``):

1. the "user's scope": ``lumenseg-synth`` cases of an appearance no training case has (every
   case the held-out hue 150 deg, the real-frame effects of ``servo/world/realism.py`` in every
   case and an octagonal field-of-view border; ``--cases`` x ``--frames`` frames at
   ``--width`` x ``--height`` px). The first half of the cases (200 frames by default) are the
   user's annotated frames (70/30 train/val, random frames as the recipe does), the second half
   the held-out test set (whole cases, never trained on);
2. three trainings of the same model (``model.filters`` of the source), the same ``--epochs``
   (early stopping off) and seed: ``scratch`` (lr ``--lr-scratch``), ``init_from`` (lr
   ``--lr-ft``) and ``init_from_freeze`` (the same + ``train.freeze_encoder_epochs=--freeze``);
3. each, the source model without fine-tuning (``zero_shot``) and ``detector=darkest`` on the
   test cases, frame by frame through the deploy preprocessing and the field-of-view mask
   (``benchmarks/real_frames.py``'s scoring): median DSC and centre error (px of the frame).

Writes ``--out`` (default ``benchmarks/results/finetune_recipe.json``). CPU cost: about
(3 x epochs x 140 train + 60 val frames) at ``--image-size``; the run prints seconds per stage.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
from benchmarks.real_frames import DarkestBaseline, TorchDetector, fmt_cell, score_cases, summary  # noqa: E402
from deploy.plumbing.config import CONFIG_DIR  # noqa: E402
from lumenseg.data.format import DatasetError, load_dataset, write_json_atomic  # noqa: E402
from lumenseg.data.synth import synthesize  # noqa: E402
from lumenseg.training import train  # noqa: E402
from lumenseg.training.finetune import read_weights, resolve_init_path  # noqa: E402

VARIANTS = ("scratch", "init_from", "init_from_freeze")


def _compose(name: str, overrides: list[str]):
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(str(CONFIG_DIR), version_base="1.3"):
        return compose(name, overrides=overrides)


def make_unseen_dataset(out: Path, cases: int, frames: int, width: int, height: int,
                        seed: int) -> dict:
    """The unseen-appearance dataset (see the module docstring); reused when it exists."""
    if (out / "dataset.json").is_file():
        return {"out": str(out), "reused": True}

    ov = [f"out={out}", f"cases={cases}", f"frames={frames}", f"test_cases={cases}",
          f"seed={seed}", "border.share=1.0", "border.kinds=[octagon]", "realism.share=1.0",
          f"camera.width={width}", f"camera.height={height}"]
    t0 = time.perf_counter()
    s = synthesize(_compose("synth", ov))
    return {"out": str(out), "overrides": ov, "seconds": round(time.perf_counter() - t0, 1),
            "frames": s["frames"], "empty_masks": s["empty_masks"]}


def split_cases(root: Path) -> tuple[list[str], list[str]]:
    ids = load_dataset(root).meta["cases"]
    n = len(ids) // 2
    if n < 1:
        raise DatasetError(f"{root}: needs at least 2 cases (user's frames + test set)")
    return ids[:n], ids[n:]


def source_info(model: str, kind: str) -> dict:
    path = resolve_init_path(model, kind)
    meta = read_weights(path)["meta"]
    filters = meta.get("member_filters", {}).get(kind) if isinstance(
        meta.get("member_filters"), dict) else None
    return {"path": str(path), "kind": meta["kind"], "filters": list(filters or meta["filters"]),
            "mf_stem": meta.get("mf_stem", "conv3d"), "image_size": list(meta["image_size"]),
            "n_frames": int(meta.get("n_frames", 3))}


def train_variant(name: str, a, data: Path, user: list[str], test: list[str], src: dict) -> dict:
    ov = [f"name={name}", f"runs_dir={Path(a.work) / 'runs'}", f"data.root={data}",
          f"model={a.kind}", f"model.filters=[{','.join(map(str, src['filters']))}]",
          f"model.mf_stem={src['mf_stem']}", f"data.image_size={a.image_size}",
          f"data.n_frames={src['n_frames']}", f"train.max_epochs={a.epochs}",
          "train.early_stopping_patience=1000", f"train.batch_size={a.batch_size}",
          "data.workers=0", "train.progress=false", f"threads={a.threads}", f"seed={a.seed}",
          f"data.augment.realism={a.realism}", f"data.split.test_cases=[{','.join(test)}]",
          f"data.split.n_folds={max(2, min(3, len(user)))}"]  # folds unused, but checked
    if name == "scratch":
        ov.append(f"train.lr={a.lr_scratch}")
    else:
        ov += [f"train.lr={a.lr_ft}", f"train.init_from={src['path']}"]
        if name == "init_from_freeze":
            ov.append(f"train.freeze_encoder_epochs={a.freeze}")
    t0 = time.perf_counter()
    r = train(_compose("train", ov))
    return {"run_dir": r["run_dir"], "best_val_dsc": r.get("best_val_dsc"),
            "epochs": r.get("epochs"), "seconds": round(time.perf_counter() - t0, 1),
            "overrides": ov}


def _iqr(v: list[float]) -> float | None:
    return None if not v else float(np.percentile(v, 75) - np.percentile(v, 25))


def _row(s: dict, rows: list[dict]) -> dict:
    d = [r["dsc"] for r in rows]
    ce = [r["center_error_px"] for r in rows if r["center_error_px"] is not None]
    q = _iqr
    return {**s, "dsc_iqr": q(d), "center_error_px_iqr": q(ce)}


def run(a) -> dict:
    work = Path(a.work)
    data = Path(a.data) if a.data else work / "unseen"
    t0 = time.perf_counter()
    src = source_info(a.model, a.kind)
    made = make_unseen_dataset(data, a.cases, a.frames, a.width, a.height, a.seed)
    user, test = split_cases(data)
    ds = load_dataset(data)
    test_cases = [ds.case(c) for c in test]
    results: dict[str, dict] = {}
    for name, det in (("zero_shot", TorchDetector(a.model)), ("darkest", DarkestBaseline())):
        rows = score_cases(det, test_cases)
        results[name] = {"summary": _row(summary(rows), rows)}
    for name in VARIANTS:
        tr = train_variant(name, a, data, user, test, src)
        rows = score_cases(TorchDetector(tr["run_dir"]), test_cases)
        results[name] = {"train": tr, "summary": _row(summary(rows), rows)}
        s = results[name]["summary"]
        print(f"{name}: median DSC {fmt_cell(s['dsc_median'], '.3f')}, median centre error "
              f"{fmt_cell(s['center_error_px_median'])} px (trained in {tr['seconds']} s)", flush=True)
    n_user = sum(len(ds.case(c).frames) for c in user)
    return {"when": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
            "machine": f"{platform.platform()}, {os.cpu_count()} CPUs, {a.threads} torch thread(s)",
            "command": "python benchmarks/finetune_recipe.py " + " ".join(sys.argv[1:]),
            "source": src, "data": {**made, "root": str(data), "user_cases": user,
                                    "user_frames": n_user, "test_cases": test,
                                    "test_frames": sum(len(c.frames) for c in test_cases)},
            "settings": {k: getattr(a, k) for k in ("kind", "image_size", "epochs", "lr_scratch",
                                                    "lr_ft", "freeze", "batch_size", "realism",
                                                    "seed")},
            "seconds": round(time.perf_counter() - t0, 1), "results": results}


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--model", required=True, help="pretrained model (models/reference, a run "
                                                   "folder, a checkpoint)")
    ap.add_argument("--kind", default="sf", choices=("sf", "mf", "ensemble"))
    ap.add_argument("--work", default=str(ROOT / "runs" / "finetune_recipe"))
    ap.add_argument("--data", help="an existing unseen-appearance dataset (default: made in --work)")
    ap.add_argument("--cases", type=int, default=10)
    ap.add_argument("--frames", type=int, default=40, help="frames per case")
    ap.add_argument("--width", type=int, default=160)
    ap.add_argument("--height", type=int, default=120)
    ap.add_argument("--image-size", type=int, default=None, help="network input (default: the "
                                                                 "source model's)")
    ap.add_argument("--epochs", type=int, default=8)
    ap.add_argument("--lr-scratch", type=float, default=1e-3)
    ap.add_argument("--lr-ft", type=float, default=1e-4)
    ap.add_argument("--freeze", type=int, default=2, help="freeze_encoder_epochs of the 3rd variant")
    ap.add_argument("--batch-size", type=int, default=8)
    ap.add_argument("--realism", type=float, default=0.5, help="data.augment.realism")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "finetune_recipe.json"))
    return ap


def main(argv: list[str] | None = None) -> int:
    a = _parser().parse_args(argv)
    try:
        if a.image_size is None:
            a.image_size = int(read_weights(resolve_init_path(a.model, a.kind))["meta"][
                "image_size"][0])
        out = run(a)
    except (DatasetError, OSError, ValueError) as e:
        print(f"finetune_recipe: error: {e}", file=sys.stderr)
        return 2
    write_json_atomic(Path(a.out), out)
    print(f"{'model':>18} | median DSC (IQR) | median centre error px (IQR) | mean | no centre")
    for n, r in out["results"].items():
        s = r["summary"]
        print(f"{n:>18} | {fmt_cell(s['dsc_median'], '.3f')} ({fmt_cell(s['dsc_iqr'], '.3f')}) | "
              f"{fmt_cell(s['center_error_px_median'])} ({fmt_cell(s['center_error_px_iqr'])}) | "
              f"{fmt_cell(s['center_error_px_mean'])} | {s['frames_without_centre']}/{s['n_frames']}")
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
