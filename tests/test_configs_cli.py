"""Commands find their configs from any directory, take --config-dir, and write nothing to cwd
(--help of every command: tests/test_commands.py)."""

import subprocess
import sys
from pathlib import Path

import pytest

BIN = Path(sys.executable).parent




@pytest.mark.slow
def test_user_config_dir_preset(tmp_path):
    user = tmp_path / "my_configs" / "experiment"
    user.mkdir(parents=True)
    (user / "mine.yaml").write_text("# @package _global_\ntrain:\n  max_epochs: 7\n"
                                    "data:\n  image_size: 96\n")
    r = subprocess.run([str(BIN / "lumenseg-train"), "--config-dir", str(tmp_path / "my_configs"),
                        "experiment=mine", "--cfg", "job"], cwd=tmp_path, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "max_epochs: 7" in r.stdout and "image_size: 96" in r.stdout
    assert sorted(p.name for p in tmp_path.iterdir()) == ["my_configs"]
