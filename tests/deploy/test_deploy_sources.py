"""``python -m deploy MODEL SOURCE`` on a folder of frames or a glob, the per-frame CSV/JSON beside
the annotated video, the contour overlay, and bad sources (deploy/sources.py)."""

from __future__ import annotations

import csv
import json

import cv2
import numpy as np
import pytest

from deploy.__main__ import annotate, main
from deploy.detector import LumenDetector
from deploy.sources import iter_frames


def _folder(tmp_path, disk_frame, n=5, name="clip"):
    d = tmp_path / name
    d.mkdir()
    for k in range(n):  # frame10 after frame9: natural order
        cv2.imwrite(str(d / f"frame{k * 5}.png"), disk_frame(160, 120, 40 + 15 * k, 60, 18))
    return d


def _count(video) -> int:
    cap = cv2.VideoCapture(str(video))
    n = 0
    while cap.read()[0]:
        n += 1
    return n


def test_natural_order_of_a_folder(tmp_path, disk_frame):
    d = _folder(tmp_path, disk_frame, 4)
    assert [f.name.rsplit("/", 1)[-1] for f in iter_frames(str(d))] == [
        "frame0.png", "frame5.png", "frame10.png", "frame15.png"]


@pytest.mark.parametrize("as_glob", [False, True])
def test_folder_or_glob_writes_video_csv_json(tmp_path, red_folder, disk_frame, capsys, as_glob):
    d = _folder(tmp_path, disk_frame, 5)
    src = str(d / "frame*.png") if as_glob else str(d)
    out = tmp_path / "res" / "annotated.mp4"
    assert main([str(red_folder), src, "--out", str(out)]) == 0
    assert _count(out) == 5
    with open(out.with_suffix(".csv")) as fh:
        rows = list(csv.DictReader(fh))
    assert [r["frame"] for r in rows] == ["0", "1", "2", "3", "4"]
    assert all(r["found"] == "True" and r["reason"] == "ok" for r in rows)
    xs = [float(r["raw_center_x_px"]) for r in rows]
    assert np.allclose(xs, [40, 55, 70, 85, 100], atol=1.5)  # camera px of the red disc
    doc = json.loads(out.with_suffix(".json").read_text())
    assert doc["frames"] == 5 and len(doc["rows"]) == 5 and doc["rows"][2]["name"].endswith(
        "frame10.png")
    assert 0 < doc["rows"][0]["area"] < 0.2 and doc["rows"][0]["latency_ms"] > 0
    assert "per frame" in capsys.readouterr().out


def test_default_out_beside_a_folder(tmp_path, red_folder, disk_frame):
    d = _folder(tmp_path, disk_frame, 3)
    assert main([str(red_folder), str(d)]) == 0
    assert _count(tmp_path / "clip_annotated.mp4") == 3
    assert (tmp_path / "clip_annotated.csv").is_file()


def test_overlay_is_a_contour_not_a_fill(red_folder, disk_frame):
    f = disk_frame(160, 120, 80, 60, 30)
    d = LumenDetector(red_folder).update(f)
    a = annotate(f, d)
    assert a.shape == f.shape  # never cropped
    inner = (slice(50, 56), slice(62, 68))  # inside the disc, away from its outline and centre
    assert np.array_equal(a[inner], f[inner])  # the frame still shows through
    m = d.mask.astype(np.uint8)
    border = (m - cv2.erode(m, np.ones((3, 3), np.uint8))) > 0
    changed = (a != f).any(axis=-1)
    assert changed[border].mean() > 0.9  # the outline covers the mask's border
    assert (a[border, 1].astype(int) - f[border, 1] > 80).mean() > 0.9  # in green (found)


def test_mixed_sizes_folder_is_bad_input(tmp_path, red_folder, disk_frame, capsys):
    d = _folder(tmp_path, disk_frame, 3)
    cv2.imwrite(str(d / "frame99.png"), disk_frame(100, 80, 40, 40, 10))
    out = tmp_path / "a.mp4"
    assert main([str(red_folder), str(d), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "frame99.png" in err[0]
    assert not list(tmp_path.glob("a.*")) and not list(tmp_path.glob(".a.*"))


def test_unreadable_frame_and_empty_video_are_bad_input(tmp_path, red_folder, disk_frame,
                                                        capsys):
    d = _folder(tmp_path, disk_frame, 2)
    (d / "frame7.png").write_bytes(b"not a png")
    assert main([str(red_folder), str(d), "--out", str(tmp_path / "a.mp4")]) == 2
    assert "frame7.png" in capsys.readouterr().err
    video = tmp_path / "empty.avi"
    cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10, (64, 64)).release()
    assert main([str(red_folder), str(video), "--out", str(tmp_path / "b.mp4")]) == 2
    assert "empty.avi" in capsys.readouterr().err
    assert not list(tmp_path.glob("*.mp4")) and not list(tmp_path.glob("*.csv"))
