"""table.md (the paper's Tables II and III with its figures beside ours) and the figures."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from deploy.plumbing.fileio import atomic_path, write_text_atomic
from servo.analysis.metrics import normalised_response
from servo.loop.telemetry import read_telemetry
from servo.rigs.simulated import build_sim_rig

#: The paper's Table II (centring, 10 trials) and Table III (navigation), avg and std.
PAPER_CENTERING = {"sse": (5.84, 2.67), "rt": (8.34, 1.16), "st": (27.0, 15.9),
                   "os_x": (11.8, 7.58), "os_y": (4.02, 3.59)}
PAPER_NAVIGATION = {
    "ct": {"A": (81.2, 70), "B": (119.7, 33), "C": (157.5, 57), "D": (212.9, 57)},
    "mae": {"A": (0.86, 0.33), "B": (2.17, 0.34), "C": (1.74, 0.32), "D": (1.99, 0.29)},
    "maxae": {"A": (2.09, 0.23), "B": (6.11, 0.37), "C": (5.12, 0.56), "D": (4.35, 0.41)},
    "ldlj": {"A": (-12.5, 0.40), "B": (-13.5, 1.42), "C": (-14.4, 1.41), "D": (-15.3, 1.10)},
    "sparc": {"A": (-9.16, 0.15), "B": (-9.16, 0.27), "C": (-9.48, 0.37), "D": (-9.80, 0.34)},
    "np": {"A": (105.2, 14), "B": (130.8, 42), "C": (163.06, 58), "D": (169.10, 40)},
}
#: Our readings of the paper's one LDJ and one NP (servo.analysis.metrics): its column beside each.
PAPER_READINGS = {"ldlj_paper": "ldlj", "np_count": "np", "np_per_m": "np"}
LABELS = {"sse": "Steady-state error (%)", "rt": "Rise time (s)", "st": "Settling time (s)",
          "os_x": "Overshoot in x (%)", "os_y": "Overshoot in y (%)", "ct": "CT (s)",
          "mae": "MAE (mm)", "maxae": "MaxAE (mm)", "ldlj": "LDJ (dimensionless, T^3)",
          "ldlj_paper": "LDJ (the paper's printed form, T^1)", "sparc": "SPARC",
          "np_per_m": "NP per metre of tip path", "np_count": "NP (raw peak count)",
          "contacts": "wall contacts", "contact_time_s": "contact time (s)",
          "max_indent_mm": "max wall indentation (mm)", "max_force_n": "max contact force (N)",
          "os_x_rho": "Overshoot in x (% of rho0, ours)", "os_y_rho": "Overshoot in y (% of rho0, ours)"}


def _ms(d, total: int | None = None) -> str:
    """mean ± std; undefined trials (NaN) are counted, never averaged: "n/a (k of N)"."""
    if d is None or d.get("mean") is None:
        return f"n/a ({total} of {total})" if total else "n/a"
    out = f"{d['mean']:.3g} ± {d['std']:.2g}"
    if total is not None and d.get("n", total) < total:
        out += f" (n/a: {total - d['n']} of {total})"
    return out


def frame_wh_of(results: dict) -> list:
    """The camera frame (width, height) px a results.json records: ``frame_wh``, or the key
    ``image_size`` of results written before 2026-12-13 (the same (W, H)); [] if neither."""
    return list(results.get("frame_wh", results.get("image_size")) or [])


def _paper(v) -> str:
    return "" if v is None else f"{v[0]:g} ± {v[1]:g}"


def write_table(results: dict, path: Path) -> Path:
    """Markdown tables in the layout of the paper's Tables II (centring) and III (navigation)."""
    groups = results["groups"]
    size = "x".join(str(x) for x in frame_wh_of(results))
    rig = results.get("rig_label", "simulated rig")
    lines = []
    if results["task"] == "centering":
        lines += [f"## Centring task (paper Table II; ours: {rig}, {size} px camera)", ""]
        head = ["Metric", "Paper (avg ± std)"] + [f"{g['detector']} / {g['variant']} (n={g['n']})"
                                                  for g in groups]
        lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for k in list(PAPER_CENTERING) + ["os_x_rho", "os_y_rho"]:
            pv = PAPER_CENTERING.get(k)
            lines.append("| " + " | ".join([LABELS[k], _paper(pv)]
                                           + [_ms(g.get(k), g["n"]) for g in groups]) + " |")
    else:
        lines += [f"## Navigation task (paper Table III; ours: {rig}, {size} px camera)", ""]
        keyed = {}
        for g in groups:
            keyed.setdefault((g["detector"], g["variant"]), {})[g["path"]] = g
        for (det, var), by_path in keyed.items():
            paths = list(by_path)
            lines += [f"### {det} detector, {var} controller", ""]
            head = ["Metric"] + [f"{p} paper" if i % 2 == 0 else f"{p} ours (n={by_path[p]['n']})"
                                 for p in paths for i in range(2)]
            lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
            for k in ("ct", "mae", "maxae", "ldlj", "ldlj_paper", "sparc", "np_count", "np_per_m",
                      "contacts", "contact_time_s", "max_indent_mm", "max_force_n"):
                cells = [LABELS[k]]
                pk = PAPER_READINGS.get(k, k)     # the paper's one LDJ / NP beside each reading
                for p in paths:
                    cells += [_paper(PAPER_NAVIGATION.get(pk, {}).get(p)),
                              _ms(by_path[p].get(k), by_path[p]["n"])]
                lines.append("| " + " | ".join(cells) + " |")
            cells = ["goal reached"]
            for p in paths:
                cells += ["15/15" if p != "A" else "5/5",
                          f"{round(by_path[p].get('success', 0) * by_path[p]['n'])}/{by_path[p]['n']}"]
            lines += ["| " + " | ".join(cells) + " |", ""]
        if len(keyed) > 1:
            paths = sorted({g["path"] for g in groups})
            lines += ["### Comparison (same trials and seeds): MAE mm, success", "",
                      "| detector / controller | " + " | ".join(paths) + " |",
                      "|---|" + "---|" * len(paths)]
            for (det, var), by_path in keyed.items():
                cells = [f"{_ms(by_path[p].get('mae'))} ({by_path[p].get('success', 0):.0%})"
                         if p in by_path else "" for p in paths]
                lines.append(f"| {det} / {var} | " + " | ".join(cells) + " |")
    wb = results.get("wall_bound")
    if wb:
        lines += ["", f"Wall bound e <= radius - robot_radius + indentation (+{wb['tol_mm']} mm) on "
                  f"every row: worst row {wb['worst_mm']:+.3f} mm ({wb['trial']}): "
                  f"{'holds' if wb['ok'] else 'VIOLATED'}."]
    lines += ["", "Paper columns: Lazo et al. 2022 (real robot, silicone phantoms). "
              "Ours: mean ± std over trials (same seeds for every row/column); undefined values "
              "are counted as n/a, never averaged. Tip metrics from the tracker record "
              "(40 Hz, low-passed as results.json's lowpass_hz says); SPARC's band stops at "
              "min(10 Hz, fs/2). The paper prints one LDJ and one NP: each is shown beside both "
              "of our readings (LDJ dimensionless and in its printed form; NP as a count and per "
              "metre; prominence 0.05 x the peak speed, our reading)."]
    return write_text_atomic(path, "\n".join(lines) + "\n")


def pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path: Path) -> None:
    with atomic_path(path, suffix=path.suffix) as tmp:
        fig.savefig(tmp, dpi=110)


def write_figures(results: dict, out: Path, plain: dict) -> list[Path]:
    """response.png (centring, like Fig. 8) or paths.png (navigation, like Fig. 9)."""
    plt = pyplot()
    rows = results["trials"]
    if not rows:
        return []
    if results["task"] == "centering":
        # the first trial with a steered response (one that lost the lumen at once has none)
        for r in rows:
            tel = read_telemetry(out / "telemetry" / r["telemetry"])
            keep = np.array([s != "CALIBRATE" for s in tel["state"]]) & np.isfinite(
                np.asarray(tel["rho"], dtype=float))
            if keep.sum() >= 2:
                break
        else:
            return []
        t = np.asarray(tel["t"])[keep]
        fig, ax = plt.subplots(figsize=(6, 3.6))
        for key, lab in (("rx", "p_x"), ("ry", "p_y"), ("rho", "rho")):
            ax.plot(t - t[0], normalised_response(np.asarray(tel[key])[keep]), label=f"{lab} (normalised)")
        ax.axhspan(0.9, 1.1, color="0.9", label="1 ± 0.1")
        for y in (0.2, 0.8):
            ax.axhline(y, color="0.6", lw=0.6, ls=":")
        ax.set_xlabel("t (s)")
        ax.set_ylabel("normalised response")
        ax.set_title(f"centring trial {r['trial']}: RT {r.get('rt', float('nan')):.1f} s, "
                     f"ST {r.get('st', float('nan')):.1f} s")
        ax.legend(fontsize=8)
        fig.tight_layout()
        path = out / "response.png"
        save_figure(fig, path)
        plt.close(fig)
        return [path]

    first = {}
    for r in rows:
        first.setdefault(r["path"], r)
    fig, axes = plt.subplots(3, len(first), figsize=(3.2 * len(first), 7), squeeze=False)
    for j, (p, r) in enumerate(first.items()):
        tel = read_telemetry(out / "telemetry" / r["telemetry"])
        keep = np.array([s != "CALIBRATE" for s in tel["state"]])
        tip = np.stack([tel["tip_x"], tel["tip_y"], tel["tip_z"]], axis=1)[keep]
        c = build_sim_rig(plain["rig"], p).centerline()
        for i, k in enumerate((0, 1)):
            a = axes[i, j]
            a.plot(c[:, 2], c[:, k], "k--", lw=1, label="centreline")
            a.plot(tip[:, 2], tip[:, k], "C0", lw=1.2, label="tip")
            a.set_ylabel("xy"[k] + " (mm)")
        axes[0, j].set_title(f"path {p} ({r['outcome']})")
        axes[2, j].plot(tip[:, 2], np.asarray(tel["e_mm"], dtype=float)[keep], "C3", lw=1)
        axes[2, j].set_ylabel("e_z (mm)")
        axes[2, j].set_xlabel("z (mm)")
    axes[0, 0].legend(fontsize=8)
    fig.tight_layout()
    path = out / "paths.png"
    save_figure(fig, path)
    plt.close(fig)
    return [path]
