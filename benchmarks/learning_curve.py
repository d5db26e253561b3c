"""How many real frames to label: DSC and centre error after fine-tuning the reference model
(``train.init_from=reference``) on 0, 10, 25, 50, 100 labelled real frames, against training the
same network from scratch on the same frames (issue 26, part 4; ours, not the paper's).

    PYTHONPATH=$PWD python benchmarks/learning_curve.py \
        --tuning /work/realframes/data/tuning --heldout /work/realframes/data/heldout

Training frames come from ``--tuning`` only (the real set's tuning split), drawn as nested subsets
(the 10 are among the 25, ...), round-robin over the sources (the case id before its first ``-``).
Each training is the reference recipe (``experiment=reference``: SF+MF two-branch network, 160 px)
trained jointly for a fixed number of optimizer steps (``--steps``, batch 8), so every point
costs the same, and scored at its last step (no checkpoint choice: the 20 % of the chosen frames
that the trainer keeps for validation are only logged). A still is a case of 3 identical frames.
Scores are on ``--heldout`` (never trained on, and no choice of this script reads them), per
frame: DSC, centre error (px and % of the frame width; frames where the model finds nothing have
none and count against the found rate), found rate (a non-empty mask on a frame with a lumen).
A point needing more frames than the tuning split holds is reported as missing and the curve
stops there. Writes JSON to ``--out`` after every training, so an interrupted run keeps its points;
``--resume`` keeps the points already in ``--out`` (same tuning frames, order and schedule, else
exit 2) and trains only the others, in the order of ``--points`` (e.g. ``100,50,25,10``: the
largest first on a busy machine).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from deploy.plumbing.fileio import write_json_atomic
from deploy.preprocess import probability_mask
from lumenseg.data.format import load_dataset, read_json, read_mask, write_dataset_json
from lumenseg.paths import repo_commit

REPO = Path(__file__).resolve().parents[1]


def source_of(case_id: str) -> str:
    """The source of a real-set case: its id before the first ``-`` (``clinicdb-1183``)."""
    return case_id.split("-", 1)[0]


def nested_order(case_ids: list[str], seed: int) -> list[str]:
    """All cases in one order whose every prefix is balanced over the sources (round robin over
    each source's cases, shuffled with ``seed``)."""
    rng = np.random.default_rng(seed)
    by: dict[str, list[str]] = {}
    for c in sorted(case_ids):
        by.setdefault(source_of(c), []).append(c)
    queues = {s: list(rng.permutation(v)) for s, v in sorted(by.items())}
    order: list[str] = []
    while any(queues.values()):
        for s in sorted(queues):
            if queues[s]:
                order.append(str(queues[s].pop(0)))
    return order


STILL_COPIES = 3  # a still as a case of 3 identical frames: the MF window of a camera at rest


def make_subset(tuning: Path, cases: list[str], out: Path) -> Path:
    """A dataset folder of ``cases`` of ``tuning``, no test cases (all for training). Each case is
    a still (one frame), written as a case of ``STILL_COPIES`` identical frames (symlinks) so the
    three-frame window of MF is the still repeated, as the evaluation pads a one-frame case."""
    out.mkdir(parents=True, exist_ok=True)
    for c in cases:
        src, dst = (tuning / c).resolve(), out / c
        frames = sorted((src / "images").glob("*.png"))
        if len(frames) != 1:
            raise ValueError(f"{src}: expected a one-frame (still) case, found {len(frames)}")
        for sub in ("images", "masks"):
            (dst / sub).mkdir(parents=True, exist_ok=True)
            for k in range(STILL_COPIES):
                copy = dst / sub / f"{k:06d}.png"  # a copy: the dataset check refuses links
                if not copy.exists():              # that leave the case folder
                    shutil.copyfile(src / sub / frames[0].name, copy)
        meta = read_json(src / "case.json", "case.json")
        meta.update(n_frames=STILL_COPIES, still_copies=STILL_COPIES, copied_from=str(src))
        (dst / "case.json").write_text(json.dumps(meta, indent=1))
    write_dataset_json(out, out.name, cases, test_cases=[])
    return out


def train(data: Path, runs: Path, name: str, init: str, n_train: int, steps: int, lr: float,
          log: Path) -> Path:
    """One training of the reference recipe (subprocess, log to ``log``); its run folder."""
    epochs = max(1, math.ceil(steps * 8 / max(1, round(0.8 * n_train * STILL_COPIES))))
    argv = [sys.executable, "-m", "lumenseg.training.cli", "experiment=reference",
            "model=ensemble", "model.init_from_members=false", f"data.root={data}",
            f"runs_dir={runs}", f"name={name}", f"train.max_epochs={epochs}",
            f"train.early_stopping_patience={epochs}", f"train.lr={lr}",
            "data.split.test_fraction=0", "data.split.n_folds=2",
            "data.split.grouped_final=true"]  # val: whole stills, never a copy of a train one
    if init == "reference":
        argv.append("train.init_from=reference")
    env = dict(os.environ, PYTHONPATH=str(REPO), OMP_NUM_THREADS="1")
    with open(log, "w") as fh:
        rc = subprocess.call(argv, stdout=fh, stderr=subprocess.STDOUT, env=env, cwd=REPO)
    if rc != 0:
        raise RuntimeError(f"training {name} failed (exit {rc}), see {log}")
    return runs / name / "ensemble" / "final"


def score(model, meta: dict, heldout: Path) -> dict:
    """Per-frame and summary scores of a torch model on every frame of ``heldout``."""
    import torch

    from lumenseg.evaluation.evaluate import predict_model
    from lumenseg.evaluation.scoring import frame_scores  # lazy, as torch: the parent stays light

    ds = load_dataset(heldout)
    items = [(c.case_id, f) for c in ds.cases for f in c.frames]
    rows = []
    entry = {"model": model, "meta": meta}
    for (c, f), prob, thr in predict_model(entry, ds, items, 8, torch.device("cpu"), "false"):
        gt = read_mask(ds.case(c).mask_path(f))
        s = frame_scores(probability_mask(prob, gt.shape[:2], thr), gt)
        ce = s["center_error_px"]
        rows.append({"case": c, "frame": f, "source": source_of(c), "dsc": s["dsc"],
                     "center_error_px": ce, "gt_empty": s["gt_empty"],
                     "center_error_pct_width": None if ce is None else 100 * ce / gt.shape[1],
                     "found": not s["pred_empty"]})
    return {"summary": summarize(rows),
            "per_source": {s: summarize([r for r in rows if r["source"] == s])
                           for s in sorted({r["source"] for r in rows})},
            "rows": rows}


def summarize(rows: list[dict]) -> dict:
    """Median DSC, median centre error (% width, px), found rate, share within 10 % of width."""
    lum = [r for r in rows if not r["gt_empty"]]
    ce = [r["center_error_pct_width"] for r in lum if r["center_error_pct_width"] is not None]
    cpx = [r["center_error_px"] for r in lum if r["center_error_px"] is not None]

    def med(v):
        return float(np.median(v)) if v else None

    return {"n_frames": len(rows), "n_with_lumen": len(lum),
            "median_dsc": med([r["dsc"] for r in rows]),
            "mean_dsc": float(np.mean([r["dsc"] for r in rows])) if rows else None,
            "median_center_error_pct_width": med(ce), "median_center_error_px": med(cpx),
            "found_rate": (sum(r["found"] for r in lum) / len(lum)) if lum else None,
            "within_10pct_width": (sum(1 for v in ce if v <= 10) / len(lum)) if lum else None}


def rescore(out: Path, heldout: Path) -> int:
    """Score every point of ``out`` again on ``heldout`` (its trained runs, or the reference)."""
    from lumenseg.training.checkpoint import load_model
    from lumenseg.training.finetune import load_weights_model

    doc = json.loads(out.read_text())
    for pt in doc["points"]:
        if pt["run"] == "models/reference":
            model, meta = load_weights_model("reference")
        else:
            model, meta = load_model(Path(pt["run"]) / "checkpoint_latest.pt")
        pt.update(score(model, meta, heldout))
        print(f"[curve] rescored n={pt['n_frames']} {pt['init']}: "
              f"{pt['summary']['median_dsc']:.3f}", flush=True)
    ids = [c.case_id for c in load_dataset(heldout).cases]
    doc["heldout_scored"] = {"root": str(heldout), "n_cases": len(ids),
                             "per_source": {s: sum(source_of(c) == s for c in ids)
                                            for s in sorted({source_of(c) for c in ids})},
                             "date_utc": time.strftime("%Y-%m-%d %H:%M", time.gmtime())}
    write(out, doc)
    return 0


RESUME_KEYS = ("tuning", "tuning_frames", "order", "steps", "batch_size", "lr", "recipe")


def resumed_points(doc: dict, prev: dict, where: Path) -> list[dict]:
    """The points of an earlier run ``prev`` of the same curve as ``doc`` (same ``RESUME_KEYS``);
    a ValueError naming the first key that differs otherwise."""
    for k in RESUME_KEYS:
        if prev.get(k) != doc[k]:
            raise ValueError(f"--resume {where}: its {k!r} differs from this run's "
                             f"({str(prev.get(k))[:60]!r} vs {str(doc[k])[:60]!r})")
    return list(prev.get("points", []))


def write(out: Path, doc: dict) -> None:
    write_json_atomic(out, doc)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tuning", type=Path, required=True, help="labelled frames to train on")
    ap.add_argument("--heldout", type=Path, required=True, help="labelled frames to score on")
    ap.add_argument("--points", default="0,10,25,50,100", help="numbers of training frames")
    ap.add_argument("--steps", type=int, default=60, help="optimizer steps per training (batch 8)")
    ap.add_argument("--lr-finetune", type=float, default=1e-4)
    ap.add_argument("--lr-scratch", type=float, default=1e-3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--runs", type=Path, default=REPO / "runs" / "learning_curve")
    ap.add_argument("--out", type=Path, default=REPO / "benchmarks/results/learning_curve.json")
    ap.add_argument("--rescore", action="store_true",
                    help="train nothing: score every point of --out again on --heldout (all "
                         "points on the same frames when the held-out set grew during a run)")
    ap.add_argument("--resume", action="store_true",
                    help="keep the points already in --out (same curve) and train only the others")
    a = ap.parse_args(argv)
    if a.rescore:
        return rescore(a.out, a.heldout)
    import torch

    from lumenseg.training.checkpoint import load_model
    from lumenseg.training.finetune import load_weights_model

    torch.set_num_threads(1)
    pool = [c.case_id for c in load_dataset(a.tuning).cases]
    order = nested_order(pool, a.seed)
    points = [int(p) for p in a.points.split(",")]
    a.runs.mkdir(parents=True, exist_ok=True)
    doc = {"what": "learning curve: fine-tune reference vs from scratch on N real frames",
           "command": "python benchmarks/learning_curve.py " + " ".join(argv or sys.argv[1:]),
           "date_utc": time.strftime("%Y-%m-%d %H:%M", time.gmtime()), "commit": repo_commit(),
           "tuning": str(a.tuning), "heldout": str(a.heldout), "tuning_frames": len(pool),
           "steps": a.steps, "batch_size": 8, "lr": {"finetune": a.lr_finetune,
                                                     "scratch": a.lr_scratch},
           "recipe": "experiment=reference model=ensemble (joint, 160 px)", "order": order,
           "points": [], "missing": []}
    if a.resume and a.out.exists():
        try:
            prev = json.loads(a.out.read_text())
            doc["points"] = resumed_points(doc, prev, a.out)
        except (ValueError, OSError) as e:  # JSONDecodeError is a ValueError
            print(f"learning_curve: error: {e}", file=sys.stderr)
            return 2
        doc["runs"] = prev.get("runs", [{k: prev.get(k) for k in ("command", "date_utc",
                                                                  "commit")}])
        doc["runs"].append({k: doc[k] for k in ("command", "date_utc", "commit")})
    done = {(p["n_frames"], p["init"]) for p in doc["points"]}
    for n in points:
        if n > len(pool):
            doc["missing"].append({"n": n, "why": f"the tuning split holds {len(pool)} frames"})
            print(f"[curve] {n} frames: only {len(pool)} in {a.tuning}; the curve stops here",
                  flush=True)
            write(a.out, doc)
            break
        for init in ("reference", "scratch"):
            if (n == 0 and init == "scratch") or (n, init) in done:
                continue  # an untrained network: nothing to score; or kept from --resume
            t0 = time.perf_counter()
            if n == 0:
                model, meta = load_weights_model("reference")
                run = "models/reference"
            else:
                data = make_subset(a.tuning, order[:n], a.runs / f"data_{n}")
                name = f"{init}_{n}"
                lr = a.lr_finetune if init == "reference" else a.lr_scratch
                run_dir = train(data, a.runs, name, init, n, a.steps, lr,
                                a.runs / f"{name}.log")
                model, meta = load_model(run_dir / "checkpoint_latest.pt")  # the last step
                run = str(run_dir)
            res = score(model, meta, a.heldout)
            pt = {"n_frames": n, "init": init, "run": run, "train_cases": order[:n],
                  "wall_s": time.perf_counter() - t0, **res}
            doc["points"].append(pt)
            s = res["summary"]
            print(f"[curve] n={n} {init}: median DSC {s['median_dsc']:.3f}, centre error "
                  f"{s['median_center_error_pct_width']} % width, found {s['found_rate']}",
                  flush=True)
            write(a.out, doc)
    write(a.out, doc)
    print(json.dumps([{k: p[k] for k in ("n_frames", "init")} | p["summary"]
                      for p in doc["points"]], indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
