"""Runs runtimes_cases.py (every runtime checked at export, the detector's choice and refusals)
in its own pytest process: with OpenVINO and torch's bf16 training in one process, a later
training test of the suite segfaulted (torch 2.14.1, OpenVINO 2026.4.1; each alone is fine).
deploy on the rig has no torch, and lumenseg-export trains nothing after loading OpenVINO."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent


@pytest.mark.slow
def test_runtime_cases_in_a_fresh_process() -> None:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(HERE.parents[1]), os.environ.get("PYTHONPATH", "")]))
    r = subprocess.run([sys.executable, "-m", "pytest", str(HERE / "runtimes_cases.py"),
                        "-p", "no:cacheprovider", "-rs"], cwd=HERE.parents[1], env=env,
                       capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, (r.stdout + r.stderr)[-4000:]
    assert " passed" in r.stdout, r.stdout[-2000:]
