"""lumenseg-data check finds every kind of problem and names the file."""

import json
import shutil

import cv2
import numpy as np
import pytest

from lumenseg.data.check import check_dataset
from lumenseg.data.cli import main as data_main
from tests.helpers.data import make_toy_dataset


@pytest.fixture()
def ds(tmp_path):
    return make_toy_dataset(tmp_path / "ds", n_cases=3, n_frames=4, size=(32, 32))


def _errors(root, **kw):
    rep = check_dataset(root, **kw)
    return rep, [(p.path, p.message) for p in rep.problems if p.fatal]


def test_valid_dataset_passes_with_summary(ds, capsys):
    rep, errs = _errors(ds)
    assert rep.ok and errs == []
    assert rep.summary["cases"] == 3 and rep.summary["frames"] == 12
    assert rep.summary["image_sizes"] == {"32x32": 12}
    assert 0 < rep.summary["lumen_area_fraction"]["mean"] < 1
    assert rep.summary["lumen_area_fraction"]["empty_fraction"] == 0.0
    assert data_main(["check", str(ds)]) == 0
    assert "OK" in capsys.readouterr().out


def test_empty_mask_fraction_is_reported(ds, capsys):
    for i in range(3):  # 3 of the 12 frames show no lumen
        cv2.imwrite(str(ds / "case00" / "masks" / f"{i:06d}.png"), np.zeros((32, 32), np.uint8))
    rep = check_dataset(ds)
    assert rep.ok
    a = rep.summary["lumen_area_fraction"]
    assert a["empty_masks"] == 3 and a["empty_fraction"] == pytest.approx(0.25)
    assert data_main(["check", str(ds)]) == 0
    assert "empty masks 3 (25.0% of frames: no lumen in view)" in capsys.readouterr().out


def _truncate(p):
    b = p.read_bytes()
    p.write_bytes(b[: len(b) // 2])


def _nonbinary(p):
    m = np.zeros((32, 32), np.uint8)
    m[:4] = 7
    cv2.imwrite(str(p), m)


def _resize(p):
    cv2.imwrite(str(p), np.zeros((16, 32), np.uint8))


@pytest.mark.parametrize(
    "damage, rel, needle, named",
    [
        (_truncate, "case00/images/000001.png", "unreadable or truncated image", None),
        (lambda p: p.unlink(), "case01/masks/000002.png", "image without mask",
         "case01/images/000002.png"),
        (lambda p: shutil.copy(p, p.parent / "000009.png"), "case01/masks/000000.png",
         "mask without image", "case01/masks/000009.png"),
        (_resize, "case02/masks/000003.png", "differs from its image", None),
        (_nonbinary, "case02/masks/000001.png", "not binary", None),
        (lambda p: p.write_text("{not json"), "case00/case.json", "malformed case.json", None),
        (lambda p: p.unlink(), "case00/case.json", "missing case.json", None),
        (lambda p: p.write_text("[1, 2"), "dataset.json", "malformed dataset.json", None),
    ],
)
def test_each_problem_is_found_and_named(ds, damage, rel, needle, named):
    damage(ds / rel)
    rep, errs = _errors(ds)
    assert not rep.ok
    assert any(p == str(ds / (named or rel)) and needle in m for p, m in errs), errs


def test_gap_in_indices(ds):
    for sub in ("images", "masks"):
        (ds / "case01" / sub / "000001.png").unlink()
    _, errs = _errors(ds)
    assert any("gap in frame indices" in m and p.endswith("case01") for p, m in errs)


def test_short_case_fatal_for_mf_only(tmp_path):
    root = make_toy_dataset(tmp_path / "s", n_cases=2, n_frames=2)
    assert not check_dataset(root, n_frames=3).ok
    rep = check_dataset(root, n_frames=1)
    assert rep.ok and any("needs >= 3" in p.message for p in rep.problems)


def test_empty_and_missing(tmp_path, capsys):
    root = tmp_path / "e"
    root.mkdir()
    assert data_main(["check", str(root)]) == 2
    assert "missing dataset.json" in capsys.readouterr().out
    (root / "dataset.json").write_text(json.dumps({"cases": []}))
    _, errs = _errors(root)
    assert any("empty dataset" in m for _, m in errs)


def test_check_never_modifies(ds):
    before = {p: p.read_bytes() for p in ds.rglob("*") if p.is_file()}
    _truncate(ds / "case00/images/000000.png")
    before[ds / "case00/images/000000.png"] = (ds / "case00/images/000000.png").read_bytes()
    check_dataset(ds)
    after = {p: p.read_bytes() for p in ds.rglob("*") if p.is_file()}
    assert before == after
