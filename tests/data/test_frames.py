"""``lumenseg-data frames``: extraction, pre-labels in labelme/CVAT/COCO read back by the importers
(round trip), and the bad input of issue 26 (one line naming the file, exit 2, no output folder)."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from deploy.detector import LumenDetector
from lumenseg.data.cli import main as data_main
from lumenseg.data.format import load_dataset, read_mask
from lumenseg.data.prelabel import mask_polygons
from lumenseg.metrics import segmentation_scores
from tests.conftest import toy_onnx

H = W = 64


def frame(k: int, hw: tuple[int, int] = (H, W)) -> np.ndarray:
    """Grey tissue with noise and a red disc (the toy model's lumen) moving with ``k``."""
    rng = np.random.default_rng(k)
    img = np.clip(90 + rng.normal(0, 6, (*hw, 3)), 0, 255).astype(np.uint8)
    cv2.circle(img, (20 + 2 * k, 30), 11, (60, 60, 230), -1)
    return img


def write_folder(d: Path, n: int = 5, hw: tuple[int, int] = (H, W)) -> Path:
    d.mkdir(parents=True, exist_ok=True)
    for k in range(n):
        cv2.imwrite(str(d / f"clip{k}.png"), frame(k, hw))
    return d


def write_video(path: Path, n: int = 6) -> Path:
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, (W, H))
    for k in range(n):
        vw.write(frame(k))
    vw.release()
    return path


@pytest.fixture()
def model(tmp_path):
    toy_onnx(3, H, W, channel="red", threshold=0.5, k=40.0, folder=tmp_path / "toy")
    return tmp_path / "toy"


def test_folder_frames_written_in_order(tmp_path):
    src = write_folder(tmp_path / "src", 5)
    assert data_main([ "frames", str(src), "--out", str(tmp_path / "out"), "--every", "2"]) == 0
    doc = json.loads((tmp_path / "out" / "frames.json").read_text())
    assert [r["source_index"] for r in doc["frames"]] == [0, 2, 4]
    imgs = sorted((tmp_path / "out" / "images").glob("*.png"))
    assert [p.name for p in imgs] == ["src_000000.png", "src_000002.png", "src_000004.png"]
    assert np.array_equal(cv2.imread(str(imgs[1])), frame(2))  # lossless


def test_video_frames_every(tmp_path):
    video = write_video(tmp_path / "v.avi", 6)
    assert data_main(["frames", str(video), "--out", str(tmp_path / "out"), "--every", "3"]) == 0
    doc = json.loads((tmp_path / "out" / "frames.json").read_text())
    assert [r["source_index"] for r in doc["frames"]] == [0, 3]
    assert doc["kind"] == "video" and doc["size_hw"] == [H, W]


@pytest.mark.parametrize("fmt", ["labelme", "cvat", "coco"])
def test_prelabel_round_trip(tmp_path, model, fmt):
    """frames -> prelabel -> import: the imported masks are the detector's masks up to the
    polygon approximation."""
    src = write_folder(tmp_path / "src", 4)
    out = tmp_path / "out"
    assert data_main(["frames", str(src), "--out", str(out), "--prelabel", str(model),
                      "--format", fmt]) == 0
    doc = json.loads((out / "frames.json").read_text())
    det = LumenDetector(model)
    expected = []
    for k in range(4):
        d = det.update(frame(k))
        assert d.found and doc["frames"][k]["prelabel"]["found"]
        expected.append(d.mask)
    src_arg = {"labelme": out / "images", "coco": out / "annotations.json", "cvat": out}[fmt]
    ds_root = tmp_path / "ds"
    assert data_main(["import", fmt, "--src", str(src_arg), "--out", str(ds_root),
                      "--empty", "empty", "--fov", "none"]) == 0
    ds = load_dataset(ds_root)
    assert len(ds.cases) == 1 and ds.cases[0].frames == [0, 1, 2, 3]
    for k, want in enumerate(expected):
        got = read_mask(ds.cases[0].mask_path(k))
        assert got.shape == want.shape
        assert segmentation_scores(got, want)["dsc"] >= 0.97, k
        assert abs(int(got.sum()) - int(want.sum())) <= 0.05 * want.sum()
    if fmt == "cvat":
        assert (out / "cvat.zip").is_file()


def test_polygons_exact_without_simplification():
    m = np.zeros((40, 50), np.uint8)
    m[5:20, 8:30] = 1
    m[25:35, 35:45] = 1
    polys = mask_polygons(m, epsilon_px=0)
    assert len(polys) == 2
    from lumenseg.data.annotations.frame import Frame, rasterise

    assert np.array_equal(rasterise(Frame("x", (40, 50), polys), (40, 50)), m)


def _bad(capsys, argv: list[str], name: str, out: Path) -> None:
    assert data_main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and name in err[0], err
    assert not out.exists()
    assert not list(out.parent.glob(f".{out.name}.partial-*"))


def test_mixed_sizes_is_bad_input(tmp_path, capsys):
    src = write_folder(tmp_path / "src", 3)
    cv2.imwrite(str(src / "clip9.png"), frame(9, (48, 64)))
    _bad(capsys, ["frames", str(src), "--out", str(tmp_path / "out")], "clip9.png",
         tmp_path / "out")


def test_unreadable_image_is_bad_input(tmp_path, capsys):
    src = write_folder(tmp_path / "src", 3)
    (src / "clip7.png").write_bytes(b"\x89PNG\r\n\x1a\n truncated")
    _bad(capsys, ["frames", str(src), "--out", str(tmp_path / "out")], "clip7.png",
         tmp_path / "out")


def test_video_without_frames_is_bad_input(tmp_path, capsys):
    video = tmp_path / "empty.avi"
    cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10, (W, H)).release()
    _bad(capsys, ["frames", str(video), "--out", str(tmp_path / "out")], "empty.avi",
         tmp_path / "out")


def test_missing_prelabel_model_is_bad_input(tmp_path, capsys):
    src = write_folder(tmp_path / "src", 2)
    _bad(capsys, ["frames", str(src), "--out", str(tmp_path / "out"), "--prelabel",
                  str(tmp_path / "nomodel"), "--format", "labelme"], "nomodel", tmp_path / "out")


def test_annotation_naming_missing_image_is_bad_input(tmp_path, model, capsys):
    src = write_folder(tmp_path / "src", 3)
    out = tmp_path / "out"
    assert data_main(["frames", str(src), "--out", str(out), "--prelabel", str(model),
                      "--format", "coco"]) == 0
    (out / "images" / "src_000002.png").unlink()
    capsys.readouterr()
    for fov in ("auto", "none"):  # none: no frame is read for the FOV before writing
        _bad(capsys, ["import", "coco", "--src", str(out / "annotations.json"), "--out",
                      str(tmp_path / "ds"), "--empty", "empty", "--fov", fov],
             "src_000002.png", tmp_path / "ds")
