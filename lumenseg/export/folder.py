"""Writing an exported model folder: model.onnx with the manifest facts in its metadata, and
manifest.json beside it (written last, only once the model passed its checks)."""

from __future__ import annotations

import os
from pathlib import Path

import onnx

from deploy.manifest import (
    MANIFEST_FORMAT,
    MANIFEST_NAME,
    MODEL_NAME,
    metadata_props,
    sha256_file,
    validate_manifest,
)
from deploy.plumbing.fileio import atomic_path, write_json_atomic
from deploy.preprocess import NORMALIZATION

INPUT_NAME = "frames"
OUTPUT_NAME = "prob"


def build_manifest(*, T: int, height: int, width: int, model_kind: str, opset: int,
                   members: dict | None = None, threshold: float = 0.5,
                   source_run: str | None = None, commit: str = "unknown",
                   precision: str = "fp32", input_name: str = INPUT_NAME,
                   output_name: str = OUTPUT_NAME) -> dict:
    """The manifest facts (sha256 left empty until the file is written)."""
    return {
        "format": MANIFEST_FORMAT, "input_name": input_name, "output_name": output_name,
        "input_layout": "NTCHW", "T": int(T), "height": int(height), "width": int(width),
        "color_order": NORMALIZATION["color_order"], "normalization": dict(NORMALIZATION),
        "threshold": float(threshold), "model_kind": model_kind, "members": members,
        "opset": int(opset), "sha256": "", "source_run": source_run, "commit": commit,
        "precision": precision,
    }


def onnx_opset(model: onnx.ModelProto) -> int:
    """The default-domain opset of a model."""
    for op in model.opset_import:
        if op.domain in ("", "ai.onnx"):
            return int(op.version)
    raise ValueError("ONNX model has no default-domain opset")


def save_onnx(model: onnx.ModelProto, path: str | os.PathLike, manifest: dict) -> None:
    """Embed the manifest facts as metadata_props and save ``model`` atomically as one file."""
    path = Path(path)
    props = metadata_props(manifest)
    keep = [p for p in model.metadata_props if p.key not in props]
    del model.metadata_props[:]
    model.metadata_props.extend(keep)
    onnx.helper.set_model_props(model, {**{p.key: p.value for p in keep}, **props})
    with atomic_path(path, suffix=".onnx") as tmp:
        onnx.save_model(model, str(tmp))


def write_manifest(folder: str | os.PathLike, manifest: dict) -> dict:
    """Hash folder/model.onnx into the manifest, validate it and write folder/manifest.json."""
    folder = Path(folder)
    m = dict(manifest, sha256=sha256_file(folder / MODEL_NAME))
    validate_manifest(m, str(folder / MANIFEST_NAME))
    write_json_atomic(folder / MANIFEST_NAME, m)
    return m
