"""The layering of the packages (docs/contracts.md, "Layering"), read from the source.

    deploy          the torch-free bottom layer: imports nothing of ours but deploy
    servo.world       the simulated world: deploy and itself, nothing else of servo
    servo           deploy, the world and itself
    lumenseg        anything (it is the top: training, evaluation, export, synthetic data)

deploy and servo never import torch, torchvision or lumenseg, and no new import cycle appears
among our modules, counting imports inside functions too (``lumenseg/data/synth*`` used to be
one); ``KNOWN_CYCLES`` is empty and stays so).
The rules are read from every ``import`` statement (AST), so a violation fails here even when
the import sits inside a function that no test runs; a second check imports deploy and servo
with torch and lumenseg made unimportable, which also catches what a third-party module pulls in.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("deploy", "servo", "lumenseg")
HEAVY = ("torch", "torchvision")


def module_name(root: Path, path: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports_of(root: Path, path: Path) -> set[str]:
    """Every module ``path`` imports (top level or inside functions), relative imports resolved;
    ``from pkg import name`` counts as ``pkg.name`` when that is a module of ours."""
    name = module_name(root, path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            for a in node.names:
                sub = root.joinpath(*f"{mod}.{a.name}".split("."))
                if sub.with_suffix(".py").is_file() or (sub / "__init__.py").is_file():
                    out.add(f"{mod}.{a.name}")
                else:
                    out.add(mod)
    out.discard(name)
    return out


def import_graph(root: Path, packages=PACKAGES) -> dict[str, set[str]]:
    """{module: modules it imports} for every ``.py`` file of ``packages`` under ``root``."""
    return {module_name(root, p): imports_of(root, p)
            for pkg in packages for p in sorted((root / pkg).rglob("*.py"))}


def _within(mod: str, pkg: str) -> bool:
    return mod == pkg or mod.startswith(pkg + ".")


def layer_violations(graph: dict[str, set[str]]) -> list[str]:
    """One line per import that breaks the layering (empty: all is well). A module's own
    packages (``servo`` for ``servo.world.world``) are imported with it anyway and never count."""
    bad = []
    for mod, deps in sorted(graph.items()):
        for dep in sorted(deps):
            if _within(mod, dep):
                ok = True
            elif _within(mod, "deploy"):
                ok = not any(_within(dep, p) for p in ("servo", "lumenseg", *HEAVY))
            elif _within(mod, "servo.world"):
                ok = not (_within(dep, "servo") and not _within(dep, "servo.world")) and not any(
                    _within(dep, p) for p in ("lumenseg", *HEAVY))
            elif _within(mod, "servo"):
                ok = not any(_within(dep, p) for p in ("lumenseg", *HEAVY))
            else:
                ok = True
            if not ok:
                bad.append(f"{mod} imports {dep}")
    return bad


def import_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The import cycles among the modules of ``graph`` (strongly connected components of two or
    more modules), each sorted. A package's ``__init__`` counts as the package."""
    nodes = set(graph)
    edges = {m: {d for d in deps if d in nodes} for m, deps in graph.items()}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:  # Tarjan
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in edges[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(nodes):
        if v not in index:
            visit(v)
    return sorted(out)


GRAPH = import_graph(ROOT)

# No import cycle is allowed, counting imports inside functions (issue 30 broke the last two:
# lumenseg-collect's task dispatch has its own module, and split_controller lives beside
# ControlConfig).
KNOWN_CYCLES: list[list[str]] = []


def test_packages_keep_their_layers():
    assert len(GRAPH) > 100  # the scan found the packages
    assert layer_violations(GRAPH) == []


def test_no_new_import_cycles():
    assert "lumenseg.data.synth" in GRAPH["lumenseg.data.synth_montage"]  # the scan sees imports
    cycles = import_cycles(GRAPH)
    assert [c for c in cycles if c not in KNOWN_CYCLES] == []
    assert not any(m.startswith("lumenseg.data.synth") for c in cycles for m in c)


@pytest.mark.parametrize(("mod", "dep"), [
    ("deploy.detector", "torch"), ("deploy.plumbing.fileio", "servo.loop.run"),
    ("deploy.center", "lumenseg.data.format"), ("servo.world.robot", "servo.configcheck"),
    ("servo.world.world", "lumenseg.synth"), ("servo.loop.run", "lumenseg.training"),
    ("servo.rigs.simulated", "torchvision.ops"),
])
def test_the_rule_refuses_each_kind_of_violation(mod, dep):
    assert layer_violations({mod: {dep, "numpy"}}) == [f"{mod} imports {dep}"]


@pytest.mark.parametrize(("mod", "dep"), [
    ("servo.world.render", "deploy.center"), ("servo.loop.run", "servo.world.world"),
    ("servo.loop.servo_loop", "deploy.plumbing.config"), ("lumenseg.data.synth", "servo.world.world"),
    ("lumenseg.collection.collect", "servo.loop.run"), ("lumenseg.training.loop", "torch"),
])
def test_the_rule_allows_the_layers(mod, dep):
    assert layer_violations({mod: {dep}}) == []


def test_cycles_are_found():
    g = {"a.x": {"a.y"}, "a.y": {"a.z", "numpy"}, "a.z": {"a.x"}, "a.w": {"a.x"}}
    assert import_cycles(g) == [["a.x", "a.y", "a.z"]]


def test_a_violating_module_on_disk_fails(tmp_path):
    """A temporary tree with the real layout: an import inside a function is caught too, and a
    relative import is resolved to the module it names."""
    for pkg in ("deploy", "servo", "servo/world", "servo/loop", "lumenseg"):
        (tmp_path / pkg).mkdir(parents=True, exist_ok=True)
        (tmp_path / pkg / "__init__.py").write_text("")
    (tmp_path / "servo" / "loop" / "servo_loop.py").write_text("X = 1\n")
    (tmp_path / "deploy" / "good.py").write_text("import numpy\nfrom . import bad\n")
    (tmp_path / "deploy" / "bad.py").write_text("def f():\n    import torch\n")
    (tmp_path / "servo" / "world" / "world.py").write_text("from ..loop import servo_loop\n")
    (tmp_path / "lumenseg" / "a.py").write_text("from lumenseg import b\n")
    (tmp_path / "lumenseg" / "b.py").write_text("def g():\n    from .a import X\n")
    g = import_graph(tmp_path)
    assert g["deploy.good"] >= {"numpy", "deploy.bad"}
    assert layer_violations(g) == ["deploy.bad imports torch", "servo.world.world imports servo.loop.servo_loop"]
    assert import_cycles(g) == [["lumenseg.a", "lumenseg.b"]]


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
    """deploy/ and servo/ import with torch, torchvision and lumenseg made unimportable."""
    r = subprocess.run([sys.executable, "-c", BLOCK.format(pkg=pkg, skip=OPTIONAL)], cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "ok" in r.stdout, r.stderr[-2000:]
