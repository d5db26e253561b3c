import math

import numpy as np
import pytest

from deploy.center import CenterFilter, mask_center, remove_small_components
from deploy.preprocess import probability_mask
from deploy.window import FrameWindow


def test_mask_center_known_rectangle():
    m = np.zeros((240, 320), np.uint8)
    m[100:121, 200:241] = 1  # rows 100..120 -> y 110, cols 200..240 -> x 220
    assert mask_center(m) == pytest.approx((220.0, 110.0))
    assert mask_center(m * 255) == pytest.approx((220.0, 110.0))


def test_mask_center_empty_and_bad_shape():
    assert mask_center(np.zeros((10, 12), np.uint8)) is None
    with pytest.raises(ValueError, match="2-D"):
        mask_center(np.zeros((4, 4, 3), np.uint8))


def test_moving_average_of_last_four():
    f = CenterFilter(4)
    pts = [(0, 0), (4, 8), (8, 16), (12, 24), (16, 32)]
    outs = [f.update(p) for p in pts]
    assert outs[0] == (0.0, 0.0)
    assert outs[1] == pytest.approx((2.0, 4.0))
    assert outs[3] == pytest.approx((6.0, 12.0))
    assert outs[4] == pytest.approx((10.0, 20.0))  # mean of the last 4 only


def test_missing_detection_does_not_poison_average():
    f = CenterFilter(4)
    f.update((10, 10))
    assert f.update(None) is None
    assert f.update((float("nan"), 3.0)) is None
    assert len(f) == 1
    assert f.update((20, 30)) == pytest.approx((15.0, 20.0))
    f.reset()
    assert len(f) == 0


def test_median_option_rejects_outlier():
    f = CenterFilter(4, "median")
    for p in [(10, 10), (11, 10), (12, 10)]:
        f.update(p)
    out = f.update((300, 10))
    assert out == pytest.approx((11.5, 10.0))
    assert all(math.isfinite(v) for v in out)
    with pytest.raises(ValueError, match="method"):
        CenterFilter(4, "mode")


def test_remove_small_components():
    m = np.zeros((50, 50), np.uint8)
    m[5:25, 5:25] = 1     # 400 px
    m[40:43, 40:43] = 1   # 9 px speck
    out = remove_small_components(m, 20)
    assert out[41, 41] == 0 and out[10, 10] == 1 and out.sum() == 400
    assert remove_small_components(m, 0).sum() == 409


def test_ring_buffer_order_and_fill():
    w = FrameWindow(3, (3, 2, 2))
    frames = [np.full((3, 2, 2), i, np.float32) for i in range(5)]
    x = w.push(frames[0])
    assert x.shape == (1, 3, 3, 2, 2)
    assert [x[0, t, 0, 0, 0] for t in range(3)] == [0, 0, 0]  # filled with the first frame
    w.push(frames[1])
    x = w.push(frames[2])
    assert [x[0, t, 0, 0, 0] for t in range(3)] == [0, 1, 2]  # oldest first
    x = w.push(frames[3])
    assert [x[0, t, 0, 0, 0] for t in range(3)] == [1, 2, 3]
    w.reset()
    x = w.push(frames[4])
    assert [x[0, t, 0, 0, 0] for t in range(3)] == [4, 4, 4]
    with pytest.raises(ValueError, match="shape"):
        w.push(np.zeros((3, 4, 4), np.float32))


def test_mask_center_values01_gives_the_same_centre():
    rng = np.random.default_rng(0)
    m = (rng.random((48, 64)) > 0.7).astype(np.uint8)
    assert mask_center(m, values01=True) == mask_center(m)
    assert mask_center(m.astype(bool)) == mask_center(m)
    assert mask_center(m * 7) == mask_center(m)  # any non-zero counts as 1 by default


def test_probability_mask_resizes_then_thresholds():
    p = np.zeros((2, 2), np.float32)
    p[:, 1] = 1.0  # the boundary between the two network columns
    m = probability_mask(p, (4, 8), 0.5)
    assert m.shape == (4, 8) and m.dtype == np.uint8
    np.testing.assert_array_equal(m[0], [0, 0, 0, 0, 1, 1, 1, 1])


def test_mask_center_values01_matches_cv2_moments_exactly():
    """The column/row-count centre (values01) is bit for bit cv2.moments' m10/m00, m01/m00."""
    import cv2

    rng = np.random.default_rng(3)
    for shape in ((480, 640), (1, 7), (9, 1), (160, 160)):
        m = (rng.random(shape) < rng.uniform(0.01, 0.9)).astype(np.uint8)
        mom = cv2.moments(m, binaryImage=False)
        want = (mom["m10"] / mom["m00"], mom["m01"] / mom["m00"]) if mom["m00"] else None
        assert mask_center(m, values01=True) == want
        assert mask_center(m) == want
    assert mask_center(np.zeros((4, 5), np.uint8), values01=True) is None
