"""Bad input on the command line (issue 28, part 4): one line naming the key, the value and what
is expected, exit 2, before anything is written (nothing appears in the current folder, where
runs_dir=runs points). In-process, as tests/test_commands.py: each case is one command's main()."""

from __future__ import annotations

import importlib
import importlib.util
import os
import sys
from pathlib import Path

import pytest
import tomllib

from deploy.plumbing.preflight import flags_first

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]


def run(name: str, argv: list[str], monkeypatch, capsys) -> tuple[int, str, str]:
    module, _, fn = SCRIPTS[name].partition(":")
    main = getattr(importlib.import_module(module), fn)
    monkeypatch.setattr(sys, "argv", [name, *argv])
    try:
        code = main()
    except SystemExit as e:
        code = e.code
    out = capsys.readouterr()
    return int(code or 0), out.out, out.err


CASES = [
    ("lumenseg-synth", ["cases=three"], "cases=three: expected an integer for cases (default 12)"),
    ("lumenseg-synth", ["seed=abc"], "seed=abc: expected an integer for seed (default 0)"),
    ("lumenseg-synth", ["cases=1"], "cases=1: expected at least 5 (test_cases=2 held out + 3 training"),
    ("lumenseg-synth", ["cases=4"], "cases=4: expected at least 5"),
    ("lumenseg-synth", ["cases=6", "test_cases=4"], "cases=6: expected at least 7"),
    ("lumenseg-synth", ["frames=2"], "frames=2: expected at least 3 per case (the MF model's 3-frame window)"),
    ("lumenseg-synth", ["montage=maybe"], "montage=maybe: expected true or false for montage"),
    ("lumenseg-cv", ["cv.lr=[abc]"], "cv.lr=[abc]: expected a list of numbers for cv.lr"),
    ("lumenseg-evaluate", ["data.split.n_folds=0"], "data.split.n_folds=0: expected an integer >= 2"),
    ("lumenseg-evaluate", ["data.split.test_fraction=1.5"], "data.split.test_fraction=1.5: expected a fraction"),
    ("lumenseg-servo", ["phantom_id=E", "detector=oracle"], "phantom_id=E: expected one of A, B, C, D"),
    ("lumenseg-servo", ["rig=hardware", "rig.tracker.type=optitrack", "model_path=reference"],
     "rig.tracker.type='optitrack': expected one of aurora"),
    ("lumenseg-export", ["run=runs/x", "runtimes=foo"], "runtimes=foo: ['foo'] unknown; expected auto"),
]
if Path("/proc").is_dir():
    CASES.append(("lumenseg-synth", ["runs_dir=/proc/x"],
                  "runs_dir=/proc/x: cannot create the run folder there"))
if importlib.util.find_spec("hydra_plugins.hydra_submitit_launcher") is None:
    CASES += [(c, ["hydra/launcher=slurm"], "hydra/launcher=slurm: its Hydra plugin is not installed "
               "(submitit_slurm): pip install hydra-submitit-launcher (or pip install -e '.[slurm]'")
              for c in ("lumenseg-synth", "lumenseg-cv")]


@pytest.mark.parametrize("name, argv, fragment", CASES, ids=[f"{c[0]} {' '.join(c[1])}" for c in CASES])
def test_bad_value_is_one_line_exit_2_and_writes_nothing(name, argv, fragment, tmp_path,
                                                          monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    code, out, err = run(name, argv, monkeypatch, capsys)
    lines = err.strip().splitlines()
    assert code == 2, err
    assert len(lines) == 1 and lines[0].startswith(f"{name}: error: ") and fragment in lines[0], err
    assert "Launching" not in out + err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("argv", [["name=x", "--cfg", "job", "cases=5"], ["--cfg", "job", "name=x"],
                                  ["name=x", "cases=5", "--cfg", "job"],
                                  ["name=x", "--cfg=job", "camera=default", "cases=5"]])
def test_cfg_job_anywhere(argv, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    code, out, err = run("lumenseg-synth", argv, monkeypatch, capsys)
    assert code == 0, err
    assert "name: x" in out.splitlines() and "usage:" not in out + err
    assert ("cases: 5" in out.splitlines()) == ("cases=5" in argv)
    assert list(tmp_path.iterdir()) == []


def test_evaluate_takes_threads_like_train(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    code, out, err = run("lumenseg-evaluate", ["threads=1", "--cfg", "job"], monkeypatch, capsys)
    assert code == 0, err
    assert "threads: 1" in out.splitlines()
    train = (ROOT / "configs/train.yaml").read_text()
    assert "\nthreads: null" in train  # the same key as train's


def test_help_gives_each_key_its_meaning(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    code, out, _ = run("lumenseg-synth", ["--help"], monkeypatch, capsys)
    assert code == 0
    lines = {ln.split(":")[0]: ln for ln in out.splitlines() if ":" in ln}
    assert lines["cases"].split("#")[1].strip() == "number of cases (camera trajectories)"
    assert "# names the run folder runs/<name>/" in lines["name"]
    assert "# px" in lines["camera.width"]
    code, out, _ = run("lumenseg-servo", ["rig=lab_example", "--help"], monkeypatch, capsys)
    lines = {ln.split(":")[0]: ln for ln in out.splitlines() if ":" in ln}
    assert "the motor controller's serial device" in lines["rig.motors.port"]
    keys = [k for k in lines if k.startswith("rig.")]
    assert keys and all("#" in lines[k] for k in keys)  # every key of the lab rig file explained
    assert list(tmp_path.iterdir()) == []


def test_flags_first_keeps_flag_values():
    assert flags_first(["p", "a=1", "--cfg", "job", "b=2", "-m", "--config-dir", "D", "c=-1"]) == \
        ["p", "--cfg", "job", "-m", "--config-dir", "D", "a=1", "b=2", "c=-1"]
    assert flags_first(["p", "--info", "searchpath", "x=1", "--info"]) == \
        ["p", "--info", "searchpath", "--info", "x=1"]


@pytest.fixture(autouse=True)
def _no_traceback_env(monkeypatch):
    monkeypatch.delenv("LUMENSEG_TRACEBACK", raising=False)
    yield
    os.environ.pop("HYDRA_FULL_ERROR", None)
