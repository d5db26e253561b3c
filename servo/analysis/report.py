"""``task=report runs=<folder>``: the tables and figures of an experiment, recomputed from its
telemetry files alone (sim, HIL or hardware; docs/contracts.md lists the columns).

``runs`` is an experiment folder (with ``telemetry/``) or a folder of telemetry CSVs. Trial files
are named ``<detector>_<variant>_<path>_<k>.csv`` (other names: detector and variant "?", the
path from ``report_path``); ``calibration_*.csv``, ``*.tracker.csv`` (the tracker record,
servo.rigs.tracker_record, every rig's) and ``*_track.csv`` (the sim's record before
2026-12-21) are not trials. What the
folder says about itself is used when present - results.json (task, group order, frame size),
config.yaml (task, rig), registration.json (hardware/HIL: the mould-from-tracker fits) - and
otherwise inferred: the task is navigation when the stage moved more than 1 mm.

Metrics, per trial, exactly as the experiment computed them: sim - servo.analysis.trial_metrics.trial_metrics
(the one recipe of run_trial) of the telemetry and ``<trial>.tracker.csv`` beside it (the 40 Hz
tracker record with the sim's ground truth; a trial without one: its loop rows) with the phantom geometry of the rig config
(servo.analysis.trial_metrics.sim_geometry), and the wall-bound summary; hardware/HIL (telemetry with
trk_x) - servo.analysis.rig_metrics.rig_trial_metrics (navigation from ``<trial>.tracker.csv``,
registered). Outputs in ``out_dir``
(runs/<name>/servo/report/): results.json, table.md, response.png | paths.png.

Every input is checked first (servo.analysis.report_inputs): a telemetry file with a non-number in
a numeric column, a short or long row, no ``t``/``state`` column (or, when nothing names the
task, no ``q3``), a results.json/config.yaml/registration.json that does not parse or is not a
mapping, is exit 2 naming the file and its line, column or key, before anything is written.
results.json is strict JSON: a value that is not a finite number is null, and ``null_reasons``
lists them.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from servo.analysis.report_inputs import mapping_key, read_csv_columns, read_folder_file
from servo.analysis.results_json import write_results_json
from servo.analysis.rig_metrics import rig_trial_metrics
from servo.analysis.rig_results import RIG_LABELS, write_rig_paths_figure
from servo.analysis.tables import frame_wh_of, write_figures, write_table
from servo.analysis.trial_metrics import (
    CENTERING_KEYS,
    NAVIGATION_KEYS,
    sim_geometry,
    summarise,
    trial_metrics,
    wall_bound_summary,
)
from servo.experiments.bench import variants
from servo.experiments.registration import path_model
from servo.rigs.tracker_record import TRUTH_COLUMNS, is_sim_record, read_record, record_path

TRIAL_NAME = re.compile(r"^(?P<det>.+)_(?P<var>[^_]+)_(?P<path>[A-D])_(?P<k>\d+)$")


def _split_trial(stem: str):
    """(detector, variant, path) of a trial file name; a variant with "_" in its name
    (potential_paper: configs/controller/) is taken whole, not as detector "..._potential"."""
    m = TRIAL_NAME.match(stem)
    if not m:
        return None
    for v in sorted(variants(), key=len, reverse=True):
        head = stem[: m.start("path") - 1]
        if "_" in v and head.endswith("_" + v):
            return head[: -len(v) - 1], v, m["path"]
    return m["det"], m["var"], m["path"]


def trial_files(tel_dir: Path) -> list[Path]:
    return sorted(p for p in tel_dir.glob("*.csv")
                  if not p.name.startswith("calibration_") and not p.name.endswith(".tracker.csv")
                  and not p.name.endswith("_track.csv") and not p.name.startswith("."))


def _infer_task(tel: dict, f: Path) -> str:
    q3 = np.asarray(tel.get("q3", []), float)
    q3 = q3[np.isfinite(q3)]
    if not q3.size:
        raise ValueError(f"{f}: no 'q3' values, and neither results.json nor config.yaml names "
                         "the task: cannot tell centring from navigation (add task: to "
                         "config.yaml, or the q3 column)")
    return "navigation" if float(q3.max() - q3.min()) > 1.0 else "centering"


_TASK_COLUMNS = {"centering": ("rx", "ry", "rho")}


def _check_columns(tel: dict, f: Path, task: str) -> None:
    missing = [c for c in _TASK_COLUMNS.get(task, ()) if c not in tel]
    if missing:
        raise ValueError(f"{f}: no {', '.join(repr(c) for c in missing)} column (a {task} "
                         "trial's metrics need it)")


def _report_source(plain: dict) -> tuple[Path, Path, Path, list[Path]]:
    """(runs folder, telemetry folder, experiment folder, trial files) of ``plain['runs']``."""
    if not plain.get("runs"):
        raise ValueError("task=report needs runs=<experiment folder or telemetry folder>")
    src = Path(plain["runs"])
    if not src.is_dir():
        raise FileNotFoundError(f"runs={src}: no such folder")
    tel_dir = src / "telemetry" if (src / "telemetry").is_dir() else src
    base = tel_dir.parent if tel_dir.name == "telemetry" else src
    files = trial_files(tel_dir)
    if not files:
        raise ValueError(f"runs={src}: no trial telemetry (*.csv) in {tel_dir}")
    return src, tel_dir, base, files


def _add_trial_metrics(row: dict, f: Path, tel: dict, task: str, is_rig: bool, regs: dict,
                       lowpass: float, sim_rig: dict) -> None:
    """The experiment's own metrics of one trial (rig: registered tracker; sim: track file)."""
    path = row["path"]
    # the inputs first, outside the metrics' try: a file that does not parse is exit 2
    trk_f = record_path(f)
    try:
        trk = read_record(trk_f) if trk_f.is_file() else None
    except ValueError as e:
        msg = " ".join(str(e).split())
        raise ValueError(msg if str(trk_f) in msg else f"{trk_f}: {msg}") from None
    try:
        if is_rig:
            entry = regs.get(path)
            cl = path_model(entry["model_path"], entry["goal_mm"]) if entry else None
            row.update(rig_trial_metrics(task, tel, trk, cl, lowpass))
        else:
            if trk is not None and not set(TRUTH_COLUMNS) <= set(trk):
                trk = None            # a record without the sim's ground truth: not a sim's
            if trk is not None:
                row["track"] = trk_f.name
            row.update(trial_metrics(task, tel, trk, **sim_geometry(sim_rig, path),
                                     lowpass_hz=lowpass))
    except ValueError as e:
        row["metrics_error"] = str(e)


def _ordered_groups(rows: list[dict], old: dict, keys) -> list[dict]:
    """Group summaries in the experiment's order (results.json), then any new groups."""
    order = [(g["detector"], g["variant"], g["path"]) for g in old.get("groups") or []]
    for r in rows:
        k = (r["detector"], r["variant"], r["path"])
        if k not in order:
            order.append(k)
    groups = []
    for k in order:
        sel = [r for r in rows if (r["detector"], r["variant"], r["path"]) == k]
        if sel:
            groups.append({"detector": k[0], "variant": k[1], "path": k[2], **summarise(sel, keys)})
    return groups


def _report_figure(results: dict, out: Path, kind: str, task: str, rig_cfg: dict, plain: dict,
                   log) -> None:
    try:
        if kind == "sim" and task == "navigation":
            write_figures(results, out, {"rig": rig_cfg if rig_cfg.get("kind") == "sim" else plain["rig"]})
        elif task == "navigation":
            write_rig_paths_figure(results, out)
        else:
            write_figures(results, out, plain)
    except (ValueError, KeyError, FileNotFoundError) as e:
        log(f"report: no figure ({e})")


def _check_results(old: dict, where: Path) -> None:
    """The parts of an earlier results.json the report reuses: ``groups`` (their order) and
    ``trials`` (paths of unnamed files), lists of mappings."""
    for key, need in (("groups", ("detector", "variant", "path")), ("trials", ())):
        v = old.get(key)
        if v is None:
            continue
        if not isinstance(v, list) or not all(isinstance(g, dict) and set(need) <= set(g)
                                              for g in v):
            raise ValueError(f"{where}: key {key!r} must be a list of mappings"
                             + (f" with {', '.join(need)}" if need else ""))


def run_report(plain: dict, log=print) -> dict:
    """Recompute results.json, table.md and the figure of the folder ``plain['runs']``."""
    src, tel_dir, base, files = _report_source(plain)
    old = read_folder_file(base, "results.json") or {}
    conf = read_folder_file(base, "config.yaml") or {}
    regs = mapping_key(read_folder_file(base, "registration.json") or {}, "paths",
                       base / "registration.json")
    _check_results(old, base / "results.json")
    for p, entry in regs.items():
        if not isinstance(entry, dict) or not {"model_path", "goal_mm"} <= set(entry):
            raise ValueError(f"{base / 'registration.json'}: key paths.{p} must be a mapping "
                             "with 'model_path' and 'goal_mm'")
    task = old.get("task") or conf.get("task")
    task = task if task in ("centering", "navigation") else None
    rig_cfg = mapping_key(conf, "rig", base / "config.yaml")
    # the sim trials' phantom geometry: the experiment's rig, else (a bare folder) this config's
    sim_rig = rig_cfg if rig_cfg.get("kind") == "sim" else (
        plain.get("rig") if (plain.get("rig") or {}).get("kind") == "sim" else {})
    lowpass = (mapping_key(conf, "tracker_metrics", base / "config.yaml")
               or mapping_key(conf, "rig_metrics", base / "config.yaml")   # the key before 2026-12-21
               or plain.get("tracker_metrics") or {}).get("lowpass_hz", 2.0)
    old_rows = {r.get("telemetry"): r for r in old.get("trials") or []}
    rows, kinds = [], set()
    tels = {f: read_csv_columns(f) for f in files}  # every file checked before any metric
    for f in files:
        tel = tels[f]
        task = task or _infer_task(tel, f)   # the first trial's answer holds for the folder
        _check_columns(tel, f, task)
        m = _split_trial(f.stem)
        det, var, path = m if m else (
            "?", "?", str(old_rows.get(f.name, {}).get("path") or plain.get("report_path") or "A"))
        rec = record_path(f)
        is_rig = "trk_x" in tel or (rec.is_file() and not is_sim_record(rec))
        kinds.add("rig" if is_rig else "sim")
        row = {"trial": f.stem, "detector": det, "variant": var, "path": path,
               "outcome": str(tel["state"][-1]), "telemetry": f.name,
               "reason": str(tel["event"][-1]).removeprefix("end: ") if "event" in tel else ""}
        _add_trial_metrics(row, f, tel, task, is_rig, regs, lowpass, sim_rig)
        rows.append(row)
    groups = _ordered_groups(rows, old, CENTERING_KEYS if task == "centering" else NAVIGATION_KEYS)
    kind = old.get("rig") or rig_cfg.get("kind") or ("hardware" if kinds == {"rig"} else "sim")
    size = frame_wh_of(old) or ([rig_cfg["camera"]["width"], rig_cfg["camera"]["height"]]
                                     if isinstance(rig_cfg.get("camera"), dict)
                                     and "width" in rig_cfg["camera"] else [])
    results = {"task": task, "source": str(src), "trials": rows, "groups": groups,
               "frame_wh": size, "recomputed_from": "telemetry"}
    if kind != "sim":
        results.update(rig=kind, rig_label=RIG_LABELS.get(kind, kind),
                       registration=old.get("registration", {}))
    elif any(np.isfinite(r.get("worst_bound_mm", np.nan)) for r in rows):
        results["wall_bound"] = wall_bound_summary(rows)
    out = Path(plain["out_dir"])
    (out).mkdir(parents=True, exist_ok=True)
    link = out / "telemetry"
    if out.resolve() != base.resolve() and not link.exists():
        link.symlink_to(tel_dir.resolve(), target_is_directory=True)
    write_results_json(out / "results.json", results)
    write_table(results, out / "table.md")
    _report_figure(results, out, kind, task, rig_cfg, plain, log)
    log(f"report: {len(rows)} trials of {task} from {tel_dir} -> {out}")
    return results
