"""lumenseg-collect: closed-loop views become dataset cases; the rounds run and skip what is done
(tiny camera, tiny model, a few simulated seconds)."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from omegaconf import OmegaConf

from deploy.detector import Detection
from deploy.plumbing.config import REPO_ROOT
from lumenseg.collection.collect import PerturbedDetector, check_collect, collect
from lumenseg.collection.rounds import merge_datasets, run_rounds
from lumenseg.data.check import check_dataset
from lumenseg.data.format import load_dataset, read_mask
from lumenseg.data.synth import synthesize
from tests.helpers.config import compose
from tests.helpers.models import toy_onnx

CAM = ["rig.camera.width=64", "rig.camera.height=48"]
TINY_TRAIN = ["data.image_size=32", "data.workers=0", "model.filters=[4,8]",
              "train.max_epochs=1", "train.batch_size=4", "train.progress=false", "threads=1",
              "evaluate.n_overlays=1", "evaluate.device=cpu", "device=cpu"]


def _compose(name, overrides):
    return compose(name, *overrides)


def _collect_cfg(tmp, *extra):
    return _compose("collect", [f"out={tmp / 'loop'}", f"runs_dir={tmp / 'runs'}",
                                "collect.trials=2", "collect.max_time_s=3", *CAM, *extra])


@pytest.mark.slow
def test_collect_writes_consecutive_views_with_ground_truth(tmp_path):
    s = collect(_collect_cfg(tmp_path))
    rep = check_dataset(tmp_path / "loop")
    assert rep.ok, rep.problems
    ds = load_dataset(tmp_path / "loop")
    assert [c.case_id for c in ds.cases] == s["cases"] == ["loop_000", "loop_001"]
    assert ds.meta["test_cases"] == []
    for c in ds.cases:
        assert c.meta["source"] == "closed_loop" and c.meta["fps"] == 10.0
        assert c.frames == list(range(len(c.frames))) and len(c.frames) >= 25  # 3 s at 10 Hz
        assert read_mask(c.mask_path(0)).shape == (48, 64)
    assert [r["path"] for r in s["trials"]] == ["A", "B"]
    assert 0.0 <= s["summary"]["empty_fraction"] <= 1.0
    again = collect(_collect_cfg(tmp_path))  # done: skipped, nothing rewritten
    assert again["cases"] == s["cases"]
    c = collect(_collect_cfg(tmp_path, f"out={tmp_path / 'clips'}", "collect.trials=1",
                             "collect.clip_frames=5", "collect.clip_every=10"))
    ds = load_dataset(tmp_path / "clips")
    assert c["cases"][:2] == ["loop_000_00", "loop_000_01"] and len(ds.cases) >= 2
    assert all(len(x.frames) == 5 for x in ds.cases) and ds.cases[1].meta["first_step"] == 10


@pytest.mark.slow
def test_wall_clips_add_views_without_a_lumen(tmp_path):
    s = collect(_collect_cfg(tmp_path, "collect.trials=1", "collect.max_time_s=0.5",
                             "collect.wall_clips=6", "collect.wall_frames=4"))
    ds = load_dataset(tmp_path / "loop")
    walls = [c for c in ds.cases if c.meta["source"] == "wall_clip"]
    assert len(walls) == 6 and all(len(c.frames) == 4 for c in walls)
    empty = sum(not read_mask(c.mask_path(f)).any() for c in walls for f in c.frames)
    assert empty > 0 and s["empty_fraction_written"] > 0  # the wall seen close up: empty masks
    first = [read_mask(c.mask_path(0)).any() for c in walls]
    assert all(first)  # each clip starts looking along the tube, at the lumen


@pytest.mark.slow
def test_centering_trials_add_views_of_the_lumen_near_the_image_edge(tmp_path):
    s = collect(_collect_cfg(tmp_path, "collect.trials=1", "collect.max_time_s=0.5",
                             "collect.centering_trials=2", "collect.centering_time_s=2"))
    ds = load_dataset(tmp_path / "loop")
    cen = [c for c in ds.cases if c.meta.get("mode") == "centering"]
    assert [c.case_id for c in cen] == ["loop_cen_000", "loop_cen_001"]
    assert [r["seed"] for r in s["centering_trials"]] == [5000, 5001]  # apart from the experiments'
    for c in cen:
        assert c.meta["path"] == "A" and len(c.frames) >= 15  # 2 s at 10 Hz
        m = read_mask(c.mask_path(0)).astype(bool)
        assert m.any()  # the lumen is in view at the start, far from the image centre
        ys, xs = np.nonzero(m)
        d = np.hypot(xs.mean() - (m.shape[1] - 1) / 2, ys.mean() - (m.shape[0] - 1) / 2)
        assert d >= 0.5 * 320 * m.shape[1] / 640


def test_perturbations_change_what_the_controller_sees_not_the_labels():
    class Rig:
        frame_wh = (640, 480)

        def ground_truth_mask(self):
            return np.ones((4, 4), np.uint8)

    class Inner:
        def update(self, frame):
            return Detection(True, (10.0, 20.0), (10.0, 20.0), None, 0.1, 0.0)

    rng = np.random.default_rng(0)
    d = PerturbedDetector(Inner(), Rig(), rng, 0.1, excursion_prob=1.0, excursion_s=0.25,
                          excursion_px=100.0)
    dets = [d.update(np.zeros((4, 4, 3), np.uint8)) for _ in range(6)]
    off = [np.hypot(x.center[0] - 10, x.center[1] - 20) for x in dets]
    assert off[0] == pytest.approx(100.0) and d.excursions >= 2 and len(d.frames) == 6
    assert all(m.all() for m in d.masks)
    drop = PerturbedDetector(Inner(), Rig(), rng, 0.1, dropout=1.0)
    x = drop.update(np.zeros((4, 4, 3), np.uint8))
    assert not x.found and x.reason == "dropout" and drop.dropouts == 1


def test_bad_collect_config_is_a_clear_error(tmp_path):
    from omegaconf import OmegaConf

    def plain(*ov):
        return OmegaConf.to_container(_compose("collect", list(ov)), resolve=True)

    # collect.perturb's unknown keys: tests/test_unknown_keys.py
    with pytest.raises(ValueError, match="detector=onnx needs model"):
        check_collect(plain("detector=onnx"))
    r = subprocess.run([sys.executable, "-m", "lumenseg.collection.task", "collect.paths=[E]",
                        f"runs_dir={tmp_path}"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "unknown path 'E'" in r.stderr


@pytest.mark.slow
def test_merge_hard_links_and_keeps_test_cases(tmp_path):
    synthesize(_compose("synth", [f"out={tmp_path / 'a'}", "cases=2", "frames=3", "test_cases=1",
                                  "camera.width=32", "camera.height=32"]))
    collect(_collect_cfg(tmp_path, "collect.trials=1", "collect.max_time_s=1"))
    out = merge_datasets([tmp_path / "a", tmp_path / "loop"], tmp_path / "m", "m")
    ds = load_dataset(out)
    assert [c.case_id for c in ds.cases] == ["synth_000", "synth_001", "loop_000"]
    assert ds.meta["test_cases"] == ["synth_001"]
    with pytest.raises(ValueError, match="more than one source"):
        merge_datasets([tmp_path / "a", tmp_path / "a"], tmp_path / "m2", "m2")


def _fake_export(run, out, cfg=None):
    """A stand-in for lumenseg-export (its torch.onnx export takes ~25 s; it has its own tests):
    a graph whose lumen is where the newest frame is dark (R < 0.3), same manifest format."""
    return {"manifest": toy_onnx(3, 32, 32, channel="red", threshold=0.3, k=-30.0, folder=out,
                                 model_kind="ensemble", source_run=str(run))}


@pytest.mark.slow
def test_rounds_train_export_collect_merge_and_skip(tmp_path, monkeypatch):
    import lumenseg.export.export as ex

    monkeypatch.setattr(ex, "export_model", _fake_export)
    base = tmp_path / "base"
    synthesize(_compose("synth", [f"out={base}", "cases=4", "frames=5", "test_cases=1",
                                  "camera.width=64", "camera.height=48"]))
    ov = [f"runs_dir={tmp_path / 'runs'}", "name=dag", f"rounds.base_data={base}", "rounds.n=2",
          "collect.trials=1", "collect.eval_trials=1", "collect.max_time_s=2", "collect.paths=[A]",
          *CAM]
    cfg = _compose("collect", ["task=rounds", *ov])
    OmegaConf.update(cfg, "rounds.train_overrides",
                     [*TINY_TRAIN, "ablate.average=false", "evaluate.save_predictions=false",
                      "ablate.parallel=1"])  # toy jobs: spawning would cost more than it saves
    res = run_rounds(cfg, compose=_compose)
    rd = tmp_path / "runs" / "dag" / "rounds"
    rounds = json.loads((rd / "rounds.json").read_text())["rounds"]
    assert [r["round"] for r in rounds] == [0, 1] and res["rounds"][1]["round"] == 1
    assert set(rounds[0]["heldout_median_dsc"]) == {"sf", "mf", "ensemble"}
    assert rounds[1]["dataset"]["frames"] > rounds[0]["dataset"]["frames"]  # + collected views
    assert rounds[0]["collected"]["cases"] == 1 and "collected" not in rounds[1]
    assert (rd / "round_1" / "export" / "ensemble" / "manifest.json").is_file()
    assert rounds[1]["closed_loop"]["trials"] == 1
    ds1 = load_dataset(rd / "data_1")
    assert ds1.meta["test_cases"] == load_dataset(base).meta["test_cases"]
    assert any(c.meta.get("source") == "closed_loop" for c in ds1.cases)
    mt = {p: p.stat().st_mtime_ns for p in rd.rglob("checkpoint_final.pt")}
    run_rounds(cfg, compose=_compose)  # resumed: nothing retrained
    assert {p: p.stat().st_mtime_ns for p in rd.rglob("checkpoint_final.pt")} == mt
    assert Path(rounds[1]["model"]).is_dir()
    # the last round published as a model folder with its card (as models/reference/ is made)
    import torch

    from lumenseg.export.model_card import publish
    from lumenseg.models import build_model

    out = publish(rd, tmp_path / "models" / "reference", recipe=["lumenseg-collect task=rounds"])
    with pytest.raises(ValueError, match="source_run"):  # another round's export is refused
        publish(rd, tmp_path / "other", export=rounds[0]["model"])
    assert {p.name for p in out.iterdir()} >= {"model.onnx", "manifest.json", "weights.pt",
                                               "weights.json", "MODEL_CARD.md"}
    w = json.loads((out / "weights.json").read_text())
    net = build_model(**w["build"])
    net.load_state_dict(torch.load(out / "weights.pt", weights_only=True))
    ref = torch.load(rd / f"round_{rounds[-1]['round']}" / "ensemble" / "final" /
                     "checkpoint_final.pt", map_location="cpu", weights_only=True)["model"]
    for k, v in net.state_dict().items():  # fp16 on disk, fp32 again in the model
        assert v.dtype == ref[k].dtype, k
        assert torch.allclose(v.float(), ref[k].float(), rtol=1e-3, atol=1e-4), k
    card = (out / "MODEL_CARD.md").read_text()
    assert "lumenseg-collect task=rounds" in card and "| ensemble |" in card
    assert "trained with L_DSC (the paper's loss)" in card  # the rounds' loss, from config.yaml
    assert f"| {rounds[1]['closed_loop']['trials']} |" in card


def test_model_card_renders_missing_numbers_as_na():
    from lumenseg.export.model_card import render_model_card

    card = render_model_card({"name": "x", "heldout": {"ensemble": 0.91}})
    assert "| ensemble | 0.910 |" in card and "n/a" in card and "Known failure modes" in card
    assert "trained with n/a" in card  # no loss given: not claimed to be the paper's
    card = render_model_card({"name": "x", "runtimes": {"shipped": ["onnxruntime/fp32"],
                                                        "refused": ["openvino/int8"]}})
    assert "failed the export's parity rule: openvino/int8" in card
    assert "checked but not shipped" not in card
    card = render_model_card({"name": "x", "loss": "bce_dice"})
    assert "BCE + Dice (ours; the paper trains with L_DSC)" in card and "the BCE + Dice loss" in card


def test_model_card_names_repository_paths_relative():
    from lumenseg.export.model_card import _rel

    assert _rel(REPO_ROOT / "runs" / "reference" / "rounds" / "data_0") == "runs/reference/rounds/data_0"
    assert _rel("/elsewhere/data") == "/elsewhere/data"


def test_model_card_ships_model_onnx_and_the_nncf_int8_only(tmp_path):
    """The published manifest names only files that ship: checks of left-out folders are
    dropped (the detector would otherwise look for a file that is not there)."""
    from lumenseg.export.model_card import _copy_runtimes

    exp, out = tmp_path / "exp", tmp_path / "out"
    for sub in ("int8", "int8_nncf"):
        (exp / sub).mkdir(parents=True)
        (exp / sub / "model.onnx").write_bytes(sub.encode())
        (exp / sub / "manifest.json").write_text("{}")
    (out / "int8").mkdir(parents=True)  # a previous version's folder
    checks = {"onnxruntime/fp32": {"model": "model.onnx", "passed": True},
              "openvino/bf16": {"model": "model.onnx", "passed": False},
              "onnxruntime/int8": {"model": "int8/model.onnx", "passed": True},
              "openvino/int8": {"model": "int8_nncf/model.onnx", "passed": True}}
    (exp / "manifest.json").write_text(json.dumps({"sha256": "x", "checks": checks}))
    shipped, dropped = _copy_runtimes(exp, out, ("int8_nncf",))
    assert shipped == ["onnxruntime/fp32", "openvino/int8"] and dropped == ["onnxruntime/int8"]
    m = json.loads((out / "manifest.json").read_text())
    assert set(m["checks"]) == {"onnxruntime/fp32", "openvino/bf16", "openvino/int8"}
    assert (out / "int8_nncf" / "model.onnx").read_bytes() == b"int8_nncf"
    assert not (out / "int8").exists()


def test_model_card_removes_a_previous_int8_folder_whose_checks_were_refused(tmp_path):
    """An export whose INT8 checks failed (not in its manifest) leaves no stale int8_nncf/ of
    the previous version in the published folder."""
    from lumenseg.export.model_card import _copy_runtimes

    exp, out = tmp_path / "exp", tmp_path / "out"
    (exp / "int8_nncf").mkdir(parents=True)  # written by the export, but refused
    (exp / "int8_nncf" / "model.onnx").write_bytes(b"new")
    (out / "int8_nncf").mkdir(parents=True)  # the previous version's INT8 file
    (out / "int8_nncf" / "model.onnx").write_bytes(b"old")
    checks = {"onnxruntime/fp32": {"model": "model.onnx", "passed": True}}
    (exp / "manifest.json").write_text(json.dumps({"sha256": "x", "checks": checks}))
    shipped, dropped = _copy_runtimes(exp, out, ("int8_nncf",))
    assert shipped == ["onnxruntime/fp32"] and dropped == []
    assert not (out / "int8_nncf").exists()
    # a refused check naming the shipped folder: neither the check nor its file ships
    checks["openvino/int8"] = {"model": "int8_nncf/model.onnx", "passed": False}
    (exp / "manifest.json").write_text(json.dumps({"sha256": "x", "checks": checks}))
    shipped, dropped = _copy_runtimes(exp, out, ("int8_nncf",))
    assert shipped == ["onnxruntime/fp32"] and dropped == ["openvino/int8"]
    assert not (out / "int8_nncf").exists()
    assert set(json.loads((out / "manifest.json").read_text())["checks"]) == {"onnxruntime/fp32"}


def test_card_separates_the_acceptance_from_the_rounds_check():
    """The card's closed-loop numbers say what they are: the acceptance table from its JSON, and
    the rounds' own short check under its own heading (a goal rate of 0 there is not the release's)."""
    from lumenseg.export.model_card import render_model_card

    acc = {"when": "2026-12-21 16:36 UTC", "detector": "reference", "all_pass": True,
           "criteria": [{"criterion": "navigation B: all reach the goal", "result": "pass",
                         "goal": 15, "trials": 15}]}
    card = render_model_card({"name": "x", "acceptance": acc,
                              "closed_loop": {"trials": 4, "success_rate": 0.0, "max_time_s": 40.0}})
    assert "| navigation B: all reach the goal | pass | goal 15, trials 15 |" in card
    assert card.index("## Acceptance") < card.index("## Closed-loop check during training")
    assert "(40 s)" in card and "| 4 | 0.00 |" in card
    assert "## Acceptance" not in render_model_card({"name": "x"})


def test_merge_command_joins_prefixed_datasets_and_refuses_bad_sources(tmp_path, capsys):
    from lumenseg.collection.rounds import main as rounds_main

    for name, prefix in (("a", "synth"), ("b", "look")):
        synthesize(_compose("synth", [f"out={tmp_path / name}", "cases=3", "frames=3",
                                      "test_cases=1", f"prefix={prefix}", "camera.width=32",
                                      "camera.height=32"]))
    assert rounds_main(["merge", str(tmp_path / "m"), str(tmp_path / "a"), str(tmp_path / "b")]) == 0
    ds = load_dataset(tmp_path / "m")
    assert [c.case_id for c in ds.cases] == ["synth_000", "synth_001", "synth_002",
                                             "look_000", "look_001", "look_002"]
    assert ds.meta["test_cases"] == ["synth_002"]
    assert rounds_main(["merge", str(tmp_path / "x"), str(tmp_path / "a"), str(tmp_path / "no")]) == 2
    assert "no/dataset.json" in capsys.readouterr().err and not (tmp_path / "x").exists()
