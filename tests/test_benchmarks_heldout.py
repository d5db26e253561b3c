"""benchmarks/heldout_by_appearance.py on a hand-made summary."""

from __future__ import annotations

import json
from pathlib import Path

import benchmarks.heldout_by_appearance as hba

ROOT = Path(__file__).resolve().parents[1]



def test_medians_per_appearance_subset(tmp_path: Path) -> None:
    data = tmp_path / "data"
    for case, meta in (("a", {"realism": None, "border": None}),
                       ("b", {"realism": {"haze": 0.6}, "border": None}),
                       ("c", {"realism": None, "border": {"kind": "circle"}})):
        (data / case).mkdir(parents=True)
        (data / case / "case.json").write_text(json.dumps(meta))
    rows = [{"case": "a", "dsc": 0.9}, {"case": "a", "dsc": 0.8}, {"case": "b", "dsc": 0.2},
            {"case": "c", "dsc": 0.6}]
    run = tmp_path / "run" / "evaluation"
    run.mkdir(parents=True)
    (run / "summary.json").write_text(json.dumps({"dataset": str(data), "rows": {"ens": rows}}))
    out = tmp_path / "out.json"
    assert hba.main([f"x={tmp_path / 'run'}", "--out", str(out)]) == 0
    got = json.loads(out.read_text())["results"]["x"]["ens"]
    assert got["all"] == {"median_dsc": 0.7, "frames": 4, "cases": 3}
    assert abs(got["plain"]["median_dsc"] - 0.85) < 1e-9 and got["plain"]["frames"] == 2
    assert got["realism"]["median_dsc"] == 0.2 and got["border"]["median_dsc"] == 0.6
    assert "| x | ens | 0.700 (4) |" in out.with_suffix(".md").read_text()
    assert hba.main([f"y={tmp_path / 'nothing'}", "--out", str(out)]) == 2


def test_target_resize_round_trip(tmp_path: Path) -> None:
    """benchmarks/target_resize.py: the coverage target loses less than nearest sampling, and
    an input at the frames' own size loses nothing."""
    from benchmarks import target_resize
    from tests.helpers.data import make_toy_dataset

    root = make_toy_dataset(tmp_path / "ds", n_cases=2, n_frames=3, size=(60, 60))
    small = target_resize.round_trip_dsc(root, 16)
    same = target_resize.round_trip_dsc(root, 60)
    assert small["frames"] == same["frames"] > 0
    assert small["area"] > small["nearest"] and small["nearest"] < 1.0
    assert same["area"] == same["nearest"] == 1.0
    out = tmp_path / "t.json"
    assert target_resize.main(["--data", str(root), "--sizes", "16", "--out", str(out)]) == 0
    assert json.loads(out.read_text())["rows"][0]["size_px"] == [16, 16]


def test_val_fullsize_scores_a_checkpoint_on_the_val_frames(tmp_path: Path) -> None:
    """benchmarks/val_fullsize.py: a model's median val DSC at the frames' size, from a
    checkpoint and the run's splits (an untrained model scores something in [0, 1] on every
    val frame; a bad NAME=MODEL argument is refused)."""
    import pytest

    from benchmarks import val_fullsize
    from lumenseg.data.format import load_dataset
    from lumenseg.data.splits import make_splits, save_splits, split_items
    from lumenseg.models import build_model
    from lumenseg.training.checkpoint import save_checkpoint
    from tests.helpers.data import make_toy_dataset

    root = make_toy_dataset(tmp_path / "ds", n_cases=6, n_frames=4, size=(48, 48))
    ds = load_dataset(root)
    splits = save_splits(tmp_path / "splits.json", make_splits(ds, n_folds=3))
    _, val = split_items(json.loads(splits.read_text()), ds, "final")
    model = build_model("sf", filters=[4, 8])
    meta = {"kind": "sf", "filters": [4, 8], "image_size": [32, 32], "n_frames": 3,
            "threshold": 0.5}
    ck = save_checkpoint(tmp_path / "m.pt", {"model": model.state_dict(), "meta": meta})
    r = val_fullsize.val_dsc(str(ck), root, splits)
    assert r["frames"] == len(val) > 0 and r["image_size"] == [32, 32]
    assert 0.0 <= r["median_dsc"] <= 1.0
    out = tmp_path / "v.json"
    assert val_fullsize.main([f"a={ck}", f"b={ck}", "--data", str(root), "--splits",
                              str(splits), "--out", str(out)]) == 0
    res = json.loads(out.read_text())["results"]
    assert res["a"]["frames"] == len(res["a"]["per_frame"]) == len(val)
    assert res["b"]["vs_a"] == {"median_paired_diff": 0.0, "ci95": [0.0, 0.0]}  # the same model
    with pytest.raises(SystemExit):
        val_fullsize.main([str(ck), "--data", str(root), "--splits", str(splits)])


def test_label_depth_scores_labellings_and_models(tmp_path: Path) -> None:
    """benchmarks/label_depth.py: the reference labels score 1 against themselves and less
    against shrunken masks; a model is scored against every labelling and names its best."""
    import shutil

    import cv2
    import numpy as np

    from benchmarks import label_depth
    from lumenseg.data.format import load_dataset
    from lumenseg.data.splits import make_splits, save_splits
    from lumenseg.models import build_model
    from lumenseg.training.checkpoint import save_checkpoint
    from tests.helpers.data import make_toy_dataset

    root = make_toy_dataset(tmp_path / "ds", n_cases=6, n_frames=4, size=(48, 48))
    ds = load_dataset(root)
    splits = save_splits(tmp_path / "splits.json", make_splits(ds, test_cases=["case00", "case01"]))
    shrunk = Path(shutil.copytree(root, tmp_path / "shrunk"))
    for p in shrunk.rglob("masks/*.png"):
        m = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
        cv2.imwrite(str(p), cv2.erode(m, np.ones((5, 5), np.uint8)))
    model = build_model("sf", filters=[4, 8])
    meta = {"kind": "sf", "filters": [4, 8], "image_size": [32, 32], "n_frames": 3,
            "threshold": 0.5}
    ck = save_checkpoint(tmp_path / "m.pt", {"model": model.state_dict(), "meta": meta})
    r = label_depth.label_depth({"25": root, "24": shrunk}, splits, "test", {"m": str(ck)})
    assert r["frames"] == 8 and r["labels"]["25"] == 1.0 and r["labels"]["24"] < 1.0
    assert set(r["models"]["m"]["by_label"]) == {"25", "24"}
    assert r["models"]["m"]["best"] in ("25", "24")
    out = tmp_path / "l.json"
    assert label_depth.main(["--data", f"25={root}", "--data", f"24={shrunk}", "--splits",
                             str(splits), "--out", str(out)]) == 0
    assert json.loads(out.read_text())["labels"]["25"] == 1.0
    assert label_depth.main(["--data", f"25={tmp_path / 'none'}", "--splits", str(splits),
                             "--out", str(out)]) == 2
    assert label_depth.main(["--data", str(root), "--splits", str(splits), "--out", str(out)]) == 2


def test_flip_tta_is_flip_equivariant_and_scores_every_frame(tmp_path: Path) -> None:
    """benchmarks/flip_tta.py: averaging over the four flips makes any model's output flip
    with its input (which a wrong flip-back breaks), the plain kind is the model itself, and
    every test frame is scored."""
    import torch

    from benchmarks import flip_tta
    from lumenseg.data.format import load_dataset
    from lumenseg.data.splits import make_splits, save_splits
    from lumenseg.models import build_model
    from lumenseg.training.checkpoint import save_checkpoint
    from tests.helpers.data import make_toy_dataset

    torch.manual_seed(0)
    model = build_model("sf", filters=[4, 8]).eval()
    x = torch.rand(2, 3, 3, 32, 32)  # N, T, C, H, W
    with torch.no_grad():
        tta = flip_tta.FlipTTA(model, flip_tta.FLIPS["hvflip"])
        assert torch.allclose(tta(x.flip(-1)), tta(x).flip(-1), atol=1e-4)
        assert torch.allclose(tta(x.flip(-2)), tta(x).flip(-2), atol=1e-4)
        plain = flip_tta.FlipTTA(model, flip_tta.FLIPS["plain"])
        assert torch.allclose(torch.sigmoid(plain(x)), torch.sigmoid(model(x)), atol=1e-5)
        assert not torch.allclose(model(x.flip(-1)), model(x).flip(-1), atol=1e-4)
    root = make_toy_dataset(tmp_path / "ds", n_cases=6, n_frames=4, size=(48, 48))
    splits = save_splits(tmp_path / "splits.json",
                         make_splits(load_dataset(root), test_cases=["case00", "case01"]))
    meta = {"kind": "sf", "filters": [4, 8], "image_size": [32, 32], "n_frames": 3,
            "threshold": 0.5}
    ck = save_checkpoint(tmp_path / "m.pt", {"model": model.state_dict(), "meta": meta})
    out = tmp_path / "f.json"
    assert flip_tta.main(["--model", str(ck), "--data", str(root), "--splits", str(splits),
                          "--out", str(out)]) == 0
    res = json.loads(out.read_text())["results"]
    assert res["plain"]["frames"] == res["hvflip"]["frames"] == 8
    assert "vs_plain" in res["hflip"] and "vs_plain" not in res["plain"]
    assert flip_tta.main(["--model", str(tmp_path / "none.pt"), "--data", str(root),
                          "--splits", str(splits), "--out", str(out)]) == 2
