"""``lumenseg-demo``: the whole pipeline on the built-in simulated data, step by step.

Each step is one of the package's own commands, run as a subprocess so its progress shows as it
would for a user; a step whose output already exists is skipped. The last step writes
``runs/<name>/report.md`` linking every table and figure.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

from omegaconf import DictConfig

from deploy.plumbing.fileio import write_text_atomic
from deploy.reference import REFERENCE_DIR
from lumenseg.paths import repo_commit


class StepFailed(RuntimeError):
    """A step's command failed (its own one-line error is above)."""

    exit_code = 1  # deploy/plumbing/commands.py


def _script(name: str) -> str:
    """The console script ``name`` next to this interpreter (the venv), else on PATH."""
    local = Path(sys.executable).parent / name
    found = str(local) if local.exists() else shutil.which(name)
    if not found:
        raise FileNotFoundError(f"command {name!r} not found next to {sys.executable} or on PATH")
    return found


def _run(step: str, argv: list[str]) -> float:
    print(f"\n=== [demo] {step}: {' '.join([Path(argv[0]).name, *argv[1:]])}", flush=True)
    t0 = time.perf_counter()
    r = subprocess.run(argv, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    if r.returncode != 0:
        raise StepFailed(f"step '{step}' failed with exit code {r.returncode}")
    dt = time.perf_counter() - t0
    print(f"=== [demo] {step} done in {dt:.0f} s", flush=True)
    return dt


def _skip(step: str, path: Path) -> float:
    print(f"\n=== [demo] {step}: already done ({path}), skipped", flush=True)
    return 0.0


def run_demo(cfg: DictConfig) -> Path:
    """Run (or resume) the demo; return the path of the final report."""
    runs = Path(cfg.runs_dir) / cfg.name
    data = Path(cfg.data_root)
    common = [f"name={cfg.name}", f"runs_dir={cfg.runs_dir}"]
    times: dict[str, float] = {}

    if (data / "dataset.json").exists():
        times["synth"] = _skip("synthesise data", data / "dataset.json")
    else:
        times["synth"] = _run("synthesise data", [
            _script("lumenseg-synth"), f"out={data}", f"cases={cfg.synth.cases}",
            f"frames={cfg.synth.frames}", f"seed={cfg.synth.seed}", f"runs_dir={cfg.runs_dir}",
            *cfg.synth.overrides])
    times["check"] = _run("check data", [_script("lumenseg-data"), "check", str(data)])

    report = runs / "evaluation" / "report.md"
    times["ablate"] = _run("ablation: [CV ->] train SF, MF -> ensemble -> evaluate", [
        _script("lumenseg-ablate"), *cfg.ablate_overrides, *common, f"data.root={data}"])

    export = runs / "export" / "ensemble"
    if (export / "manifest.json").exists():
        times["export"] = _skip("export ensemble to ONNX", export / "manifest.json")
    else:
        times["export"] = _run("export ensemble to ONNX + parity check", [
            _script("lumenseg-export"), f"run={runs / 'ensemble' / 'final'}", f"out={export}",
            f"data.root={data}", *common])

    nav = runs / "servo" / "navigation"
    detectors, extra = list(cfg.servo.detectors), []
    ref = reference_model(cfg.servo.reference)
    if ref is not None:  # the shipped reference detector beside the demo's own small models
        detectors.append("reference")
        extra.append(f"++experiments.models.reference={ref}")
    if (nav / "results.json").exists():
        times["servo"] = _skip("navigation task", nav / "results.json")
    else:
        times["servo"] = _run("navigation task on paths A-D (simulated rig)", [
            _script("lumenseg-servo"), "task=navigation", f"model_path={export}", *common,
            f"experiments.trials={cfg.servo.trials}",
            f"experiments.paths=[{','.join(cfg.servo.paths)}]",
            f"experiments.detectors=[{','.join(detectors)}]", *extra,
            *cfg.servo.overrides])
    return write_report(runs, data, report, export, nav, times)


def reference_model(wanted: bool) -> Path | None:
    """models/reference/ when ``servo.reference`` is on and the folder holds an exported model;
    otherwise None (a line says why it is left out)."""
    if not wanted:
        return None
    if (REFERENCE_DIR / "manifest.json").is_file() and (REFERENCE_DIR / "model.onnx").is_file():
        return REFERENCE_DIR
    print(f"[demo] {REFERENCE_DIR} holds no exported model: the navigation step runs without the "
          "reference detector (docs/training.md, 'The reference model')", flush=True)
    return None


def _link(base: Path, target: Path, text: str) -> str:
    rel = os.path.relpath(target, base)
    return f"[{text}]({rel})" if target.exists() else f"{text} (missing: {rel})"


def write_report(runs: Path, data: Path, evaluation: Path, export: Path, nav: Path,
                 times: dict[str, float]) -> Path:
    """Write ``runs/report.md``: links to every table and figure, and the step times."""
    ev = evaluation.parent
    lines = [
        f"# lumenseg demo — {runs.name}", "",
        f"Commit `{repo_commit()}`; dataset `{data}`.", "",
        "## Lumen segmentation (SF / MF / ensemble)", "",
        f"- {_link(runs, evaluation, 'evaluation report (table, Kruskal-Wallis, paired tests)')}",
        f"- {_link(runs, ev / 'dsc_boxplot.png', 'DSC box plot')}",
        f"- {_link(runs, ev / 'overlays.png', 'overlays of test frames')}",
        (f"- {_link(runs, runs / 'cv', 'cross-validation summary')}"
         if (runs / "cv").exists() else "- cross-validation: not run (ablate.cv=false)"), "",
        f"![DSC]({os.path.relpath(ev / 'dsc_boxplot.png', runs)})", "",
        "## Exported model", "",
        f"- {_link(runs, export / 'manifest.json', 'manifest.json (parity-checked ONNX)')}", "",
        "## Navigation task on the simulated rig", "",
        f"- {_link(runs, nav / 'table.md', 'table (ours beside the paper)')}",
        f"- {_link(runs, nav / 'paths.png', 'tip paths vs centreline')}", "",
    ]
    table = nav / "table.md"
    if table.exists():
        lines += [table.read_text(), ""]
    lines += [f"![paths]({os.path.relpath(nav / 'paths.png', runs)})", "",
              "## Step times (s, 0 = skipped)", "",
              "| step | s |", "|---|---|", *[f"| {k} | {v:.0f} |" for k, v in times.items()], ""]
    return write_text_atomic(runs / "report.md", "\n".join(lines))


def demo_task(cfg: DictConfig) -> Path:
    """``lumenseg-demo``: :func:`run_demo`, timed."""
    t0 = time.perf_counter()
    out = run_demo(cfg)
    print(f"\n[demo] finished in {time.perf_counter() - t0:.0f} s. Report: {out}")
    return out
