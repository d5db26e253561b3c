"""The manifest of an exported model: what the ONNX graph expects and how it was made.

A model folder holds ``model.onnx`` and ``manifest.json`` side by side. The manifest repeats the
facts of the ONNX metadata (``metadata_props``, one key each, JSON-encoded) and adds the sha256 of
the ONNX file, so a corrupted or swapped file is refused before it drives a robot. Torch-free and
onnx-free: only the standard library (reading the embedded metadata is done by onnxruntime).
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

from deploy.plumbing.safepath import resolve_inside

MANIFEST_NAME = "manifest.json"
MODEL_NAME = "model.onnx"
MANIFEST_FORMAT = "lumenseg-onnx/1"
METADATA_PREFIX = "lumenseg."

# key -> accepted python types
MANIFEST_KEYS: dict[str, tuple[type, ...]] = {
    "format": (str,),
    "input_name": (str,),
    "output_name": (str,),
    "input_layout": (str,),
    "T": (int,),
    "height": (int,),
    "width": (int,),
    "color_order": (str,),
    "normalization": (dict,),
    "threshold": (float, int),
    "model_kind": (str,),
    "members": (dict, type(None)),
    "opset": (int,),
    "sha256": (str,),
    "source_run": (str, type(None)),
    "commit": (str,),
    "precision": (str,),
}
PRECISIONS = ("fp32", "fp16", "bf16", "int8")
# optional: {"backend/precision": {"passed": bool, "model": relative file, "sha256", ...}}, the
# per-runtime parity checks lumenseg-export ran (deploy.backends reads them)
OPTIONAL_KEYS: dict[str, tuple[type, ...]] = {"checks": (dict,)}
MODEL_KINDS = ("sf", "mf", "ensemble")


class ManifestError(ValueError):
    """A model folder that cannot be used; the message names the file, key and value."""


def sha256_file(path: str | os.PathLike) -> str:
    """Hex sha256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def resolve_model(path: str | os.PathLike) -> tuple[Path, Path]:
    """A model folder or its ``.onnx`` file -> (onnx path, manifest path); clear error if missing."""
    p = Path(path)
    onnx_path = p / MODEL_NAME if p.is_dir() else p
    if not onnx_path.is_file():
        raise ManifestError(f"{onnx_path}: no ONNX model there (expected a model folder "
                            f"holding {MODEL_NAME} + {MANIFEST_NAME}, or the .onnx file)")
    manifest_path = onnx_path.parent / MANIFEST_NAME
    if not manifest_path.is_file():
        raise ManifestError(f"{onnx_path}: no {MANIFEST_NAME} beside it; refusing a model without "
                            "a manifest (export it with lumenseg-export, which writes one only "
                            "after the parity check passed)")
    return onnx_path, manifest_path


def validate_manifest(m: dict, where: str = MANIFEST_NAME) -> dict:
    """Check keys, types and values of a manifest dict; return it."""
    if not isinstance(m, dict):
        raise ManifestError(f"{where}: expected a JSON object, got {type(m).__name__}")
    missing = [k for k in MANIFEST_KEYS if k not in m]
    if missing:
        raise ManifestError(f"{where}: missing keys {missing}")
    for k, types in MANIFEST_KEYS.items():
        v = m[k]
        if not isinstance(v, types) or (isinstance(v, bool) and bool not in types):
            names = "|".join(t.__name__ for t in types)
            raise ManifestError(f"{where}: key {k!r} = {v!r}: expected {names}")
    if m["format"] != MANIFEST_FORMAT:
        raise ManifestError(f"{where}: format {m['format']!r}, expected {MANIFEST_FORMAT!r}")
    if m["input_layout"] != "NTCHW":
        raise ManifestError(f"{where}: input_layout {m['input_layout']!r}, expected 'NTCHW'")
    if m["color_order"] != "RGB":
        raise ManifestError(f"{where}: color_order {m['color_order']!r}, expected 'RGB'")
    for k in ("T", "height", "width"):
        if m[k] < 1:
            raise ManifestError(f"{where}: {k} = {m[k]}, expected a positive integer")
    if not 0.0 < float(m["threshold"]) < 1.0:
        raise ManifestError(f"{where}: threshold {m['threshold']}, expected a probability in (0, 1)")
    if m["precision"] not in PRECISIONS:
        raise ManifestError(f"{where}: precision {m['precision']!r}, expected one of {PRECISIONS}")
    if m["model_kind"] not in MODEL_KINDS:
        raise ManifestError(f"{where}: model_kind {m['model_kind']!r}, expected one of {MODEL_KINDS}")
    for k, types in OPTIONAL_KEYS.items():
        if k in m and not isinstance(m[k], types):
            raise ManifestError(f"{where}: key {k!r} = {m[k]!r}: expected "
                                f"{'|'.join(t.__name__ for t in types)}")
    for k, c in (m.get("checks") or {}).items():
        if not isinstance(c, dict) or not isinstance(c.get("passed"), bool) or \
                (c["passed"] and not isinstance(c.get("model"), str)):
            raise ManifestError(f"{where}: checks[{k!r}] = {str(c)[:120]}: expected an object "
                                "with a bool 'passed' (and a 'model' file when passed)")
        own = c.get("model") == MODEL_NAME and "sha256" not in c  # hashed by the key sha256
        if c["passed"] and not own and not _is_sha256(c.get("sha256")):
            raise ManifestError(f"{where}: checks[{k!r}] names model {c['model']!r} without its "
                                "'sha256' (64 hex digits): every model file a manifest names is "
                                "hash-checked before it is loaded")
    return m


def _is_sha256(v: object) -> bool:
    return isinstance(v, str) and len(v) == 64 and all(ch in "0123456789abcdef" for ch in v)


def check_model_paths(m: dict, folder: Path, where: str) -> None:
    """Refuse a manifest whose ``checks[...].model`` leaves the model folder (``..``, an absolute
    path, a symbolic link out of it): ManifestError naming the manifest, key and path."""
    for k, c in (m.get("checks") or {}).items():
        if isinstance(c, dict) and isinstance(c.get("model"), str):
            resolve_inside(folder, c["model"], f"{where}: checks[{k!r}].model", ManifestError)


def read_manifest(path: str | os.PathLike) -> dict:
    """Load and validate a manifest.json."""
    path = Path(path)
    try:
        m = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ManifestError(f"{path}: cannot read the manifest: {e}") from e
    except RecursionError:
        raise ManifestError(f"{path}: cannot read the manifest: nested too deeply") from None
    return validate_manifest(m, str(path))


def load_model_manifest(path: str | os.PathLike, verify_hash: bool = True) -> tuple[Path, dict]:
    """A model folder or .onnx file -> (onnx path, validated manifest); checks the sha256."""
    onnx_path, manifest_path = resolve_model(path)
    m = read_manifest(manifest_path)
    check_model_paths(m, onnx_path.parent, str(manifest_path))
    if verify_hash:
        digest = sha256_file(onnx_path)
        if digest != m["sha256"]:
            raise ManifestError(f"{onnx_path}: sha256 {digest[:16]}... does not match "
                                f"{manifest_path} ({m['sha256'][:16]}...): the file is corrupted "
                                "or belongs to another export")
    return onnx_path, m


def metadata_props(m: dict) -> dict[str, str]:
    """The manifest facts as ONNX metadata_props (everything but sha256, JSON-encoded values)."""
    return {METADATA_PREFIX + k: json.dumps(v, sort_keys=True) for k, v in m.items()
            if k not in ("sha256", "checks")}


def check_metadata(custom: dict[str, str], m: dict, where: str) -> None:
    """Raise unless the ONNX metadata (if any lumenseg.* keys) agrees with the manifest."""
    for key, raw in custom.items():
        if not key.startswith(METADATA_PREFIX):
            continue
        k = key[len(METADATA_PREFIX):]
        if k in m and json.loads(raw) != m[k]:
            raise ManifestError(f"{where}: ONNX metadata {k!r} = {raw} disagrees with the "
                                f"manifest ({m[k]!r})")


def check_io(inputs: list, outputs: list, m: dict, where: str) -> None:
    """Raise unless the session's single input/output match the manifest (names, shape, dtype).

    ``inputs``/``outputs`` are onnxruntime NodeArg lists (``.name``, ``.shape``, ``.type``).
    """
    if len(inputs) != 1 or len(outputs) != 1:
        raise ManifestError(f"{where}: expected 1 input and 1 output, got {len(inputs)} and "
                            f"{len(outputs)}")
    i, o = inputs[0], outputs[0]
    if i.name != m["input_name"] or o.name != m["output_name"]:
        raise ManifestError(f"{where}: graph input/output {i.name!r}/{o.name!r}, manifest says "
                            f"{m['input_name']!r}/{m['output_name']!r}")
    want = [m["T"], 3, m["height"], m["width"]]
    if len(i.shape) != 5 or list(i.shape[1:]) != want:
        raise ManifestError(f"{where}: graph input shape {i.shape}, manifest says "
                            f"[N, {', '.join(map(str, want))}] (NTCHW)")
    if i.type != "tensor(float)":
        raise ManifestError(f"{where}: graph input type {i.type}, expected tensor(float)")
    if len(o.shape) != 4 or list(o.shape[1:]) != [1, m["height"], m["width"]]:
        raise ManifestError(f"{where}: graph output shape {o.shape}, expected "
                            f"[N, 1, {m['height']}, {m['width']}]")
