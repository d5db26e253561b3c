"""Importers round-trip a tiny synthetic video, a flat folder and a CVC-like folder."""

import cv2
import numpy as np

from lumenseg.data.check import check_dataset
from lumenseg.data.cli import main as data_main
from lumenseg.data.format import load_dataset, read_mask
from tests.data.source_files import write_annotated_video, write_cvc, write_flat


def _frames(n, h=24, w=32):
    rng = np.random.default_rng(0)
    out = []
    for i in range(n):
        img = np.full((h, w, 3), 40 + 20 * i, np.uint8)
        img += rng.integers(0, 5, img.shape, dtype=np.uint8)
        m = np.zeros((h, w), np.uint8)
        m[4:12, 4 + i: 12 + i] = 255
        out.append((img, m))
    return out


def test_video_roundtrip(tmp_path):
    data = _frames(5)
    # frame 2 not annotated -> two consecutive runs
    vid, masks = write_annotated_video(tmp_path, data, "frame_{:04d}.png", skip=2)
    out = tmp_path / "out"
    assert data_main(["import", "video", "--video", str(vid), "--masks", str(masks),
                      "--out", str(out), "--case", "p1"]) in (0, 2)
    ds = load_dataset(out)
    assert [c.case_id for c in ds.cases] == ["p1_part0", "p1_part1"]
    assert [len(c.frames) for c in ds.cases] == [2, 2]
    np.testing.assert_array_equal(read_mask(ds.cases[1].mask_path(0)), data[3][1] > 0)
    assert ds.cases[0].meta["source"] == "video" and ds.cases[0].meta["fps"] == 10


def test_flat_roundtrip_groups_by_base(tmp_path):
    src = tmp_path / "flat"
    data = _frames(4)
    for base in ("patA", "patB"):
        write_flat(src, data, base=base, first=1)
    out = tmp_path / "out"
    assert data_main(["import", "flat", "--src", str(src), "--out", str(out)]) == 0
    ds = load_dataset(out)
    assert [c.case_id for c in ds.cases] == ["patA", "patB"]
    assert all(len(c.frames) == 4 for c in ds.cases)
    img = cv2.imread(str(ds.case("patB").image_path(3)))
    np.testing.assert_array_equal(img, data[3][0])
    assert check_dataset(out).ok


def test_cvc_and_bad_source(tmp_path, capsys):
    src = write_cvc(tmp_path / "cvc", _frames(3))
    out = tmp_path / "out"
    assert data_main(["import", "cvc", "--src", str(src), "--out", str(out)]) == 0
    assert load_dataset(out).cases[0].meta["consecutive_video_frames"] is False
    assert data_main(["import", "flat", "--src", str(tmp_path / "nope"), "--out", str(out)]) == 2
    assert "does not exist" in capsys.readouterr().err
