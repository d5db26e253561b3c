"""A run refused for bad input (exit 2) leaves nothing (issue 31): no Hydra log folder under
runs/<name>/.hydra, no run folder holding only its ``.lock``, no splits.json it made."""

from __future__ import annotations

import importlib
import sys
from pathlib import Path

import pytest
import tomllib

from deploy.plumbing.runlock import LOCK_NAME, run_lock

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]


def _main(name: str, argv: list[str], monkeypatch) -> int:
    module, _, fn = SCRIPTS[name].partition(":")
    monkeypatch.setattr(sys, "argv", [name, *argv])
    try:
        getattr(importlib.import_module(module), fn)()
    except SystemExit as e:
        return int(e.code or 0)
    return 0


def _files(root: Path) -> list[str]:
    return sorted(str(p.relative_to(root)) for p in root.rglob("*"))


@pytest.mark.parametrize("name,argv,fragment", [
    pytest.param("lumenseg-train", ["data.root=no_such_dataset"], "no_such_dataset",
                 marks=pytest.mark.slow),  # ~10 s: torch and the training stack
    pytest.param("lumenseg-export", ["run=runs/nope/sf/final", "out=runs/exported"], "nope",
                 marks=pytest.mark.slow),
    ("lumenseg-servo", ["task=report", "runs=no_such_folder"], "no_such_folder"),
])
def test_a_refused_run_leaves_no_folder(tmp_path, monkeypatch, capsys, name, argv, fragment):
    monkeypatch.chdir(tmp_path)
    code = _main(name, [f"runs_dir={tmp_path / 'runs'}", *argv], monkeypatch)
    err = capsys.readouterr().err
    assert code == 2 and fragment in err, err
    assert _files(tmp_path) == [], "left behind by a refused run"


def test_run_lock_removes_the_folder_it_made_when_the_block_fails(tmp_path):
    with pytest.raises(ValueError), run_lock(tmp_path / "a" / "b" / "run"):
        assert (tmp_path / "a" / "b" / "run" / LOCK_NAME).is_file()
        raise ValueError("bad input")
    assert _files(tmp_path) == []
    # a folder that existed keeps its (emptied) lock; one with other files is never removed
    (tmp_path / "old").mkdir()
    with pytest.raises(ValueError), run_lock(tmp_path / "old"):
        raise ValueError("bad input")
    with pytest.raises(ValueError), run_lock(tmp_path / "new"):
        (tmp_path / "new" / "metrics.csv").write_text("epoch\n")
        raise ValueError("after writing")
    assert _files(tmp_path) == ["new", "new/.lock", "new/metrics.csv", "old", "old/.lock"]
    with run_lock(tmp_path / "ok"):
        pass
    assert (tmp_path / "ok" / LOCK_NAME).is_file()  # a run that succeeded keeps its lock file
