"""``lumenseg-collect task=rounds``: train -> export -> closed loop -> collect -> merge -> retrain.

Round k (k = 0 .. rounds.n - 1), everything under ``rounds.dir`` and skipped when done:

1. data: ``data_0`` is ``rounds.base_data`` (plus, with ``rounds.oracle_trials`` > 0, the views
   of that many perturbed oracle trials, ``loop_oracle/``); ``data_k`` = those + the views
   collected in rounds < k (hard links, so no frame is copied twice). The base dataset's ``test_cases`` stay
   the test set of every round (collected views never are), so held-out DSCs compare.
2. train and evaluate: the ablation without CV (``lumenseg-ablate ablate.cv=false``) in
   ``round_<k>/`` (SF, MF, the joint ensemble, the plain average; the same statistics).
3. export the ensemble to ``round_<k>/export/ensemble`` (parity-checked).
4. closed loop: ``collect.eval_trials`` unperturbed navigation trials with that model
   (``round_<k>/closed_loop/closed_loop.json``).
5. collect (not after the last round): perturbed trials with that model (``rounds.collect_with:
   model``) or the oracle, written to ``loop_<k>/``.

``rounds.json`` (in ``rounds.dir``) has one row per round: dataset size and empty-mask fraction,
held-out median DSC per model, and the closed-loop summary (goal rate, contacts, contact time,
MAE). The rounds must show the improvement, they do not assume it.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import time
from pathlib import Path

from omegaconf import OmegaConf

from deploy.plumbing.config import CONFIG_DIR, plain_config
from deploy.plumbing.fileio import write_json_atomic as _write_json
from lumenseg.collection.collect import closed_loop, collect, log
from lumenseg.data.check import check_dataset
from lumenseg.data.format import DATASET_JSON, DatasetError, read_json, write_dataset_json


def _cpu_seconds() -> float:
    """CPU seconds of this process and its finished children (each round trains in a child)."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def _link_or_copy(src: str, dst: str) -> None:
    try:
        os.link(src, dst)
    except OSError:
        shutil.copy2(src, dst)


def merge_datasets(sources: list[Path], out: Path, name: str) -> Path:
    """``out`` = every case of ``sources`` (hard-linked); test cases are the first source's.
    Skipped when ``out/dataset.json`` already lists exactly these cases."""
    base = read_json(Path(sources[0]) / DATASET_JSON, "dataset.json")
    ids: list[tuple[Path, str]] = []
    for src in sources:
        meta = read_json(Path(src) / DATASET_JSON, "dataset.json")
        ids += [(Path(src), c) for c in meta.get("cases", [])]
    names = [c for _, c in ids]
    dup = sorted({c for c in names if names.count(c) > 1})
    if dup:
        raise DatasetError(f"merge into {out}: case names {dup[:5]} occur in more than one source")
    dj = out / DATASET_JSON
    if dj.is_file() and read_json(dj, "dataset.json").get("cases") == names:
        return out
    out.mkdir(parents=True, exist_ok=True)
    for src, cid in ids:
        if not (out / cid).is_dir():
            shutil.copytree(src / cid, out / cid, copy_function=_link_or_copy)
    extra = {k: v for k, v in base.items() if k not in ("cases", "name", "format_version")}
    write_dataset_json(out, name, names, **{**extra, "merged_from": [str(s) for s in sources]})
    return out


def _heldout_dsc(summary_path: Path) -> dict:
    s = read_json(summary_path, "evaluation summary")
    return {m: s["metrics"][m]["dsc"]["median"] for m in s["models"]}


def _data_stats(root: Path) -> dict:
    rep = check_dataset(root)
    a = rep.summary.get("lumen_area_fraction", {})
    return {"cases": rep.summary.get("cases"), "frames": rep.summary.get("frames"),
            "empty_fraction": a.get("empty_fraction"), "ok": rep.ok}


def _ablate(overrides: list[str]) -> None:
    """The ablation of one round, composed from the project's configs (runs in a child)."""
    from hydra import compose, initialize_config_dir

    from lumenseg.evaluation.ablate import run_ablation  # lazy: training (torch), matplotlib

    with initialize_config_dir(str(CONFIG_DIR), version_base="1.3"):
        run_ablation(compose("ablate", overrides),
                     lambda more: compose("ablate", [*overrides, *more]))


def _train_in_fresh_process(overrides: list[str]) -> None:
    """Train in a spawned child: after OpenVINO was loaded in this process (the export's
    runtime checks, the closed loop's detector), torch bf16 training in the same process
    segfaults (docs/export-deploy.md); a fresh process also returns the training's memory."""
    import multiprocessing as mp

    proc = mp.get_context("spawn").Process(target=_ablate, args=(list(overrides),))
    proc.start()
    proc.join()
    if proc.exitcode != 0:
        raise RuntimeError(f"rounds: the training of {overrides} exited with {proc.exitcode}")


class _Clock:
    """Wall and CPU seconds per stage of one round (CPU time is the better estimate of a quiet
    machine's wall time on a shared one)."""

    def __init__(self) -> None:
        self.secs: dict[str, float] = {}
        self.cpu: dict[str, float] = {}

    @staticmethod
    def start() -> tuple[float, float]:
        return time.perf_counter(), _cpu_seconds()

    def stop(self, stage: str, started: tuple[float, float]) -> None:
        self.secs[stage] = time.perf_counter() - started[0]
        self.cpu[stage] = _cpu_seconds() - started[1]


def _check_rounds(r: dict) -> tuple[int, Path]:
    """(rounds.n, rounds.base_data), checked before anything runs."""
    n = int(r["n"])
    if n < 1:
        raise ValueError(f"rounds.n = {n}, expected >= 1")
    base = Path(str(r["base_data"]))
    if not (base / DATASET_JSON).is_file():
        raise ValueError(f"rounds.base_data: {base / DATASET_JSON} does not exist (make it with "
                         "lumenseg-synth)")
    if not read_json(base / DATASET_JSON, "dataset.json").get("test_cases"):
        raise ValueError(f"rounds.base_data: {base / DATASET_JSON} lists no test_cases; the "
                         "rounds need a fixed held-out set to compare")
    if r["collect_with"] not in ("model", "oracle"):
        raise ValueError(f"rounds.collect_with: expected model or oracle, got "
                         f"{r.get('collect_with')!r}")
    return n, base


def _oracle_views(plain: dict, r: dict, rd: Path) -> dict:
    """The expert's own visited views, before round 0 (``loop_oracle/``); their timings."""
    tic, ctic = time.perf_counter(), _cpu_seconds()
    collect(dict(plain, detector="oracle", model_path=None, out=str(rd / "loop_oracle"),
                 collect={**dict(plain.get("collect") or {}), "prefix": "oracle",
                          "trials": int(r["oracle_trials"]), "force": False}))
    return {"oracle_collect_seconds": round(time.perf_counter() - tic, 1),
            "oracle_collect_cpu_seconds": round(_cpu_seconds() - ctic, 1)}


def _export_round(run: Path, data_k: Path, plain: dict) -> Path:
    """The round's ensemble exported to ``round_<k>/export/ensemble`` (skipped when done)."""
    from lumenseg.export.export import export_model  # lazy: torch, onnx

    exp = run / "export" / "ensemble"
    if not (exp / "manifest.json").is_file():
        export_model(run / "ensemble" / "final", exp,
                     {"data": {"root": str(data_k)}, "seed": int(plain["seed"])})
    return exp


def _collect_round(plain: dict, r: dict, model_cfg: dict, rd: Path, k: int) -> dict:
    """Perturbed trials with the round's model (or the oracle) into ``loop_<k>/``; the row's
    ``collected``."""
    ccfg = model_cfg if r["collect_with"] == "model" else \
        dict(plain, detector="oracle", model_path=None)
    ccfg = dict(ccfg, out=str(rd / f"loop_{k}"),
                collect={**dict(plain.get("collect") or {}), "prefix": f"r{k}", "force": False})
    c = collect(ccfg)
    return {"out": c["out"], "cases": len(c["cases"]), **c["summary"]}


def _round(k: int, n: int, plain: dict, r: dict, rd: Path, sources: list[Path], compose) -> dict:
    """Round ``k``: data, train + evaluate, export, closed loop, collect; its row."""
    base = sources[0]
    srcs = sources + [rd / f"loop_{j}" for j in range(k)]
    data_k = base if len(srcs) == 1 else merge_datasets(srcs, rd / f"data_{k}", f"rounds_data_{k}")
    ov = [f"runs_dir={rd}", f"name=round_{k}", f"data.root={data_k}", "ablate.cv=false",
          *([f"experiment={r['experiment']}"] if r.get("experiment") else []),
          *[str(o) for o in r.get("train_overrides") or []]]
    log(f"round {k}: train + evaluate on {data_k}")
    clock = _Clock()
    t = clock.start()
    acfg = compose("ablate", ov)  # for its output paths; the training composes its own
    _train_in_fresh_process(ov)
    clock.stop("train_evaluate", t)
    t = clock.start()
    run = rd / f"round_{k}"
    exp = _export_round(run, data_k, plain)
    clock.stop("export", t)
    t = clock.start()
    model_cfg = dict(plain, detector="onnx", model_path=str(exp))
    cl = run / "closed_loop" / "closed_loop.json"
    loop = read_json(cl, "closed loop") if cl.is_file() else closed_loop(model_cfg, cl.parent)
    clock.stop("closed_loop", t)
    t = clock.start()
    row = {"round": k, "data": str(data_k), "dataset": _data_stats(data_k),
           "heldout_median_dsc": _heldout_dsc(Path(acfg.evaluate.out_dir) / "summary.json"),
           "closed_loop": loop["summary"], "model": str(exp)}
    if k < n - 1:
        row["collected"] = _collect_round(plain, r, model_cfg, rd, k)
        clock.stop("collect", t)
    # wall and CPU seconds of this call per stage (about 0 where a stage was skipped)
    row["seconds"] = {k2: round(v, 1) for k2, v in clock.secs.items()}
    row["cpu_seconds"] = {k2: round(v, 1) for k2, v in clock.cpu.items()}
    return row


def run_rounds(cfg, compose=None) -> dict:
    """Run (or resume) the rounds of ``cfg.rounds``; returns and writes rounds.json.
    ``compose(config_name, overrides)`` composes a config (default: hydra.compose); each
    round's training runs in a fresh process (``_train_in_fresh_process``)."""
    if compose is None:
        from hydra import compose as _hc

        def compose(name, overrides):
            return _hc(config_name=name, overrides=list(overrides))

    plain = plain_config(cfg)
    r = dict(plain["rounds"])
    n, base = _check_rounds(r)
    rd = Path(str(r["dir"]))
    rows = []
    sources = [base]
    pre: dict = {}
    if int(r.get("oracle_trials") or 0) > 0:
        pre = _oracle_views(plain, r, rd)
        sources.append(rd / "loop_oracle")
    for k in range(n):
        row = _round(k, n, plain, r, rd, sources, compose)
        rows.append(row)
        _write_json(rd / "rounds.json", {"rounds": rows, **pre, "config": OmegaConf.to_container(
            OmegaConf.create(r))})
        loop = row["closed_loop"]
        log(f"round {k}: held-out median DSC {row['heldout_median_dsc']}, closed loop "
            f"goal {loop.get('success_rate')}, contacts {loop.get('contacts')}")
    log(f"rounds: {rd / 'rounds.json'}")
    return {"rounds": rows}


def main(argv: list[str] | None = None) -> int:
    """``python -m lumenseg.collection.rounds merge OUT SRC [SRC ...]``: one dataset holding
    every case of the sources (hard links; the first source's test cases); exit 2 on bad input
    (a source without dataset.json, a case name in two sources) before anything is written."""
    ap = argparse.ArgumentParser(prog="python -m lumenseg.collection.rounds")
    sub = ap.add_subparsers(dest="cmd", required=True)
    m = sub.add_parser("merge", help="merge datasets into OUT")
    m.add_argument("out", type=Path)
    m.add_argument("sources", type=Path, nargs="+")
    a = ap.parse_args(argv)
    try:
        out = merge_datasets(a.sources, a.out, a.out.name)
    except (DatasetError, OSError) as e:
        print(f"merge: error: {e}", file=sys.stderr)
        return 2
    log(f"merged {len(a.sources)} datasets into {out}: {_data_stats(out)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
