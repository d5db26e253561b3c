"""A tiny end-to-end ablation (1 grid point, 1 epoch, 32 px, filters [4, 8]), re-run skipping, CV CLI."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from deploy.plumbing.config import CONFIG_DIR
from deploy.plumbing.fileio import write_json_atomic
from lumenseg.evaluation.ablate import run_ablation
from lumenseg.evaluation.cv import CVError
from tests.helpers.config import compose
from tests.helpers.data import make_toy_dataset

BIN = Path(sys.executable).parent


def _overrides(tmp: Path, name: str = "t") -> list[str]:
    return [f"runs_dir={tmp / 'runs'}", f"name={name}", f"data.root={tmp / 'data'}",
            "data.image_size=32", "data.workers=0", "model.filters=[4,8]", "train.max_epochs=1",
            "train.progress=false", "cv.lr=[0.001]", "cv.batch_size=[4]", "evaluate.n_overlays=2",
            "evaluate.device=cpu", "device=cpu"]


def _ablate(tmp: Path, *extra: str, name: str = "t") -> Path:
    ov = _overrides(tmp, name) + list(extra)
    return run_ablation(compose("ablate", *ov), lambda more: compose("ablate", *ov, *more))


@pytest.fixture(scope="module")
def done(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("abl")
    make_toy_dataset(tmp / "data", n_cases=5, n_frames=5, size=(40, 48),
                     test_cases=["case03", "case04"])
    report = _ablate(tmp)
    return tmp, report


def _checkpoints(run: Path) -> dict:
    return {str(p): p.stat().st_mtime_ns for p in sorted(run.rglob("checkpoint_*.pt"))}


@pytest.mark.slow
def test_end_to_end_writes_every_output(done):
    tmp, report = done
    run = tmp / "runs" / "t"
    assert report == run / "evaluation" / "report.md" and report.is_file()
    assert (run / "splits.json").is_file()
    for kind in ("sf", "mf"):
        for k in range(3):
            d = run / "cv" / kind / "lr0.001_bs4" / f"fold_{k}"
            assert (d / "checkpoint_final.pt").is_file() and (d / "cv_result.json").is_file()
        assert (run / kind / "final" / "checkpoint_final.pt").is_file()
    assert (run / "ensemble" / "final" / "checkpoint_final.pt").is_file()
    assert (run / "average" / "final" / "checkpoint_final.pt").is_file()
    cv = json.loads((run / "cv" / "summary.json").read_text())
    for kind in ("sf", "mf"):
        g = cv["models"][kind]["grid"][0]
        assert g["complete"] and g["n"] == 3
        assert cv["models"][kind]["chosen"] == {k: g[k] for k in ("lr", "batch_size", "mean", "std")}
        folds = [json.loads((run / "cv" / kind / "lr0.001_bs4" / f"fold_{k}" / "cv_result.json")
                            .read_text())["final_val_dsc"] for k in range(3)]
        assert g["mean"] == pytest.approx(sum(folds) / 3)
    assert "✓" in (run / "cv" / "table.md").read_text()
    ev = run / "evaluation"
    for f in ("summary.json", "dsc_boxplot.png", "overlays.png"):
        assert (ev / f).is_file()
    s = json.loads((ev / "summary.json").read_text())
    assert s["n_frames"] == 10 and set(s["rows"]) == {"sf", "mf", "ensemble", "average"}
    assert len(list((ev / "predictions").rglob("*.png"))) == 40
    assert len(s["tests"]["wilcoxon"]) == 6  # every pair of the four models
    assert s["hyperparameters"]["cv"]["sf"]["lr"] == 0.001
    text = report.read_text()
    assert "Chosen by case-grouped cross-validation" in text
    assert "assembled from the SF and MF runs" in text  # the average
    assert "joint fine-tuning of the SF and MF runs" in text  # the paper's ensemble
    assert json.loads((run / "ablate.json").read_text())["skipped"]["cv_jobs"] == 0


@pytest.mark.slow
def test_rerun_skips_finished_jobs(done):
    tmp, report = done
    run = tmp / "runs" / "t"
    before = _checkpoints(run)
    summary_mtime = (run / "evaluation" / "summary.json").stat().st_mtime_ns
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    p = subprocess.run([str(BIN / "lumenseg-ablate"), *_overrides(tmp)], capture_output=True,
                       text=True, env=env, timeout=240)
    assert p.returncode == 0, p.stderr[-2000:]
    lines = p.stdout.strip().splitlines()
    assert lines[-1] == f"lumenseg-ablate: done. Report: {report}"
    assert p.stdout.count("(already done)") == 6
    assert "evaluation already done" in p.stdout
    assert _checkpoints(run) == before
    timing = json.loads((run / "ablate.json").read_text())
    assert timing["skipped"] == {"cv_jobs": 6, "final_sf": True, "final_mf": True,
                                 "ensemble": True, "average": True, "evaluate": True}
    assert (run / "evaluation" / "summary.json").stat().st_mtime_ns == summary_mtime


@pytest.mark.slow
def test_cv_cli_multirun_and_skip(done, tmp_path):
    tmp, _ = done
    src = tmp / "runs" / "t"
    shutil.copytree(src, tmp_path / "runs" / "t", ignore=lambda d, names: [
        n for n in names if Path(d) == src and n in ("evaluation", "sf", "mf", "ensemble", "average")])
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    ov = [o.replace(str(tmp / "runs"), str(tmp_path / "runs")) for o in _overrides(tmp)
          if not o.startswith("evaluate.")]
    ov += ["cv.models=[sf]", "cv.folds=[1]", "cv.lr=[0.001,0.002]"]
    p = subprocess.run([str(BIN / "lumenseg-cv"), *ov], capture_output=True, text=True, env=env,
                       timeout=240)
    assert p.returncode == 0, p.stderr[-2000:]
    assert "[cv] sf lr0.001_bs4 fold 1: final val DSC" in p.stdout
    assert p.stdout.count("(already done)") == 1  # lr 0.001 was done by the ablation
    d = tmp_path / "runs" / "t" / "cv"
    assert (d / "sf" / "lr0.002_bs4" / "fold_1" / "checkpoint_final.pt").is_file()
    cv = json.loads((d / "summary.json").read_text())
    assert cv["folds"] == [1] and [g["lr"] for g in cv["models"]["sf"]["grid"]] == [0.001, 0.002]
    assert all(g["complete"] for g in cv["models"]["sf"]["grid"])
    assert cv["models"]["sf"]["chosen"]["lr"] in (0.001, 0.002)


def test_bad_input_before_any_work(tmp_path):
    make_toy_dataset(tmp_path / "data", n_cases=4, n_frames=3, size=(32, 32),
                     test_cases=["case03"])
    with pytest.raises(CVError, match="cv.models"):
        _ablate(tmp_path, "cv.models=[sf,ensemble]")
    with pytest.raises(CVError, match="cv.folds: \\[5\\] do not exist"):
        _ablate(tmp_path, "cv.folds=[0,5]")
    splits = json.loads((tmp_path / "runs" / "t" / "splits.json").read_text())
    splits["final"]["train"].append(["case03", 0])
    write_json_atomic(tmp_path / "runs" / "t" / "splits.json", splits)
    with pytest.raises(ValueError, match="final train contains test cases \\['case03'\\]"):
        _ablate(tmp_path)
    assert not (tmp_path / "runs" / "t" / "cv").exists()
    assert not (tmp_path / "runs" / "t" / "sf").exists()


def test_configs_compose_and_slurm_launcher_is_valid_yaml():
    import yaml

    for name in ("cv", "ablate", "evaluate"):
        for preset in ([], ["experiment=paper"]):
            cfg = compose(name, *preset)
            assert cfg.data.image_size == (256 if preset else 128)
    cfg = compose("cv", "experiment=paper", return_hydra_config=True)
    assert cfg.hydra.sweeper.params["fold"] == "0,1,2"  # resolved from cv.folds
    assert compose("cv", "experiment=paper").cv.lr == [1e-3, 1e-4, 1e-5]
    slurm = yaml.safe_load((CONFIG_DIR / "hydra" / "launcher" / "slurm.yaml").read_text())
    assert slurm["defaults"] == ["submitit_slurm"] and slurm["max_num_timeout"] >= 1


@pytest.mark.slow
def test_cv_cli_bad_input_stops_before_launching(tmp_path):
    make_toy_dataset(tmp_path / "data", n_cases=4, n_frames=3, size=(32, 32),
                     test_cases=["case03"])
    ov = [o for o in _overrides(tmp_path) if not o.startswith("evaluate.")] + ["cv.folds=[0,7]"]
    p = subprocess.run([str(BIN / "lumenseg-cv"), *ov], capture_output=True, text=True,
                       env={**os.environ, "OMP_NUM_THREADS": "1"}, timeout=240)
    assert p.returncode == 2
    assert "cv.folds: [7] do not exist" in p.stderr and "Launching" not in p.stdout + p.stderr
    assert not (tmp_path / "runs" / "t" / "cv").exists()


@pytest.mark.slow
def test_parallel_jobs_match_one_after_another(tmp_path):
    """ablate.parallel=2 (spawned processes, one torch thread each) gives the same CV results and
    final checkpoints as ablate.parallel=1: the setting changes the wall time, not the numbers."""
    make_toy_dataset(tmp_path / "data", n_cases=5, n_frames=5, size=(40, 48),
                     test_cases=["case03", "case04"])
    out = {}
    for n in (1, 2):
        _ablate(tmp_path, "threads=1", f"ablate.parallel={n}", "ablate.average=false", "cv.folds=[0]",
                name=f"p{n}")
        run = tmp_path / "runs" / f"p{n}"
        cv = json.loads((run / "cv" / "summary.json").read_text())
        import torch

        sd = torch.load(run / "mf" / "final" / "checkpoint_final.pt", weights_only=True)["model"]
        out[n] = (json.dumps(cv["points"], sort_keys=True) if "points" in cv else json.dumps(cv),
                  {k: v.clone() for k, v in sd.items()})
    assert out[1][0].replace("p1", "p2") == out[2][0]
    assert out[1][1].keys() == out[2][1].keys()
    for k, v in out[1][1].items():
        assert torch.equal(v, out[2][1][k]), k


def test_parallel_setting_is_checked(tmp_path):
    from lumenseg.evaluation.parallel import parallel_workers

    cfg = compose("ablate", f"runs_dir={tmp_path}", "threads=1", "device=cpu")
    assert parallel_workers(cfg) >= 1
    for bad in ("0", "two", "true"):
        c = compose("ablate", f"runs_dir={tmp_path}", f"ablate.parallel={bad}")
        with pytest.raises(ValueError, match="ablate.parallel"):
            parallel_workers(c)
    assert parallel_workers(compose("ablate", f"runs_dir={tmp_path}", "ablate.parallel=3")) == 3
    assert parallel_workers(compose("ablate", f"runs_dir={tmp_path}", "device=cpu")) == 1  # no threads
