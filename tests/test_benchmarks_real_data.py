"""benchmarks/real_frames.py, real_frames_fetch.py and finetune_recipe.py on tiny inputs; the
committed real-frame labels (benchmarks/data/real_frames/) parse, lie inside their images and
split by source."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from benchmarks import finetune_recipe, real_frames
from deploy.fov.shapes import circle_fov
from lumenseg.data.format import write_case, write_dataset_json
from lumenseg.models import build_model
from lumenseg.training.checkpoint import save_checkpoint

ROOT = Path(__file__).resolve().parents[1]


H, W = 64, 80


def _dataset(root: Path, n_cases=2, n=3, test=True) -> Path:
    """Frames with a black circular border, a lit wall and a dark lumen disc (the ground truth)."""
    fov = circle_fov((H, W), (W - 1) / 2, (H - 1) / 2, 34)
    ids = []
    for c in range(n_cases):
        frames, masks = [], []
        for i in range(n):
            rng = np.random.default_rng(10 * c + i)
            img = cv2.GaussianBlur(rng.integers(120, 190, (H, W, 3), dtype=np.uint8), (0, 0), 1)
            m = np.zeros((H, W), np.uint8)
            cv2.circle(m, (30 + 4 * c + i, 30), 7, 1, -1)
            img[m > 0] = 15
            img[fov == 0] = 0
            frames.append(img)
            masks.append(m)
        write_case(root, f"c{c}", frames, masks, {"source": "test"})
        ids.append(f"c{c}")
    write_dataset_json(root, "t", ids, test_cases=ids if test else [])
    return root


def _real_root(root: Path) -> Path:
    """Two imported splits as real_frames_fetch.py --import writes them: one frame per case,
    cases named <source>-<stem>; source b's second frame is labelled empty (no lumen)."""
    fov = circle_fov((H, W), (W - 1) / 2, (H - 1) / 2, 34)
    for split, srcs in (("tuning", ("a",)), ("heldout", ("b",))):
        ids = []
        for src in srcs:
            for k in range(3):
                rng = np.random.default_rng(k)
                img = cv2.GaussianBlur(rng.integers(120, 190, (H, W, 3), dtype=np.uint8), (0, 0), 1)
                m = np.zeros((H, W), np.uint8)
                if not (src == "b" and k == 1):
                    cv2.circle(m, (28 + 5 * k, 30), 7, 1, -1)
                    img[m > 0] = 15
                img[fov == 0] = 0
                write_case(root / split, f"{src}-{k}", [img], [m], {"source": "labelme"})
                ids.append(f"{src}-{k}")
        write_dataset_json(root / split, split, ids, test_cases=[])
    return root


def test_real_frames_per_split_and_source_for_darkest_and_a_torch_model(tmp_path, capsys):
    root = _real_root(tmp_path / "real")
    torch.manual_seed(0)
    net = build_model("sf", [4, 8], "conv3d")
    pub = tmp_path / "pub"  # a published folder: plain state dict + weights.json
    pub.mkdir()
    torch.save(net.state_dict(), pub / "weights.pt")
    (pub / "weights.json").write_text(json.dumps({
        "build": {"kind": "sf", "filters": [4, 8], "mf_stem": "conv3d", "n_frames": 3},
        "meta": {"image_size": [32, 32], "threshold": 0.5}}))
    out = tmp_path / "o.json"
    rc = real_frames.main(["--real-root", str(root), "--model", f"pub={pub}", "--out", str(out)])
    assert rc == 0, capsys.readouterr().err
    res = json.loads(out.read_text())
    assert set(res["sets"]) == {"tuning", "heldout"}
    assert res["sets"]["tuning"]["cases"] == ["a-0", "a-1", "a-2"]
    tun, held = (res["sets"][s]["summary"]["darkest"] for s in ("tuning", "heldout"))
    assert set(tun["sources"]) == {"a"} and set(held["sources"]) == {"b"}
    t = tun["overall"]
    assert (t["n_lumen"], t["n_empty"], t["no_lumen_fp_rate"]) == (3, 0, None)
    assert t["found_rate"] == 1.0 and t["within_10pct"] == 1.0 and t["dsc_lumen_median"] > 0.7
    assert t["center_error_pct_width_median"] < 2.5 and t["border_marked_fraction_max"] == 0.0
    h = held["sources"]["b"]
    assert (h["n_lumen"], h["n_empty"]) == (2, 1)
    empty_row = [r for r in res["sets"]["heldout"]["rows"]["darkest"] if r["case"] == "b-1"][0]
    assert empty_row["gt_empty"] and h["no_lumen_fp_rate"] == float(empty_row["found"])
    assert res["sets"]["tuning"]["summary"]["pub"]["overall"]["border_marked_fraction_max"] == 0.0
    assert res["models"]["pub"]["runtime"].startswith("torch")
    # one split only
    assert real_frames.main(["--real-root", str(root), "--detector", "darkest", "--split",
                             "tuning", "--out", str(out)]) == 0
    assert set(json.loads(out.read_text())["sets"]) == {"tuning"}


def test_real_frames_summary_counts_misses_and_false_positives():
    def row(found, gt_empty, ce=None, dsc=0.0):
        return {"found": found, "gt_empty": gt_empty, "dsc": dsc, "iou": dsc, "precision": dsc,
                "recall": dsc, "center_error_px": ce, "pred_empty": not found,
                "center_error_pct": None if ce is None else ce, "area": 0.1, "width": 100,
                "border_marked": 0.0}
    rows = [row(True, False, 5.0, 0.8), row(True, False, 20.0, 0.4), row(False, False),
            row(True, True), row(False, True)]
    s = real_frames.summary(rows)
    assert (s["n_lumen"], s["n_empty"]) == (3, 2)
    assert s["found_rate"] == pytest.approx(2 / 3)
    assert s["within_10pct"] == pytest.approx(1 / 3) and s["within_10pct_frames"] == 1
    assert s["center_error_pct_width_median"] == pytest.approx(12.5)
    assert s["dsc_lumen_median"] == pytest.approx(0.4)  # 0.8, 0.4 and the miss's 0
    assert s["no_lumen_fp_rate"] == 0.5 and s["no_lumen_fp_frames"] == 1


def test_real_frames_bad_input_is_exit_2(tmp_path, capsys):
    data = _dataset(tmp_path / "d", test=False)
    assert real_frames.main(["--model", str(tmp_path / "nope"), "--real", str(data)]) == 2
    assert "no such file" in capsys.readouterr().err
    out = tmp_path / "x.json"
    assert real_frames.main(["--detector", "darkest", "--real-root", str(tmp_path / "none"),
                             "--out", str(out)]) == 2
    assert "real_frames_fetch.py" in capsys.readouterr().err  # says how to build it
    assert real_frames.main(["--detector", "darkest", "--no-real", "--synth", str(data),
                             "--out", str(out)]) == 2
    assert "test_cases" in capsys.readouterr().err
    assert not out.exists()


# ------------------------------------------------------------------ the committed label set
LABELS = ROOT / "benchmarks" / "data" / "real_frames"


def _sources() -> dict:
    return json.loads((LABELS / "sources.json").read_text())["sources"]


def test_real_frame_labels_parse_and_lie_inside_the_declared_image():
    from lumenseg.data.annotations.labelme import read_labelme

    srcs = _sources()
    n = 0
    for split in ("tuning", "heldout"):
        frames = read_labelme(LABELS / split)
        for name, fr in frames.items():
            src = srcs[name.split("-", 1)[0]]
            assert src["split"] == split, name
            decl = src["frames"][name]
            assert fr.size == (decl["height"], decl["width"]), name
            assert len(fr.polygons) <= 1 and not fr.masks
            for poly in fr.polygons:
                assert poly.shape[0] >= 3
                assert (poly >= 0).all() and (poly[:, 0] <= decl["width"] - 1).all()
                assert (poly[:, 1] <= decl["height"] - 1).all(), name
            flags = json.loads((LABELS / split / f"{Path(name).stem}.json").read_text())["flags"]
            assert flags["no_lumen"] == (len(fr.polygons) == 0), name
            n += 1
    assert n == sum(s["n_frames"] for s in srcs.values()) >= 100
    assert sum(s["n_lumen"] for s in srcs.values()) == sum(
        1 for sp in ("tuning", "heldout") for p in (LABELS / sp).glob("*.json")
        if json.loads(p.read_text())["shapes"])


def test_real_frame_splits_are_disjoint_by_source_and_held_out_is_large_enough():
    srcs = _sources()
    assert len(srcs) >= 3
    for name, s in srcs.items():
        assert s["commit"] and len(s["commit"]) == 40 and "licence" in s and s["repository"]
        files = {p.name.replace(".json", "") for p in (LABELS / s["split"]).glob(f"{name}-*.json")}
        assert files == {Path(f).stem for f in s["frames"]}, name  # every frame has its label
        other = "heldout" if s["split"] == "tuning" else "tuning"
        assert not list((LABELS / other).glob(f"{name}-*.json")), name
    held = [s for s in srcs.values() if s["split"] == "heldout"]
    assert held and sum(s["n_frames"] for s in held) >= 0.4 * sum(
        s["n_frames"] for s in srcs.values())
    # CVC-ColonDB and CVC-ClinicDB are the halves of CVC-EndoSceneStill: same side
    assert srcs["endoscene"]["split"] == srcs["colondb"]["split"] == srcs["clinicdb"]["split"]


# ------------------------------------------------------------------ the rebuild script
def _git(repo: Path, *args: str) -> str:
    import subprocess

    return subprocess.run(["git", "-C", str(repo), *args], check=True, capture_output=True,
                          text=True).stdout.strip()


def _source_repo(tmp: Path) -> tuple[Path, Path]:
    """A tiny git repository with two frames and a labels folder whose sources.json names it."""
    Image = pytest.importorskip("PIL.Image")  # writes the animated GIF (pillow: via matplotlib)
    repo = tmp / "src"
    (repo / "imgs").mkdir(parents=True)
    for k in (1, 2):
        cv2.imwrite(str(repo / "imgs" / f"{k}.png"), np.full((H, W, 3), 60 * k, np.uint8))
    gif = [Image.fromarray(np.full((H, 2 * W, 3), v, np.uint8)) for v in (40, 200)]
    gif[0].save(repo / "imgs" / "v.gif", save_all=True, append_images=gif[1:], duration=100)
    _git(repo, "init", "-q")
    _git(repo, "add", ".")
    _git(repo, "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "frames")
    commit = _git(repo, "rev-parse", "HEAD")
    labels = tmp / "labels"
    (labels / "tuning").mkdir(parents=True)
    (labels / "heldout").mkdir()
    frames = {}
    for k in (1, 2):
        name = f"s-{k}_0.png"
        frames[name] = {"file": f"{k}.png", "blob": _git(repo, "rev-parse", f"HEAD:imgs/{k}.png"),
                        "width": W, "height": H}
        shapes = [] if k == 2 else [{"label": "lumen", "shape_type": "polygon",
                                     "points": [[20, 20], [40, 20], [40, 40], [20, 40]]}]
        (labels / "tuning" / f"s-{k}_0.json").write_text(json.dumps({
            "shapes": shapes, "imagePath": name, "imageHeight": H, "imageWidth": W,
            "flags": {"no_lumen": not shapes}}))
    frames["s-v_001.png"] = {"file": "v.gif", "blob": _git(repo, "rev-parse", "HEAD:imgs/v.gif"),
                             "width": W, "height": H, "gif_frame": 1, "crop": [W, 0, W, H]}
    (labels / "tuning" / "s-v_001.json").write_text(json.dumps({
        "shapes": [], "imagePath": "s-v_001.png", "imageHeight": H, "imageWidth": W}))
    (labels / "sources.json").write_text(json.dumps({"sources": {"s": {
        "repository": "o/r", "commit": commit, "path": "imgs/", "split": "tuning",
        "licence": "test", "frames": frames}}}))
    return repo, labels


def test_real_frames_fetch_rebuilds_and_imports(tmp_path, capsys):
    from benchmarks import real_frames_fetch

    repo, labels = _source_repo(tmp_path)
    out = tmp_path / "out"
    rc = real_frames_fetch.main(["--git", f"s={repo / '.git'}", "--labels", str(labels),
                                 "--out", str(out), "--import"])
    assert rc == 0, capsys.readouterr().err
    assert sorted(p.name for p in (out / "images" / "tuning").iterdir()) == [
        "s-1_0.png", "s-2_0.png", "s-v_001.png"]
    g = cv2.imread(str(out / "images" / "tuning" / "s-v_001.png"))
    assert g.shape == (H, W, 3) and abs(int(g.mean()) - 200) <= 2  # frame 1 of the GIF, cropped
    ds = json.loads((out / "tuning" / "dataset.json").read_text())
    assert ds["cases"] == ["s-1", "s-2", "s-v"]
    from lumenseg.data.format import load_dataset, read_mask

    c1, c2 = (load_dataset(out / "tuning").case(c) for c in ("s-1", "s-2"))
    assert read_mask(c1.mask_path(c1.frames[0])).sum() > 300  # the square, as drawn
    assert read_mask(c2.mask_path(c2.frames[0])).sum() == 0  # labelled empty


@pytest.mark.parametrize("breakage", ["commit", "file", "blob", "nogit"])
def test_real_frames_fetch_refuses_a_wrong_source_exit_2_nothing_written(tmp_path, capsys,
                                                                        breakage):
    from benchmarks import real_frames_fetch

    repo, labels = _source_repo(tmp_path)
    doc = json.loads((labels / "sources.json").read_text())
    s = doc["sources"]["s"]
    if breakage == "commit":
        s["commit"] = "0" * 40
    elif breakage == "file":
        s["frames"]["s-2_0.png"]["file"] = "missing.png"
    elif breakage == "blob":
        s["frames"]["s-1_0.png"]["blob"] = "f" * 40
    (labels / "sources.json").write_text(json.dumps(doc))
    gitarg = [] if breakage == "nogit" else ["--git", f"s={repo / '.git'}"]
    out = tmp_path / "out"
    rc = real_frames_fetch.main([*gitarg, "--labels", str(labels), "--out", str(out), "--import"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and err.startswith("real_frames_fetch: error:")
    assert {"commit": "0000000", "file": "missing.png", "blob": "ffffff",
            "nogit": "no git directory"}[breakage] in err
    assert not out.exists() or not any(out.iterdir())


@pytest.mark.slow
def test_finetune_recipe_end_to_end_tiny(tmp_path):
    src = tmp_path / "src.pt"
    save_checkpoint(src, {"model": build_model("sf", [4, 8], "conv3d").state_dict(), "meta": {
        "kind": "sf", "image_size": [32, 32], "n_frames": 3, "filters": [4, 8]}})
    out = tmp_path / "r.json"
    rc = finetune_recipe.main(["--model", str(src), "--work", str(tmp_path / "w"), "--cases", "4",
                               "--frames", "4", "--width", "64", "--height", "48",
                               "--epochs", "2", "--freeze", "1", "--out", str(out)])
    assert rc == 0
    r = json.loads(out.read_text())
    assert set(r["results"]) == {"zero_shot", "darkest", *finetune_recipe.VARIANTS}
    assert r["data"]["user_frames"] == 8 and r["data"]["test_frames"] == 8
    assert r["settings"]["image_size"] == 32 and r["source"]["filters"] == [4, 8]
    over = r["results"]["init_from_freeze"]["train"]["overrides"]
    assert "train.freeze_encoder_epochs=1" in over and any("init_from" in o for o in over)
    assert not any("init_from" in o for o in r["results"]["scratch"]["train"]["overrides"])
    for v in r["results"].values():
        assert 0.0 <= v["summary"]["dsc_median"] <= 1.0
    cases = json.loads((tmp_path / "w" / "unseen" / "dataset.json").read_text())["cases"]
    meta = json.loads((tmp_path / "w" / "unseen" / cases[0] / "case.json").read_text())
    assert meta["hue"] == 150.0 and meta["camera"]["border"] == "octagon" and meta["realism"]


def test_decision_sweep_reads_only_the_tuning_split_and_picks_its_best(tmp_path, monkeypatch):
    from benchmarks import decision_sweep
    from tests.helpers.models import toy_onnx

    root = _real_root(tmp_path / "real")
    toy_onnx(3, H, W, channel="grey", threshold=0.3, dark=True, folder=tmp_path / "m")
    monkeypatch.setattr(decision_sweep, "THRESHOLDS", (0.5, 0.9))
    monkeypatch.setattr(decision_sweep, "MIN_MARGIN", (0.3,))
    monkeypatch.setattr(decision_sweep, "MIN_CONFIDENCE", (0.45, 0.65))
    out = tmp_path / "sweep.json"
    assert decision_sweep.main(["--model", str(tmp_path / "m"), "--real-root", str(root),
                                "--out", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert doc["split"] == "tuning" and doc["data"]["data"].endswith("tuning")
    assert len(doc["grid"]) == 2 * len(decision_sweep.MIN_CONFIDENCE)
    assert doc["best"]["objective"] == max(r["objective"] for r in doc["grid"])
    assert doc["best_threshold"]["min_confidence"] == 0.65 and doc["best_threshold"]["min_margin"] == 0.3
    assert decision_sweep.main(["--model", str(tmp_path), "--real-root", str(root),
                                "--out", str(tmp_path / "x.json")]) == 2
    assert not (tmp_path / "x.json").exists()
