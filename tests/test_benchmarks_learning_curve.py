"""benchmarks/learning_curve.py: nested, source-balanced subsets; stills as 3-frame cases that
pass the dataset check; the summary's found rate and centre error."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import benchmarks.learning_curve as lc

ROOT = Path(__file__).resolve().parents[1]


def test_every_prefix_is_balanced_over_sources():
    ids = [f"a-{i}" for i in range(6)] + [f"b-{i}" for i in range(3)] + ["c-0"]
    order = lc.nested_order(ids, seed=0)
    assert sorted(order) == sorted(ids)
    first = [lc.source_of(c) for c in order[:3]]
    assert sorted(first) == ["a", "b", "c"]
    assert order == lc.nested_order(ids, seed=0) != lc.nested_order(ids, seed=1)


def test_subset_of_stills_passes_the_mf_check(tmp_path):
    from lumenseg.data.check import check_dataset
    from lumenseg.data.format import write_case, write_dataset_json

    rng = np.random.default_rng(0)
    for c in ("a-1", "b-2"):
        img = rng.integers(0, 255, (32, 32, 3), dtype=np.uint8)
        mask = np.zeros((32, 32), np.uint8)
        mask[8:20, 8:20] = 1
        write_case(tmp_path / "tuning", c, [img], [mask], {"source": "test", "subject": c,
                                                            "hue": None, "fps": None})
    write_dataset_json(tmp_path / "tuning", "tuning", ["a-1", "b-2"])
    sub = lc.make_subset(tmp_path / "tuning", ["b-2"], tmp_path / "sub")
    rep = check_dataset(sub, n_frames=3)
    assert rep.ok, rep.problems
    from lumenseg.data.format import load_dataset

    ds = load_dataset(sub)
    assert [c.case_id for c in ds.cases] == ["b-2"] and ds.cases[0].frames == [0, 1, 2]


def test_summary_counts_misses_against_found_rate():
    rows = [{"dsc": 0.9, "gt_empty": False, "found": True, "center_error_px": 5.0,
             "center_error_pct_width": 5.0},
            {"dsc": 0.0, "gt_empty": False, "found": False, "center_error_px": None,
             "center_error_pct_width": None},
            {"dsc": 1.0, "gt_empty": True, "found": False, "center_error_px": None,
             "center_error_pct_width": None}]
    s = lc.summarize(rows)
    assert s["found_rate"] == 0.5 and s["within_10pct_width"] == 0.5
    assert s["median_center_error_pct_width"] == 5.0 and s["n_with_lumen"] == 2


def test_resume_keeps_points_of_the_same_curve_and_names_a_differing_key(tmp_path):
    from benchmarks.learning_curve import RESUME_KEYS, resumed_points

    doc = {k: f"v-{k}" for k in RESUME_KEYS}
    prev = {**doc, "points": [{"n": 0}, {"n": 10}]}
    assert resumed_points(doc, prev, tmp_path / "c.json") == [{"n": 0}, {"n": 10}]
    k = RESUME_KEYS[-1]
    with pytest.raises(ValueError, match=f"--resume .*c.json: its '{k}' differs"):
        resumed_points(doc, {**prev, k: "other"}, tmp_path / "c.json")


def test_a_still_crop_is_the_declared_thumbnail_or_a_named_error():
    import cv2

    from benchmarks.real_frames_fetch import FetchError, still_crop

    img = np.zeros((40, 60, 3), np.uint8)
    img[10:20, 5:25] = 200
    data = cv2.imencode(".png", img)[1].tobytes()
    out = cv2.imdecode(np.frombuffer(still_crop(data, {"crop": [5, 10, 20, 10], "width": 20,
                                                       "height": 10}, "s"), np.uint8), 1)
    assert out.shape == (10, 20, 3) and (out == 200).all()
    with pytest.raises(FetchError, match="outside the 60x40"):
        still_crop(data, {"crop": [50, 10, 20, 10], "width": 20, "height": 10}, "s")
    with pytest.raises(FetchError, match="sources.json says 21x10"):
        still_crop(data, {"crop": [5, 10, 20, 10], "width": 21, "height": 10}, "s")
