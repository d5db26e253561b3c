"""Markdown for the evaluation report and the cross-validation table (from their summary dicts)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from deploy.plumbing.fileio import write_text_atomic
from lumenseg.evaluation.plots import LABELS


def _f(v, fmt: str = ".3f") -> str:
    return "n/a" if v is None else format(v, fmt)


def _p(v) -> str:
    return "n/a" if v is None else (f"{v:.3g}" if v >= 1e-4 else f"{v:.2e}")




def _rate(v, n) -> str:
    return "n/a" if v is None else f"{100 * v:.0f} % of {n}"


def results_table(summary: Mapping) -> str:
    """The paper-style table: one row per model, medians (IQR) over the test frames."""
    lines = ["| Model | frames | median DSC (IQR) | mean DSC ± std | median IoU | median precision "
             "| median recall | median centre error px (n) | no centre: pred / GT / both empty "
             "| found (frames with a lumen) | false positives (frames without) |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for k in summary["models"]:
        m = summary["metrics"][k]
        d, ce = m["dsc"], m["center_error_px"]
        lines.append(
            f"| {LABELS.get(k, k)} | {m['n_frames']} | {_f(d['median'])} ({_f(d['iqr'])}) "
            f"| {_f(d['mean'])} ± {_f(d['std'])} | {_f(m['iou']['median'])} "
            f"| {_f(m['precision']['median'])} | {_f(m['recall']['median'])} "
            f"| {_f(ce['median'], '.1f')} ({ce['n']}) "
            f"| {ce['pred_empty_only']} / {ce['gt_empty_only']} / {ce['both_empty']} "
            f"| {_rate(m.get('found_rate'), m.get('n_with_lumen'))} "
            f"| {_rate(m.get('false_positive_rate'), m.get('n_without_lumen'))} |")
    return "\n".join(lines)


def tests_section(tests: Mapping, unit: str) -> str:
    kw, fr = tests["kruskal"], tests["friedman"]
    lines = [
        f"- Kruskal-Wallis H-test (the paper's, treats models as independent): "
        f"H = {_f(kw['H'])}, p = {_p(kw['p'])}, n = {kw['n']} ({kw['n_groups']} groups)"
        + (f" — {kw['note']}" if kw.get("note") else ""),
        f"- Friedman test (paired by {unit}): chi2 = {_f(fr['statistic'])}, p = {_p(fr['p'])}, "
        f"n = {fr['n']} {unit}s" + (f" — {fr['note']}" if fr.get("note") else ""),
        "",
        f"| Wilcoxon signed-rank (paired by {unit}) | median diff | W | n (non-zero) | p | p Holm |",
        "|---|---|---|---|---|---|",
    ]
    for r in tests["wilcoxon"]:
        lines.append(
            f"| {LABELS.get(r['a'], r['a'])} vs {LABELS.get(r['b'], r['b'])} "
            f"| {_f(r['median_diff'], '+.3f')} | {_f(r['statistic'], '.1f')} "
            f"| {r['n']} ({r['n_nonzero']}) | {_p(r['p'])} | {_p(r['p_holm'])} |")
    return "\n".join(lines)


def hyper_section(hp: Mapping) -> str:
    lines = []
    if hp.get("cv"):
        lines.append(f"Chosen by case-grouped cross-validation (`{hp.get('cv_summary')}`, "
                     "highest mean final-epoch validation DSC over the folds):")
        lines.append("")
        lines.append("| Model | lr | batch size | CV DSC mean ± std |")
        lines.append("|---|---|---|---|")
        for k in sorted(hp["cv"], key=lambda m: list(LABELS).index(m) if m in LABELS else 9):
            c = hp["cv"][k]
            if c:
                lines.append(f"| {LABELS.get(k, k)} | {c['lr']:g} | {c['batch_size']} "
                             f"| {_f(c['mean'])} ± {_f(c['std'])} |")
        lines.append("")
    lines.append("| Model | checkpoint | input size | filters | lr | batch size | max epochs |")
    lines.append("|---|---|---|---|---|---|---|")
    for k, r in hp.get("runs", {}).items():
        if r.get("assembled"):
            train_cols = "assembled from the SF and MF runs (no training) | | "
        else:
            train_cols = (f"{r.get('lr', 'n/a')} | {r.get('batch_size', 'n/a')} "
                          f"| {r.get('max_epochs', 'n/a')}")
            if r.get("joint"):
                train_cols += " (joint fine-tuning of the SF and MF runs)"
        lines.append(f"| {LABELS.get(k, k)} | `{r['checkpoint']}` | {r['image_size'][0]}x"
                     f"{r['image_size'][1]} | {r.get('filters')} | {train_cols} |")
    return "\n".join(lines)


def render_report(s: Mapping) -> str:
    per_case_rows = ["| Case | " + " | ".join(LABELS.get(k, k) for k in s["models"]) + " |",
                     "|---|" + "---|" * len(s["models"])]
    cases = sorted({c for k in s["models"] for c in s["per_case"][k]})
    for c in cases:
        per_case_rows.append(f"| {c} | " + " | ".join(
            _f(s["per_case"][k].get(c)) for k in s["models"]) + " |")
    parts = [
        (f"# Lumen segmentation on the held-out test cases (`{s['name']}`)" if s.get("splits")
         else f"# Lumen segmentation on every frame of the dataset (`{s['name']}`)"),
        "",
        f"- Dataset: `{s['dataset']}` ({s.get('dataset_name')}); "
        + (f"test cases: {', '.join(s['test_cases'])}" if s.get("splits") else
           f"all {len(s['test_cases'])} cases") + f"; {s['n_frames']} frames (every frame, "
        "scored at frame size after the network's prediction at its input size is resized "
        "back; an exported model through deploy.LumenDetector, a rejected mask as empty).",
        (f"- Splits: `{s['splits']}`; commit: `{s['commit']}`." if s.get("splits") else
         f"- Every frame of the dataset (`evaluate.cases=all`, no splits); commit: "
         f"`{s['commit']}`."),
        "",
        "## Results per frame",
        "",
        results_table(s),
        "",
        "![DSC box plot](dsc_boxplot.png)",
        "",
        "## Statistical tests on per-frame DSC",
        "",
        tests_section(s["tests"], "frame"),
        "",
        "Frames of one video are not independent, so the per-frame p-values are optimistic; the "
        "per-case tests below treat each case as one observation (median DSC over its frames).",
        "",
        "## Per case (median DSC)",
        "",
        "\n".join(per_case_rows),
        "",
        tests_section(s["tests"]["per_case"], "case"),
        "",
        "## Hyperparameters",
        "",
        hyper_section(s.get("hyperparameters", {})),
        "",
        "## Examples",
        "",
        "![overlays: ground truth green, prediction magenta](overlays.png)",
        "",
    ]
    return "\n".join(parts)


def write_report(summary: Mapping, path: Path) -> Path:
    return write_text_atomic(path, render_report(summary))


def cv_table(cv: Mapping) -> str:
    """Markdown: mean ± std validation DSC per grid point per model, the chosen one in bold."""
    lines = [f"# Cross-validation (`{cv.get('name')}`): validation DSC",
             "", f"{cv.get('n_folds')} case-grouped folds. Selection: {cv.get('selection')}; "
             "chosen in **bold** ✓. The best-epoch column is selected on the validation fold "
             "itself (optimistic) and shown only for comparison.", ""]
    for kind, m in cv["models"].items():
        lines += [f"## {LABELS.get(kind, kind)}", "",
                  "| lr | batch size | folds done | final-epoch DSC mean ± std | per fold "
                  "| best-epoch DSC mean |", "|---|---|---|---|---|---|"]
        ch = m.get("chosen") or {}
        for g in m["grid"]:
            mark = g["lr"] == ch.get("lr") and g["batch_size"] == ch.get("batch_size")
            cell = f"{_f(g['mean'])} ± {_f(g['std'])}"
            folds = ", ".join(_f(v) for v in g["folds"].values())
            lines.append(f"| {g['lr']:g} | {g['batch_size']} | {g['n']} | "
                         + (f"**{cell}** ✓" if mark else cell)
                         + f" | {folds} | {_f(g.get('best_epoch_mean'))} |")
        lines.append("")
    return "\n".join(lines)
