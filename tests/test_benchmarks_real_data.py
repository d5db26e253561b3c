"""benchmarks/real_frames.py and benchmarks/finetune_recipe.py on tiny inputs."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from deploy.fov import circle_fov
from lumenseg.data.format import write_case, write_dataset_json
from lumenseg.models import build_model
from lumenseg.training.checkpoint import save_checkpoint

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

import finetune_recipe  # noqa: E402
import real_frames  # noqa: E402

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


def test_real_frames_darkest_and_a_torch_model_one_command(tmp_path, capsys):
    data = _dataset(tmp_path / "real")
    torch.manual_seed(0)
    net = build_model("sf", [4, 8], "conv3d")
    pub = tmp_path / "pub"  # a published folder: plain state dict + weights.json
    pub.mkdir()
    torch.save(net.state_dict(), pub / "weights.pt")
    (pub / "weights.json").write_text(json.dumps({
        "build": {"kind": "sf", "filters": [4, 8], "mf_stem": "conv3d", "n_frames": 3},
        "meta": {"image_size": [32, 32], "threshold": 0.5}}))
    out = tmp_path / "o.json"
    rc = real_frames.main(["--real", str(data), "--synth", str(data), "--model", f"pub={pub}",
                           "--out", str(out)])
    assert rc == 0, capsys.readouterr().err
    res = json.loads(out.read_text())
    assert set(res["sets"]) == {"real", "synthetic_heldout"}
    dk = res["sets"]["real"]["summary"]["darkest"]
    assert dk["n_frames"] == 6 and dk["frames_with_centre_error"] == 6
    assert dk["center_error_px_median"] < 2.0 and dk["dsc_median"] > 0.7
    assert dk["border_marked_fraction_max"] == 0.0
    assert res["sets"]["real"]["summary"]["pub"]["border_marked_fraction_max"] == 0.0
    assert res["models"]["pub"]["runtime"].startswith("torch")


def test_real_frames_bad_input_is_exit_2(tmp_path, capsys):
    data = _dataset(tmp_path / "d", test=False)
    assert real_frames.main(["--model", str(tmp_path / "nope"), "--no-synth", "--real",
                             str(data)]) == 2
    assert "no such file" in capsys.readouterr().err
    assert real_frames.main(["--detector", "darkest", "--frames", str(tmp_path / "none"),
                             "--no-synth", "--out", str(tmp_path / "x.json")]) == 2
    assert "sarah-antillia" in capsys.readouterr().err  # says where the frames come from
    assert real_frames.main(["--detector", "darkest", "--no-real", "--synth", str(data),
                             "--out", str(tmp_path / "x.json")]) == 2
    assert "test_cases" in capsys.readouterr().err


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
