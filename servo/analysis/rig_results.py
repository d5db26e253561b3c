"""results.json and paths.png of a rig experiment (rig=hardware|hil): the trials grouped per
(detector, variant, path) and the registered tracker path of each path's first trial. Written by
servo.experiments.rig and recomputed from telemetry by servo.analysis.report.
"""

from __future__ import annotations

from pathlib import Path

from servo.analysis.tables import pyplot, save_figure
from servo.analysis.trial_metrics import CENTERING_KEYS, NAVIGATION_KEYS, summarise
from servo.experiments.registration import path_model
from servo.rigs.tracker_record import read_record

RIG_LABELS = {"hil": "HIL bench (hardware code path, emulated devices)", "hardware": "real rig"}


def build_results(task: str, seed: int, rows: list, kind: str, frame_wh, variants, paths,
                  calibration: dict, regs: dict) -> dict:
    """results.json of a rig experiment: trials, per (detector, variant, path) groups."""
    keys = CENTERING_KEYS if task == "centering" else NAVIGATION_KEYS
    groups = []
    dets = list(dict.fromkeys(r["detector"] for r in rows))
    for det in dets:
        for variant in variants:
            for path in paths:
                sel = [r for r in rows if (r["detector"], r["variant"], r["path"]) == (det, variant, path)]
                if sel:
                    groups.append({"detector": det, "variant": variant, "path": path,
                                   **summarise(sel, keys)})
    return {"task": task, "seed": seed, "rig": kind, "rig_label": RIG_LABELS.get(kind, kind),
            "trials": rows, "groups": groups, "calibration": calibration,
            "frame_wh": frame_wh or [], "registration": {p: {k: e[k] for k in
                                                                  ("corner_rms_mm", "time", "mould",
                                                                   "goal_mm", "model_path")}
                                                              for p, e in regs.items()}}


def write_rig_paths_figure(results: dict, out: Path) -> Path | None:
    """paths.png: the registered tracker path of each path's first trial over the path model."""
    rows = results["trials"]
    first = {}
    for r in rows:
        first.setdefault(r["path"], r)
    if not first:
        return None
    plt = pyplot()
    fig, axes = plt.subplots(2, len(first), figsize=(3.2 * len(first), 5), squeeze=False)
    for j, (p, r) in enumerate(first.items()):
        f = out / "telemetry" / r["telemetry"].replace(".csv", ".tracker.csv")
        reg = (results.get("registration") or {}).get(p, {})
        c = path_model(reg.get("model_path", p), float(reg.get("goal_mm", 130.0)), 0.5)
        for i in (0, 1):
            a = axes[i, j]
            a.plot(c[:, 2], c[:, i], "k--", lw=1, label="path model")
            if f.is_file():
                trk = read_record(f)
                a.plot(trk["z"], trk["x" if i == 0 else "y"], "C0", lw=1, label="tip (EM, registered)")
            a.set_ylabel("xy"[i] + " (mm, mould frame)")
            a.set_xlabel("z (mm)")
        axes[0, j].set_title(f"path {p} ({r['outcome']})")
    axes[0, 0].legend(fontsize=7)
    fig.tight_layout()
    path = out / "paths.png"
    save_figure(fig, path)
    plt.close(fig)
    return path
