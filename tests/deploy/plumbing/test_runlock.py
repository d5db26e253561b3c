"""deploy.plumbing.runlock: one writer per run folder; a stale lock of a dead process is taken over."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from deploy.plumbing.runlock import LOCK_NAME, LockHeld, run_lock

ROOT = Path(__file__).resolve().parents[3]
HOLD = ("import sys, time; from deploy.plumbing.runlock import run_lock\n"
        "with run_lock(sys.argv[1]):\n    print('locked', flush=True); time.sleep(60)\n")


def hold_lock(folder: Path) -> subprocess.Popen:
    """A child process that holds ``folder``'s lock until killed."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    p = subprocess.Popen([sys.executable, "-c", HOLD, str(folder)], stdout=subprocess.PIPE,
                         env=env, text=True)
    assert p.stdout.readline().strip() == "locked"
    return p


def test_second_writer_is_refused_naming_the_holder(tmp_path) -> None:
    p = hold_lock(tmp_path / "run")
    try:
        with pytest.raises(LockHeld, match=rf"in use by pid {p.pid} on host \S+"):
            with run_lock(tmp_path / "run"):
                pass
        info = json.loads((tmp_path / "run" / LOCK_NAME).read_text())
        assert info["pid"] == p.pid and info["host"]
    finally:
        p.kill()
        p.wait()
    # the kernel released the dead holder's lock: the folder is free again, with a warning
    with run_lock(tmp_path / "run"):
        assert json.loads((tmp_path / "run" / LOCK_NAME).read_text())["pid"] == os.getpid()
    assert (tmp_path / "run" / LOCK_NAME).read_text() == ""   # emptied on a clean release


def test_stale_lock_is_taken_over_with_a_warning(tmp_path, capsys) -> None:
    d = tmp_path / "run"
    d.mkdir()
    (d / LOCK_NAME).write_text(json.dumps({"pid": 999999, "host": "gone", "started": "x"}))
    with run_lock(d):
        with run_lock(d):  # re-entrant in one process (ablate -> train)
            pass
        assert json.loads((d / LOCK_NAME).read_text())["pid"] == os.getpid()
    err = capsys.readouterr().err
    assert "stale lock" in err and "pid 999999 on host gone" in err


def test_unwritable_folder_is_bad_input(tmp_path) -> None:
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(LockHeld, match="cannot create"):
        with run_lock(f / "run"):
            pass
