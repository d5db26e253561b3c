"""Hostile model folders (issue 31, docs/contracts.md "Hostile inputs"): a manifest naming a model
file out of its folder, or one it cannot hash-check, is refused (exit 2, the manifest and the path
named) before any runtime opens a file; nothing is written. Each folder is built here."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from deploy import backends
from deploy.detector import LumenDetector
from deploy.manifest import MANIFEST_NAME, MODEL_NAME, sha256_file
from deploy.plumbing.commands import run_command
from tests.helpers.models import toy_onnx


def _folder(tmp: Path, model: str = MODEL_NAME, sha: str | None = "auto") -> Path:
    """A model folder (toy ONNX) whose manifest has one passed check naming ``model``; an
    'evil' folder beside it holds another valid model (what must never be loaded)."""
    good = tmp / "m"
    toy_onnx(folder=good)
    evil = tmp / "evil"
    evil.mkdir()
    shutil.copy(good / MODEL_NAME, evil / MODEL_NAME)  # a valid model, out of the folder
    m = json.loads((good / MANIFEST_NAME).read_text())
    target = (good / model) if not Path(model).is_absolute() else Path(model)
    entry = {"passed": True, "model": model, "latency_s": 0.001}
    if sha == "auto":
        entry["sha256"] = sha256_file(target) if target.is_file() else "0" * 64
    elif sha is not None:
        entry["sha256"] = sha
    m["checks"] = {"onnxruntime/fp32": entry}
    (good / MANIFEST_NAME).write_text(json.dumps(m))
    return good


def _symlinked(tmp: Path) -> Path:
    good = tmp / "m"
    toy_onnx(folder=good)
    (tmp / "evil").mkdir()
    shutil.copy(good / MODEL_NAME, tmp / "evil" / MODEL_NAME)
    (good / "int8").mkdir()
    (good / "int8" / MODEL_NAME).symlink_to(tmp / "evil" / MODEL_NAME)
    m = json.loads((good / MANIFEST_NAME).read_text())
    m["checks"] = {"onnxruntime/fp32": {"passed": True, "model": "int8/model.onnx",
                                        "sha256": sha256_file(tmp / "evil" / MODEL_NAME)}}
    (good / MANIFEST_NAME).write_text(json.dumps(m))
    return good


def _manifest_text(text: str):
    def build(tmp: Path) -> Path:
        good = tmp / "m"
        toy_onnx(folder=good)
        (good / MANIFEST_NAME).write_text(text)
        return good
    return build


ROWS = [
    ("dotdot-no-sha256", lambda t: _folder(t, "../evil/model.onnx", sha=None),
     ["manifest.json", "checks['onnxruntime/fp32']", "'../evil/model.onnx'", "sha256"]),
    ("dotdot-with-its-sha256", lambda t: _folder(t, "../evil/model.onnx"),
     ["manifest.json: checks['onnxruntime/fp32'].model", "'../evil/model.onnx'", "outside"]),
    ("absolute-with-its-sha256", lambda t: _folder(t, str(t / "evil" / MODEL_NAME)),
     ["manifest.json: checks['onnxruntime/fp32'].model", "evil/model.onnx", "outside"]),
    ("symlink-out-of-the-folder", _symlinked,
     ["checks['onnxruntime/fp32'].model", "'int8/model.onnx'", "outside"]),
    ("sha256-not-hex", lambda t: _folder(t, sha="abc"),
     ["checks['onnxruntime/fp32']", "sha256", "64 hex"]),
    ("sha256-of-another-file", lambda t: _folder(t, sha="0" * 64),
     ["model.onnx", "sha256 does not match"]),
    ("manifest-a-list", _manifest_text("[1, 2]"), ["manifest.json", "expected a JSON object"]),
    ("manifest-not-json", _manifest_text("{'a': NaN"), ["manifest.json", "cannot read"]),
    ("manifest-nested-too-deep", _manifest_text("[" * 100_000 + "]" * 100_000),
     ["manifest.json", "nested too deeply"]),
]


def _tree(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*")}


@pytest.mark.parametrize("row_id,build,needles", ROWS, ids=[r[0] for r in ROWS])
def test_hostile_model_folder_is_refused_before_loading(tmp_path, capsys, monkeypatch, row_id,
                                                        build, needles):
    folder = build(tmp_path)
    opened: list[Path] = []
    real = backends.open_session
    monkeypatch.setattr(backends, "open_session",
                        lambda path, *a, **k: (opened.append(Path(path)), real(path, *a, **k))[1])
    before = _tree(tmp_path)
    rc = run_command("lumenseg-detect", LumenDetector, str(folder))
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1, err
    for n in needles:
        assert n in err[0], (n, err[0])
    assert not opened, f"a runtime opened {opened}"
    assert _tree(tmp_path) == before


def test_every_passed_check_is_hash_checked(tmp_path):
    """The control rows: the same folder with its own model and hash loads and runs; so does an
    INT8 sub-folder's manifest, whose check of its own model.onnx leaves the hash to the key
    sha256 (lumenseg-export writes them so)."""
    det = LumenDetector(str(_folder(tmp_path)))
    assert det.runtime == "onnxruntime/fp32"
    own = _folder(tmp_path / "own", sha=None)
    assert "sha256" not in json.loads((own / MANIFEST_NAME).read_text())["checks"][
        "onnxruntime/fp32"]
    assert LumenDetector(str(own)).runtime == "onnxruntime/fp32"
