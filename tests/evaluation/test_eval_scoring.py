"""Per-frame scores: hand-computed values and the empty-mask rules."""

import numpy as np
import pytest

from lumenseg.evaluation import scoring
from lumenseg.metrics import dice_score


def _rect(h, w, y0, y1, x0, x1):
    m = np.zeros((h, w), np.uint8)
    m[y0:y1, x0:x1] = 1
    return m


def test_half_overlap():
    g = _rect(10, 10, 0, 4, 0, 4)  # 16 px, centroid (1.5, 1.5)
    p = _rect(10, 10, 0, 4, 2, 6)  # 16 px, 8 overlap, centroid (3.5, 1.5)
    s = scoring.frame_scores(p, g)
    assert s["dsc"] == pytest.approx(0.5)
    assert s["dsc"] == pytest.approx(dice_score(p, g))
    assert s["iou"] == pytest.approx(8 / 24)
    assert s["precision"] == pytest.approx(0.5) and s["recall"] == pytest.approx(0.5)
    assert s["center_error_px"] == pytest.approx(2.0)
    assert not s["pred_empty"] and not s["gt_empty"]


@pytest.mark.parametrize(
    "pred_on, gt_on, dsc, precision, recall",
    [(False, False, 1.0, 1.0, 1.0), (True, False, 0.0, 0.0, 0.0), (False, True, 0.0, 0.0, 0.0)],
)
def test_empty_rules(pred_on, gt_on, dsc, precision, recall):
    full = _rect(8, 8, 2, 6, 2, 6)
    empty = np.zeros((8, 8), np.uint8)
    s = scoring.frame_scores(full if pred_on else empty, full if gt_on else empty)
    assert (s["dsc"], s["precision"], s["recall"]) == (dsc, precision, recall)
    assert s["iou"] == dsc and s["center_error_px"] is None
    assert (s["pred_empty"], s["gt_empty"]) == (not pred_on, not gt_on)


def test_center_error_counts_and_summary():
    g = _rect(8, 8, 2, 6, 2, 6)
    z = np.zeros((8, 8), np.uint8)
    rows = []
    for k, (p, t) in enumerate([(g, g), (z, g), (g, z), (z, z)]):
        rows.append({"case": "c0" if k < 2 else "c1", "frame": k, **scoring.frame_scores(p, t)})
    cs = scoring.center_error_summary(rows)
    assert cs == {"n_missing": 3, "pred_empty_only": 1, "gt_empty_only": 1, "both_empty": 1}
    summ = scoring.summarize_rows(rows)
    assert summ["n_frames"] == 4 and summ["center_error_px"]["n"] == 1
    assert summ["center_error_px"]["median"] == 0.0
    assert scoring.per_case(rows) == {"c0": 0.5, "c1": 0.5}


def test_shape_mismatch():
    with pytest.raises(ValueError, match="differ in size"):
        scoring.frame_scores(np.zeros((4, 4)), np.zeros((4, 5)))
