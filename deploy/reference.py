"""``model_path=reference``: the shipped reference detector under ``models/reference/``."""

from __future__ import annotations

import os
from pathlib import Path

from deploy.manifest import ManifestError
from deploy.plumbing.config import REPO_ROOT

REFERENCE_NAME = "reference"
REFERENCE_DIR = REPO_ROOT / "models" / "reference"


def resolve_model_path(model_path: str | os.PathLike) -> Path:
    """``"reference"`` -> models/reference/ of this checkout (a clear error if it is not there
    yet); any other value is returned as a Path unchanged (a local folder named ``reference``
    wins, so an explicit ``./reference`` is never redirected)."""
    p = Path(model_path)
    if str(model_path) != REFERENCE_NAME or p.exists():
        return p
    if not (REFERENCE_DIR / "model.onnx").is_file():
        raise ManifestError(
            f"model_path=reference: {REFERENCE_DIR} holds no model.onnx yet (the reference model is "
            "built with `lumenseg-train experiment=reference` + `lumenseg-export`, see "
            "docs/training.md); pass model_path=PATH to an exported model folder instead")
    return REFERENCE_DIR
