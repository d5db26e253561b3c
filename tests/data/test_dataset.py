"""Windows, augmentation and splits."""

import numpy as np
import pytest
import torch

from deploy.preprocess import preprocess_frame
from deploy.sources import read_image
from lumenseg.data.augment import make_augmenter
from lumenseg.data.dataset import SequenceDataset, window_indices
from lumenseg.data.format import DatasetError, load_dataset
from lumenseg.data.splits import ensure_splits, load_splits, make_splits, split_items
from tests.helpers.data import make_toy_dataset


@pytest.fixture()
def ds(tmp_path):
    return load_dataset(make_toy_dataset(tmp_path / "ds", n_cases=6, n_frames=5, size=(32, 32)))


def test_window_order_and_padding():
    frames = [0, 1, 2, 3]
    assert window_indices(frames, 0, 3) == [0, 0, 0]
    assert window_indices(frames, 1, 3) == [0, 0, 1]
    assert window_indices(frames, 3, 3) == [1, 2, 3]
    assert window_indices(frames, 2, 1) == [2]


def test_samples_follow_the_contract_and_stay_in_their_case(ds):
    s = SequenceDataset(ds.cases, n_frames=3, image_size=32)
    assert len(s) == 30
    x = s[6]  # case01 frame 1
    assert x["case"] == "case01" and x["frame"] == 1
    assert x["frames"].shape == (3, 3, 32, 32) and x["frames"].dtype == torch.float32
    assert x["mask"].shape == (1, 32, 32) and set(x["mask"].unique().tolist()) <= {0.0, 1.0}
    c = ds.case("case01")
    # frame 1's window is [0, 0, 1] of its own case, never case00's last frame
    want = [preprocess_frame(read_image(c.image_path(i)), 32) for i in (0, 0, 1)]
    np.testing.assert_array_equal(x["frames"].numpy(), np.stack(want))
    assert 0.0 <= float(x["frames"].min()) and float(x["frames"].max()) <= 1.0


def test_items_restrict_targets_and_unknown_frame_raises(ds):
    s = SequenceDataset(ds.cases, items=[("case02", 4)], image_size=32)
    assert len(s) == 1 and s[0]["frame"] == 4
    with pytest.raises(DatasetError, match="case02"):
        SequenceDataset(ds.cases, items=[("case02", 99)], image_size=32)


def test_augmentation_same_geometry_for_all_frames_and_mask():
    aug = make_augmenter({"gamma": None, "hue": 0, "brightness": 0, "contrast": 0,
                          "saturation": 0, "zoom": 0, "p": 1.0})
    base = np.zeros((16, 16, 3), np.uint8)
    base[2, 5] = 255  # one bright marker pixel
    mask = np.zeros((16, 16), np.uint8)
    mask[2, 5] = 1
    for seed in range(8):
        frames, m = aug([base.copy(), base.copy(), base.copy()], mask.copy(), seed)
        pos = [tuple(np.argwhere(f[..., 0] == 255)[0]) for f in frames]
        assert len(set(pos)) == 1
        assert tuple(np.argwhere(m == 1)[0]) == pos[0]
        assert set(np.unique(m).tolist()) <= {0, 1}


def test_augmentation_seeded_and_colour_shared(ds):
    aug = make_augmenter({"p": 1.0})
    s = SequenceDataset(ds.cases, image_size=32)
    frames, mask = s.window(3)
    a, ma = aug(frames, mask, 123)
    b, mb = aug(frames, mask, 123)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True)) and np.array_equal(ma, mb)
    assert set(np.unique(ma).tolist()) <= {0, 1}


def test_splits_are_case_disjoint_and_bad_fold_raises(ds, tmp_path):
    sp = make_splits(ds, test_fraction=0.2, n_folds=3, seed=1)
    test = set(sp["test"])
    vals = [set(f["val"]) for f in sp["folds"]]
    assert all(not (a & b) for i, a in enumerate(vals) for b in vals[i + 1:])
    assert set().union(*vals) | test == {c.case_id for c in ds.cases}
    for f in sp["folds"]:
        assert not (set(f["train"]) & set(f["val"])) and not (set(f["train"]) & test)
    tr, va = split_items(sp, ds, "final")
    assert not ({c for c, _ in tr + va} & test)
    assert abs(len(va) / (len(tr) + len(va)) - 0.3) < 0.1
    with pytest.raises(ValueError, match="does not exist"):
        split_items(sp, ds, "fold_3")


def test_ensure_splits_persists_and_refuses_a_leak(ds, tmp_path):
    p = ensure_splits({"root": str(ds.root), "split": {"test_cases": ["case05"]}}, tmp_path, "r")
    sp = load_splits(p)
    assert sp["test"] == ["case05"]
    assert ensure_splits({"root": str(ds.root)}, tmp_path, "r") == p  # reused, not redrawn
    sp["folds"][0]["train"].append("case05")
    p.write_text(__import__("json").dumps(sp))
    with pytest.raises(DatasetError, match="test cases"):
        load_splits(p)


def test_dataset_marked_test_cases_are_used(tmp_path):
    root = make_toy_dataset(tmp_path / "m", n_cases=5, n_frames=3, test_cases=["case01"])
    sp = make_splits(load_dataset(root))
    assert sp["test"] == ["case01"]


def test_area_targets_keep_the_sub_pixel_boundary(tmp_path):
    """data.mask_resize=area: the target is the lumen's coverage of each network pixel, so a
    boundary between input pixels survives the resize; nearest keeps {0,1} samples."""
    from lumenseg.data.dataset import resize_mask_area

    m = np.zeros((8, 20), np.uint8)
    m[:, :7] = 1  # 7 of 20 columns: 1.4 of the 4 output columns at width 4
    a = resize_mask_area(m, (4, 4))
    assert a.dtype == np.uint8
    np.testing.assert_array_equal(a[0], [255, round(0.4 * 255), 0, 0])
    ds = load_dataset(make_toy_dataset(tmp_path / "ds", n_cases=2, n_frames=3, size=(40, 40)))
    hard = SequenceDataset(ds.cases, 3, 16)[0]["mask"]
    soft = SequenceDataset(ds.cases, 3, 16, mask_resize="area")[0]["mask"]
    assert set(torch.unique(hard).tolist()) <= {0.0, 1.0}
    assert 0.0 <= soft.min() and soft.max() <= 1.0 and len(torch.unique(soft)) > 2
    # the coverage sums to the lumen's area at the new scale (up to the 1/255 rounding)
    full = (read_mask_of(ds, 0) > 0).mean()
    assert abs(float(soft.mean()) - full) < 0.01
    with pytest.raises(ValueError, match="data.mask_resize"):
        SequenceDataset(ds.cases, 3, 16, mask_resize="bilinear")


def read_mask_of(ds, i):
    from lumenseg.data.format import read_mask

    c = ds.cases[0]
    return read_mask(c.mask_path(c.frames[i]))


def test_augmentation_keeps_soft_masks_soft_and_aligned():
    aug = make_augmenter({"gamma": None, "hue": 0, "brightness": 0, "contrast": 0,
                          "saturation": 0, "zoom": 0.1, "p": 1.0, "realism": 1.0})
    base = np.full((32, 32, 3), 120, np.uint8)
    cover = np.zeros((32, 32), np.uint8)
    cover[8:20, 10:22] = 255
    cover[8:20, 22] = 100  # a partly covered column
    base[cover >= 128] = 20
    for seed in range(6):
        frames, m = aug([base.copy()] * 3, cover.copy(), seed, soft=True)
        assert m.dtype == np.uint8 and m.shape == (32, 32)
        assert len(np.unique(m)) > 2  # still a coverage map, not {0, 255}
        frames_b, mb = aug([base.copy()] * 3, (cover >= 128).astype(np.uint8), seed)
        # the same geometry: the soft mask's core is the binary mask's lumen
        assert np.mean((m >= 128) == (mb > 0)) > 0.97
