"""Test-set evaluation of SF, MF and the ensemble: predictions, scores, tests, report, figures.

Every check that can fail (splits leaking a test case, an empty test set, an untrained model, a
checkpoint of another kind or input size) runs in :func:`preflight`, before any inference.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import cv2
import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from torch.utils.data import DataLoader

from deploy.plumbing.fileio import atomic_path, write_json_atomic
from deploy.plumbing.runlock import run_lock
from deploy.preprocess import image_hw, probability_mask
from deploy.reference import resolve_model_path
from deploy.sources import read_image
from lumenseg.data.case_fov import case_fov_mask
from lumenseg.data.dataset import SequenceDataset
from lumenseg.data.format import DatasetError, read_json, read_mask
from lumenseg.data.format import load_dataset as _load_dataset
from lumenseg.data.splits import ensure_splits, load_splits, split_items
from lumenseg.evaluation import plots, report, scoring, stats
from lumenseg.evaluation.baseline import (
    append_section,
    baseline_rows,
    baseline_section,
    check_baselines,
)
from lumenseg.evaluation.deployed import (
    detector_entry,
    is_model_folder,
    model_key,
    predict_detector,
)
from lumenseg.paths import repo_commit
from lumenseg.training.checkpoint import CheckpointError, checkpoint_path, load_model
from lumenseg.training.distributed import resolve_device
from lumenseg.training.precision import (
    autocast,
    input_channels_last,
    prepare_model,
    resolve_precision,
)
from lumenseg.training.validate import check_data

KINDS = ("sf", "mf", "ensemble")
EXPECTED_KIND = {"sf": "sf", "mf": "mf", "ensemble": "ensemble", "average": "ensemble"}


class EvaluationError(ValueError):
    """Bad input for the evaluation, found before any work starts."""


CASES = ("test", "all")  # evaluate.cases


def model_specs(cfg: DictConfig) -> dict:
    """{name: run folder, checkpoint, model folder or .onnx}: ``model_path=`` alone when given
    (named ``reference`` or after its folder), else ``evaluate.models`` (None values skipped)."""
    mp = OmegaConf.select(cfg, "model_path", default=None)
    if mp is not None:
        return {model_key(str(mp)): str(mp)}
    return {k: v for k, v in dict(cfg.evaluate.models).items() if v is not None}


def _frames(cfg: DictConfig, torch_kinds: list[str]) -> tuple:
    """(splits or None, splits path or None, dataset, items) of ``evaluate.cases``."""
    cases = str(OmegaConf.select(cfg, "evaluate.cases", default="test"))
    if cases not in CASES:
        raise EvaluationError(f"evaluate.cases={cases}: expected one of {', '.join(CASES)}")
    if cases == "all":  # a test-only dataset: every frame, no splits, windows padded at starts
        check_data(cfg, [])
        ds = _load_dataset(cfg.data.root)
        items = [(c.case_id, f) for c in ds.cases for f in c.frames]
        if not items:
            raise EvaluationError(f"data.root={cfg.data.root}: the dataset has no frames")
        return None, None, ds, items
    check_data(cfg, torch_kinds)
    splits_path = ensure_splits(cfg.data, cfg.runs_dir, cfg.name)  # leaks -> DatasetError
    splits = load_splits(splits_path)
    ds = _load_dataset(cfg.data.root)
    ds_ids = {c.case_id for c in ds.cases}
    if not splits["test"]:
        raise EvaluationError(f"{splits_path}: the test set has no cases (score a test-only "
                              "dataset with evaluate.cases=all)")
    missing = sorted(set(splits["test"]) - ds_ids)
    if missing:
        raise EvaluationError(f"{splits_path}: test cases {missing} are not in {cfg.data.root}")
    _, items = split_items(splits, ds, "test")
    if not items:
        raise EvaluationError(
            f"{splits_path}: the test cases {splits['test']} have no frames in {cfg.data.root}")
    return splits, splits_path, ds, items


def preflight(cfg: DictConfig) -> dict:
    """Validate splits (or ``evaluate.cases=all``), frames and models; return what the
    evaluation needs."""
    ev = cfg.evaluate
    specs = model_specs(cfg)
    torch_kinds = [k for k, v in specs.items() if not is_model_folder(v)]
    splits, splits_path, ds, items = _frames(cfg, torch_kinds)
    want = list(image_hw(cfg.data.image_size)) if cfg.data.get("image_size") is not None else None
    models = {}
    for key, run in specs.items():
        if is_model_folder(run):  # an exported model: the deployed detector (deployed.py)
            try:
                models[key] = detector_entry(key, run)
            except ValueError as e:
                where = "model_path" if OmegaConf.select(cfg, "model_path") else \
                    f"evaluate.models.{key}"
                raise EvaluationError(f"{where}={run}: {e}") from None
            continue
        path = checkpoint_path(run, ev.checkpoint) if Path(run).is_dir() else Path(run)
        if not path.is_file():
            raise EvaluationError(
                f"evaluate.models.{key}: {path} does not exist: model {key!r} was never trained "
                f"(train it, e.g. `lumenseg-train model={key} split=final name={cfg.name}`, or run "
                f"`lumenseg-ablate`; an exported model is scored with model_path=FOLDER)")
        try:
            model, meta = load_model(path)
        except CheckpointError as e:
            raise EvaluationError(f"evaluate.models.{key}: {e}") from e
        if meta["kind"] != EXPECTED_KIND.get(key, meta["kind"]):
            raise EvaluationError(
                f"evaluate.models.{key}: {path} holds a {meta['kind']!r} model, expected "
                f"{EXPECTED_KIND[key]!r}")
        size = list(image_hw(meta["image_size"]))
        if want is not None and size != want:
            raise EvaluationError(
                f"evaluate.models.{key}: {path} was trained at input size {size}, but "
                f"data.image_size is {want}; pass data.image_size={size[0]} (or the same "
                f"experiment= preset as for training)")
        models[key] = {"model": model, "meta": meta, "path": path}
    try:
        check_baselines(ev.get("baselines") or [])
    except ValueError as e:
        raise EvaluationError(str(e)) from None
    if not models:
        raise EvaluationError("evaluate.models: no model to evaluate")
    return {"splits": splits, "splits_path": splits_path, "ds": ds, "items": items,
            "models": models}


def checkpoint_fingerprints(cfg: DictConfig) -> dict:
    """{model: {path, size, mtime_ns}} of the checkpoints (or model.onnx files) the evaluation
    reads (None if missing)."""
    out = {}
    for key, run in model_specs(cfg).items():
        if is_model_folder(run):
            try:
                p = resolve_model_path(run)
            except ValueError:
                out[key] = None
                continue
            p = p / "model.onnx" if p.is_dir() else p
        else:
            p = checkpoint_path(run, cfg.evaluate.checkpoint) if Path(run).is_dir() \
                else Path(run)
        st = p.stat() if p.is_file() else None
        out[key] = None if st is None else {"path": str(p), "size": st.st_size,
                                            "mtime_ns": st.st_mtime_ns}
    return out


def _write_png(path: Path, mask: np.ndarray) -> None:
    with atomic_path(path, suffix=".png") as tmp:
        if not cv2.imwrite(str(tmp), (mask > 0).astype(np.uint8) * 255):
            raise OSError(f"{path}: could not write PNG")


@torch.no_grad()
def predict_model(entry: Mapping, ds, items, batch_size: int, device: torch.device,
                  amp: object = "false"):
    """Yield ((case, frame), lumen probability float32 at the network input size, threshold)
    for every item.

    ``amp``: auto | true | false, the training rule (lumenseg.training.precision): bf16 autocast
    and channels_last on CUDA and on CPUs with AVX512-BF16/AMX when auto."""
    meta = entry["meta"]
    prec = resolve_precision(device, amp, amp, key="evaluate")
    model = prepare_model(entry["model"].to(device), prec)
    cases = sorted({c for c, _ in items})
    data = SequenceDataset([ds.case(c) for c in cases], n_frames=int(meta.get("n_frames", 3)),
                           image_size=image_hw(meta["image_size"]), items=items)
    thr = float(meta.get("threshold", 0.5))
    loader = DataLoader(data, batch_size=batch_size, shuffle=False, num_workers=0)
    for batch in loader:
        with autocast(device, prec.amp):
            logits = model(input_channels_last(batch["frames"].to(device), prec.channels_last))
        prob = torch.sigmoid(logits.float()).cpu().numpy()[:, 0]
        for c, f, p in zip(batch["case"], batch["frame"].tolist(), prob, strict=True):
            yield (c, int(f)), p, thr


def _hyperparameters(cfg: DictConfig, models: Mapping) -> dict:
    out: dict = {}
    cv_summary = Path(cfg.runs_dir) / cfg.name / "cv" / "summary.json"
    if cv_summary.is_file():
        cv = read_json(cv_summary, "cv summary")
        out["cv"] = {k: v.get("chosen") for k, v in cv.get("models", {}).items()}
        out["cv_summary"] = str(cv_summary)
    runs = {}
    for key, e in models.items():
        if e.get("kind") == "detector":
            runs[key] = {"checkpoint": str(e["path"]), "image_size": e["meta"]["image_size"],
                         "exported": True, "runtime": e["meta"]["runtime"]}
            continue
        conf = Path(e["path"]).parent / "config.yaml"
        info = {"checkpoint": str(e["path"]), "image_size": list(image_hw(e["meta"]["image_size"])),
                "filters": list(e["meta"].get("filters", [])), "split": e["meta"].get("split")}
        if conf.is_file():
            c = OmegaConf.load(conf)
            mode = e["meta"].get("mode") or OmegaConf.select(c, "model.mode") or (
                "joint" if OmegaConf.select(c, "model.train_end_to_end", default=False)
                else "average")
            if e["meta"]["kind"] == "ensemble" and mode == "average":
                info["assembled"] = True
                info["members"] = dict(e["meta"].get("members") or {})
            else:
                for k in ("lr", "batch_size", "max_epochs"):
                    v = OmegaConf.select(c, f"train.{k}")
                    if v is not None:
                        info[k] = v
                if e["meta"]["kind"] == "ensemble":  # joint: fine-tuned from the members
                    info["joint"] = True
                    info["members"] = dict(e["meta"].get("members") or {})
                    scale = OmegaConf.select(c, "model.joint.lr_scale", default=1.0)
                    if "lr" in info and scale is not None:
                        info["lr"] = float(info["lr"]) * float(scale)
                    ep = OmegaConf.select(c, "model.joint.max_epochs", default=None)
                    if ep is not None:
                        info["max_epochs"] = int(ep)
        runs[key] = info
    out["runs"] = runs
    return out


def _tests(groups: Mapping[str, list[float]]) -> dict:
    return stats.compare(groups)


def build_summary(rows: Mapping[str, list[dict]], meta: Mapping) -> dict:
    """summary.json content from per-frame rows {model: [row, ...]} (rows in the same frame order)."""
    names = list(rows)
    dsc = {k: [r["dsc"] for r in rows[k]] for k in names}
    per_case = {k: scoring.per_case(rows[k]) for k in names}
    case_groups = {k: list(per_case[k].values()) for k in names}
    return {
        **dict(meta),
        "models": names,
        "rows": {k: list(rows[k]) for k in names},
        "metrics": {k: scoring.summarize_rows(rows[k]) for k in names},
        "per_case": per_case,
        "tests": {**_tests(dsc), "metric": "dsc", "unit": "frame",
                  "per_case": {**_tests(case_groups), "metric": "median dsc per case",
                               "unit": "case"}},
    }


def run_evaluation(cfg: DictConfig) -> dict:
    """Evaluate every model of ``cfg.evaluate.models`` on the test frames; write all outputs.

    The output folder is locked for the evaluation (deploy.plumbing.runlock): a second evaluation into
    it exits 2 naming the holder. ``threads``: torch's CPU threads, as in lumenseg-train."""
    if cfg.get("threads"):
        torch.set_num_threads(int(cfg.threads))
    pre = preflight(cfg)
    with run_lock(cfg.evaluate.out_dir, "evaluation"):
        return _run_evaluation(cfg, pre)


def _dsc_by_frame(rows: Mapping[str, list[dict]]) -> dict[str, list[float]]:
    """{name: per-frame DSC in (case, frame) order}: groups paired by frame."""
    return {k: [r["dsc"] for r in sorted(v, key=lambda r: (r["case"], r["frame"]))]
            for k, v in rows.items()}


def _predictions(entry: Mapping, ds, items, ev, dev, amp, gts: dict, fov_of):
    """Yield ((case, frame), frame-size {0,1} prediction, extra row fields) of one model; the
    ground truth of each frame is read into ``gts``; a network's mask is cleared outside the
    case's field of view (``fov_of``; an exported model applies its detector's own)."""
    def gt(c: str, f: int) -> np.ndarray:
        if (c, f) not in gts:
            gts[(c, f)] = read_mask(ds.case(c).mask_path(f))
        return gts[(c, f)]

    if entry.get("kind") == "detector":
        for (c, f), mask, found, reason in predict_detector(entry, ds, items):
            if mask.shape != gt(c, f).shape:
                raise EvaluationError(f"{ds.case(c).mask_path(f)}: mask {gt(c, f).shape} but "
                                      f"image {mask.shape}")
            yield (c, f), mask, {"found": found, "reason": reason}
        return
    for (c, f), prob, thr in predict_model(entry, ds, items, int(ev.batch_size), dev, amp):
        full = probability_mask(prob, gt(c, f).shape[:2], thr)  # the detector's rule
        fov = fov_of(c, full.shape[:2])
        if fov is not None:  # nothing outside the field of view is lumen (deploy.fov)
            full = full & fov
        yield (c, f), full, {"found": bool(full.any())}


def _run_evaluation(cfg: DictConfig, pre: dict) -> dict:
    ev = cfg.evaluate
    out = Path(ev.out_dir)
    ds, items = pre["ds"], pre["items"]
    dev = resolve_device(str(ev.device))  # training's rule
    n_ov = int(ev.n_overlays)
    pick = set(items[i] for i in np.linspace(0, len(items) - 1, min(n_ov, len(items))).astype(int))
    gts = {}
    samples = {it: {"title": f"{it[0]} #{it[1]}", "preds": {}} for it in sorted(pick)}
    rows: dict[str, list[dict]] = {}
    fovs: dict[tuple[str, tuple[int, int]], np.ndarray | None] = {}

    def fov_of(c: str, shape: tuple[int, int]) -> np.ndarray | None:
        """The case's field of view (its case.json record, as the labels were cleared)."""
        if (c, shape) not in fovs:
            fovs[(c, shape)] = case_fov_mask(ds.case(c).meta, shape)
        return fovs[(c, shape)]

    for key, entry in pre["models"].items():
        print(f"[evaluate] {key}: {len(items)} test frames from {entry['path']}", flush=True)
        rows[key] = []
        amp = ev.amp
        print(f"[evaluate] {key}: " + (entry["meta"]["runtime"] + " (deploy.LumenDetector)"
              if entry.get("kind") == "detector"
              else resolve_precision(dev, amp, amp, key="evaluate").describe()), flush=True)
        for (c, f), full, extra in _predictions(entry, ds, items, ev, dev, amp, gts, fov_of):
            row = {"case": c, "frame": f, **scoring.frame_scores(full, gts[(c, f)]), **extra}
            rows[key].append(row)
            if ev.save_predictions:
                _write_png(out / "predictions" / key / c / f"{f:06d}.png", full)
            if (c, f) in samples:
                samples[(c, f)]["preds"][key] = (full, row["dsc"])
    all_cases = pre["splits"] is None
    meta = {
        "name": cfg.name, "dataset": str(ds.root), "dataset_name": ds.meta.get("name"),
        "test_cases": sorted({c for c, _ in items}) if all_cases else list(pre["splits"]["test"]),
        "cases": "all" if all_cases else "test", "n_frames": len(items),
        "splits": None if all_cases else str(pre["splits_path"]), "commit": repo_commit(),
        "checkpoints": checkpoint_fingerprints(cfg),
        "hyperparameters": _hyperparameters(cfg, pre["models"]),
        "definitions": scoring.__doc__.strip().splitlines()[2:],
    }
    summary = build_summary(rows, meta)

    def gt_of(c: str, f: int) -> np.ndarray:
        if (c, f) not in gts:
            gts[(c, f)] = read_mask(ds.case(c).mask_path(f))
        return gts[(c, f)]

    base = {b: baseline_rows(b, ds, items, gt_of) for b in ev.get("baselines") or []}
    summary["baselines"] = {b: {"metrics": scoring.summarize_rows(r), "rows": r}
                            for b, r in base.items()}
    if base:  # networks and baselines together (paired by frame), beside the networks' tests
        summary["tests_with_baselines"] = {**stats.compare(_dsc_by_frame(
            {**rows, **{f"{b} (baseline)": r for b, r in base.items()}})),
            "metric": "dsc", "unit": "frame"}
    write_json_atomic(out / "summary.json", summary)
    kw = summary["tests"]["kruskal"]
    title = f"{ds.meta.get('name', '')}: {len(items)} test frames"
    if kw["p"] is not None:
        title += f", Kruskal-Wallis p = {kw['p']:.3g}"
    plots.dsc_boxplot({k: [r["dsc"] for r in rows[k]] for k in rows}, out / "dsc_boxplot.png",
                      title)
    for it, s in samples.items():
        s["image"] = read_image(ds.case(it[0]).image_path(it[1]), DatasetError)
        s["gt"] = gts[it]
    if samples:  # evaluate.n_overlays=0: no montage
        plots.overlay_montage(list(samples.values()), out / "overlays.png")
    report.write_report(summary, out / "report.md")
    if base:
        append_section(out / "report.md", baseline_section(
            {b: v["metrics"] for b, v in summary["baselines"].items()}, summary["metrics"])
            + "\nThe tests with the baselines as groups (per-frame DSC):\n\n"
            + report.tests_section(summary["tests_with_baselines"], "frame") + "\n")
    print(f"[evaluate] report: {out / 'report.md'}", flush=True)
    return summary


__all__ = ["DatasetError", "EvaluationError", "build_summary", "preflight", "run_evaluation"]
