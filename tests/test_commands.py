"""One command shape (deploy/plumbing/commands.py): every console script of pyproject.toml, run as its
entry point from another directory, answers a bad key with exit code 2 and one line naming the
key, and answers --help with exit code 0 and its keys; nothing is written to the current folder."""

from __future__ import annotations

import importlib
import sys
from pathlib import Path

import pytest
import tomllib

from deploy.plumbing.commands import classify
from servo.experiments.bench import CalibrationFailed
from servo.experiments.registration import RegistrationRefused
from servo.rigs.base import RigFault
from servo.tasks import StoppedBySignal

pytestmark = pytest.mark.cli  # every console script's main, in-process (`make test-fast` skips them)

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]

# command -> (argv with one unknown key, what --help must list); lumenseg-data is argparse
CASES = {name: (["no_such_key=1"], "runs_dir:") for name in SCRIPTS}
CASES["lumenseg-data"] = (["check", "data/x", "--no_such_key=1"], "check")


def _run(name: str, argv: list[str], monkeypatch, capsys) -> tuple[int, str, str]:
    module, _, fn = SCRIPTS[name].partition(":")
    main = getattr(importlib.import_module(module), fn)
    monkeypatch.setattr(sys, "argv", [name, *argv])
    try:
        code = main(argv) if name == "lumenseg-data" else main()
    except SystemExit as e:
        code = e.code
    out = capsys.readouterr()
    return int(code or 0), out.out, out.err


def test_every_command_is_a_cli_main():
    assert len(SCRIPTS) >= 10
    for name, entry in SCRIPTS.items():
        module, _, fn = entry.partition(":")
        assert module.endswith(".cli") and fn.endswith("main"), (name, entry)


@pytest.mark.parametrize("name", sorted(SCRIPTS))
def test_bad_key_is_exit_2_and_one_line(name, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    code, _, err = _run(name, CASES[name][0], monkeypatch, capsys)
    lines = err.strip().splitlines()
    assert code == 2, err
    assert len(lines) == 1 and lines[0].startswith(f"{name}") and "no_such_key" in lines[0], err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("name", sorted(SCRIPTS))
def test_help_lists_the_keys(name, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    code, out, err = _run(name, ["--help"], monkeypatch, capsys)
    assert code == 0, err
    assert CASES[name][1] in out
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("name, argv, fragment", [
    ("lumenseg-servo", ["model=runs/x"], "model_path="),
    ("lumenseg-collect", ["phantom=B"], "phantom_id="),
    ("lumenseg-servo", ["controller=nope"], "controller=nope: no such option"),
    ("lumenseg-train", ["task"], "'task'"),
])
def test_config_errors_name_what_is_wrong(name, argv, fragment, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    code, _, err = _run(name, argv, monkeypatch, capsys)
    assert code == 2 and fragment in err and len(err.strip().splitlines()) == 1, err


def test_hydra_commands_name_their_logs(tmp_path, monkeypatch, capsys):
    """hydra.job.name is the command: `--cfg hydra` of lumenseg-evaluate shows it."""
    monkeypatch.chdir(tmp_path)
    code, out, err = _run("lumenseg-evaluate", ["--cfg", "hydra"], monkeypatch, capsys)
    assert code == 0, err
    assert "name: lumenseg-evaluate" in out


def test_exit_codes_of_exceptions():
    assert classify(RigFault("no camera"))[0] == 2
    assert classify(RegistrationRefused("rms 3 mm"))[0] == 1
    assert classify(CalibrationFailed("no lumen")) == (3, "no lumen")
    assert classify(StoppedBySignal("x"))[0] == 3
    assert classify(KeyError("k"))[0] == 1
