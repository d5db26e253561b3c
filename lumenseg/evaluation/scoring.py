"""Per-frame segmentation scores of a binary prediction against the ground truth (numpy).

Definitions (pred P, ground truth G, both {0,1} masks of the same size; TP = |P & G| etc.):

- DSC = 2TP / (2TP + FP + FN) (empty/empty = 1, exactly one empty = 0);
- IoU = TP / (TP + FP + FN), with the same empty rule (empty/empty = 1);
- precision = TP / (TP + FP): 1 when both are empty, 0 when P is empty but G is not;
- recall = TP / (TP + FN): 1 when both are empty, 0 when G is empty but P is not;
- centre error (px) = Euclidean distance between the centroids (m10/m00, m01/m00) of P and G in
  frame pixels; ``None`` when either mask is empty. Such frames are counted in
  :func:`center_error_summary`, never silently dropped;
- found rate = the share of frames with a lumen (G non-empty) where the model reported one (a
  non-empty P, or for an exported model ``found`` of deploy.LumenDetector's "no lumen" rule);
  false-positive rate = the share of frames without a lumen where it reported one.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

import numpy as np

from deploy.center import mask_center
from lumenseg.evaluation.stats import describe
from lumenseg.metrics import segmentation_scores


def frame_scores(pred: np.ndarray, gt: np.ndarray) -> dict:
    """Scores of one frame: {dsc, iou, precision, recall, center_error_px, pred_empty, gt_empty}.

    DSC, IoU, precision and recall come from ``lumenseg.metrics.segmentation_scores`` (the
    project's one definition, including the empty-mask rules above).
    """
    p = (np.asarray(pred) > 0).astype(np.uint8)
    g = (np.asarray(gt) > 0).astype(np.uint8)
    if p.shape != g.shape:
        raise ValueError(f"prediction {p.shape} and ground truth {g.shape} differ in size")
    s = segmentation_scores(p, g)
    cp, cg = mask_center(p), mask_center(g)  # deploy's, the detector's own
    err = None if cp is None or cg is None else float(np.hypot(cp[0] - cg[0], cp[1] - cg[1]))
    return {"dsc": float(s["dsc"]), "iou": float(s["iou"]), "precision": float(s["precision"]),
            "recall": float(s["recall"]), "center_error_px": err, "pred_empty": cp is None,
            "gt_empty": cg is None}


METRICS = ("dsc", "iou", "precision", "recall", "center_error_px")


def summarize_rows(rows: Iterable[Mapping]) -> dict:
    """Medians/IQR etc. of every metric over per-frame rows, plus the empty-mask counts."""
    rows = list(rows)
    out = {m: describe([r[m] for r in rows if r[m] is not None]) for m in METRICS}
    out["n_frames"] = len(rows)
    out["center_error_px"].update(center_error_summary(rows))
    out.update(found_summary(rows))
    return out


def found_summary(rows: Iterable[Mapping]) -> dict:
    """{found_rate, n_with_lumen, false_positive_rate, n_without_lumen} (rates None if no such
    frames); a row's ``found`` defaults to a non-empty prediction."""
    rows = list(rows)
    found = [r.get("found", not r["pred_empty"]) for r in rows]
    lum = [f for f, r in zip(found, rows, strict=True) if not r["gt_empty"]]
    non = [f for f, r in zip(found, rows, strict=True) if r["gt_empty"]]
    return {"found_rate": sum(lum) / len(lum) if lum else None, "n_with_lumen": len(lum),
            "false_positive_rate": sum(non) / len(non) if non else None,
            "n_without_lumen": len(non)}


def center_error_summary(rows: Iterable[Mapping]) -> dict:
    """How many frames have no centre error and why: {n_missing, pred_empty, gt_empty, both_empty}."""
    rows = list(rows)
    pe = sum(1 for r in rows if r["pred_empty"] and not r["gt_empty"])
    ge = sum(1 for r in rows if r["gt_empty"] and not r["pred_empty"])
    both = sum(1 for r in rows if r["pred_empty"] and r["gt_empty"])
    return {"n_missing": pe + ge + both, "pred_empty_only": pe, "gt_empty_only": ge,
            "both_empty": both}


def per_case(rows: Iterable[Mapping], metric: str = "dsc") -> dict[str, float]:
    """Median of ``metric`` per case over its frames (None values skipped; NaN if none)."""
    by: dict[str, list[float]] = {}
    for r in rows:
        by.setdefault(r["case"], [])
        if r[metric] is not None:
            by[r["case"]].append(float(r[metric]))
    return {c: float(np.median(v)) if v else float("nan") for c, v in sorted(by.items())}
