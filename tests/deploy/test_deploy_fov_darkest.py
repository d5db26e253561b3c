"""The field of view (deploy.fov) and the dark-region baseline (deploy.darkest)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from deploy import LumenDetector
from deploy.darkest import DarkestRegionDetector, darkest_region
from deploy.fov.detect import detect_fov
from deploy.fov.shapes import circle_fov, fov_from_spec, fov_to_spec, octagon_fov
from tests.helpers.models import toy_onnx

H, W = 96, 128


def _scene(cx=80, cy=40, r=8, border="circle", seed=0):
    """A BGR frame: lit wall (texture), dark lumen disc at (cx, cy), black border around the FOV."""
    rng = np.random.default_rng(seed)
    img = rng.integers(140, 200, (H, W, 3), dtype=np.uint8)
    img = cv2.GaussianBlur(img, (0, 0), 1.5)
    cv2.circle(img, (cx, cy), r, (12, 10, 14), -1)
    fov = {"circle": circle_fov((H, W), (W - 1) / 2, (H - 1) / 2, 52),
           "octagon": octagon_fov((H, W), (W - 1) / 2, (H - 1) / 2, 46), None: None}[border]
    if fov is not None:
        img[fov == 0] = rng.integers(0, 6, (int((fov == 0).sum()), 3), dtype=np.uint8)
        cv2.putText(img, "T1", (0, H - 3), cv2.FONT_HERSHEY_PLAIN, 0.7, (255, 255, 255), 1)
    return img, fov


@pytest.mark.parametrize("border", ["circle", "octagon"])
def test_detect_fov_recovers_the_border(border):
    frames = [_scene(40 + 10 * i, 40, border=border, seed=i)[0] for i in range(4)]
    true = _scene(border=border)[1]
    est = detect_fov(frames)
    iou = (est & true).sum() / (est | true).sum()
    near = cv2.dilate(true, np.ones((3, 3), np.uint8))  # the 1 px tolerance band at the edge
    assert not (est & (1 - near)).any()  # overlay text in the border does not widen it
    assert iou > 0.92  # the estimate keeps 1-2 px inside the edge (deploy.fov.detect.fov_from_work)


def test_no_border_and_a_dark_edge_are_not_a_fov():
    assert detect_fov([_scene(border=None)[0]]).all()
    img, _ = _scene(border=None)
    img[:, :30] = 3  # the lumen along one edge (a wall approach) is not a border
    assert detect_fov([img]).all()


def test_fov_from_spec():
    m = fov_from_spec({"kind": "circle", "r": 10}, (40, 40))
    assert m[20, 20] == 1 and m[0, 0] == 0 and abs(m.sum() - np.pi * 100) < 40
    with pytest.raises(ValueError, match="kind"):
        fov_from_spec({"kind": "hexagon"}, (8, 8))


@pytest.mark.parametrize("border", ["circle", "octagon"])
def test_detector_never_reports_the_border_as_lumen(tmp_path, border):
    # prob = sigmoid(k (0.25 - R(t))): everything dark is lumen (what a naive net learns)
    toy_onnx(channel="red", threshold=0.25, k=40.0, dark=True, folder=tmp_path / "dark")
    spec = fov_to_spec(_scene(border=border)[1])  # the camera config / case.json form
    with_fov, without = LumenDetector(tmp_path / "dark"), LumenDetector(tmp_path / "dark", fov=None)
    given = LumenDetector(tmp_path / "dark", fov=spec)
    for i in range(5):
        img, fov = _scene(80, 40, border=border, seed=i)
        d, d0, dg = with_fov.update(img), without.update(img), given.update(img)
        for det in (d, dg):  # from the first frame on, detected or given
            assert det.found and not (det.mask & (1 - fov)).any()
            assert np.hypot(det.raw_center[0] - 80, det.raw_center[1] - 40) < 2.0
        assert (d0.mask & (1 - fov)).sum() > 0.9 * (1 - fov).sum()  # the model alone: border
    assert np.hypot(d.center[0] - 80, d.center[1] - 40) < 2.0  # the moving average too
    assert np.hypot(d0.raw_center[0] - 80, d0.raw_center[1] - 40) > 10.0  # the border pulls it


@pytest.mark.parametrize("border", ["circle", "octagon"])
def test_darkest_never_reports_the_border(border):
    det = DarkestRegionDetector()
    for i in range(3):
        img, fov = _scene(60, 30, border=border, seed=i)
        d = det.update(img)
        assert d.found and not (d.mask & (1 - fov)).any()
        assert np.hypot(d.raw_center[0] - 60, d.raw_center[1] - 30) < 2.0


def test_fov_spec_round_trip_and_scaling():
    for border in ("circle", "octagon"):
        fov = _scene(border=border)[1]
        spec = fov_to_spec(fov)
        np.testing.assert_array_equal(fov_from_spec(spec, fov.shape), fov)  # exact at its size
        big = fov_from_spec(spec, (2 * H, 2 * W))
        ref = cv2.resize(fov, (2 * W, 2 * H), interpolation=cv2.INTER_NEAREST)
        assert (big != ref).mean() < 0.02
    assert fov_to_spec(np.ones((4, 4), np.uint8))["kind"] == "none"
    with pytest.raises(ValueError, match="points"):
        fov_from_spec({"kind": "polygon", "points": [[0, 0], [1, 1]]}, (8, 8))


def test_darkest_finds_the_dark_opening_inside_the_fov():
    det = DarkestRegionDetector()
    for i in range(3):
        img, fov = _scene(44 + 5 * i, 52, seed=i)
        d = det.update(img)
    assert d.found and not (d.mask & (1 - fov)).any()
    assert np.hypot(d.raw_center[0] - 54, d.raw_center[1] - 52) < 1.5
    assert d.center is not None  # the moving average of the found centres


def test_darkest_says_no_lumen_on_a_flat_wall():
    img = np.full((H, W, 3), 150, np.uint8)
    mask, reason = darkest_region(img)
    assert not mask.any() and "contrast" in reason
    d = DarkestRegionDetector(fov=None).update(img)
    assert not d.found and d.center is None and d.area == 0.0
    with pytest.raises(TypeError):
        DarkestRegionDetector(bogus=1.0)
