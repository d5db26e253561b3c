"""deploy/ and servo/ import with torch, torchvision and lumenseg made unimportable."""

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BLOCK = """
import sys, importlib.abc, pkgutil, importlib
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path, target=None):
        if name.split(".")[0] in ("torch", "torchvision", "lumenseg"):
            raise ImportError("blocked: " + name)
sys.meta_path.insert(0, Block())
import {pkg}
skip = {skip!r}
for m in pkgutil.walk_packages({pkg}.__path__, "{pkg}."):
    if m.name in skip:
        continue
    importlib.import_module(m.name)
print("ok")
"""

# modules that need an optional hardware extra (pyserial/NDI) may be skipped here.
OPTIONAL: tuple = ()


@pytest.mark.parametrize("pkg", ["deploy", "servo"])
def test_imports_without_torch(pkg):
    r = subprocess.run([sys.executable, "-c", BLOCK.format(pkg=pkg, skip=OPTIONAL)], cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "ok" in r.stdout, r.stderr[-2000:]
