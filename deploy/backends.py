"""Inference runtimes for an exported model: onnxruntime (portable default) and OpenVINO
(optional, ``pip install lumenseg[fast]``), at fp32, bf16 or int8, and the choice among them.

A *runtime* is ``backend/precision``, e.g. ``openvino/bf16``:

- ``onnxruntime/fp32``: model.onnx in onnxruntime's CPU provider (always available).
- ``onnxruntime/int8``: an INT8 (QDQ) file of the folder in onnxruntime.
- ``openvino/fp32``: model.onnx read directly by OpenVINO, inference precision forced to f32
  (OpenVINO's default on a CPU with AMX/AVX512-BF16 would silently be bf16).
- ``openvino/bf16``: model.onnx with OpenVINO's bf16 inference precision (AMX / AVX512-BF16
  kernels); only on a CPU whose OpenVINO capabilities list BF16.
- ``openvino/int8``: an INT8 (QDQ) file of the folder in OpenVINO (VNNI/AMX-INT8 kernels).
- ``onnxruntime/fp16``: the FP16 variant folder (``precisions=[fp16]``), meant for GPUs.

Which runtimes a model folder may use is recorded by ``lumenseg-export`` in the manifest's
``checks`` (one entry per runtime: its parity check against PyTorch and the export-time latency);
``candidates`` refuses a runtime whose check failed or was not run, and ``auto`` picks the
fastest passed runtime this machine can run. With 2+ threads, OpenVINO runs an ensemble's two
members as two concurrent requests, one core each (``members``, see OpenVinoSession).
Torch-free; OpenVINO is imported only when used.

The names of the runtimes and what this machine can run are deploy.runtime_support's, the
sessions deploy.sessions'; this module opens one and chooses among a model folder's (import
those names from their own modules).
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from pathlib import Path

from deploy.manifest import MODEL_NAME, ManifestError, sha256_file
from deploy.plumbing.safepath import resolve_inside
from deploy.runtime_support import (
    BACKENDS,
    RUN_PRECISIONS,
    BackendError,
    available_here,
    key,
    machine_runtimes,
)
from deploy.sessions import (
    OpenVinoSession,
    OrtSession,
    Session,
)

log = logging.getLogger("deploy")

# auto: when the manifest has no export-time latency, prefer in this order (13 Dec 2026 on a
# Sapphire Rapids, docs/results/speed.md: int8 and bf16 in OpenVINO x2.5-3.5 faster
# than onnxruntime fp32; 21 Dec on the AVX2-only EPYC, docs/results/speed.md: OpenVINO int8
# x1.7, onnxruntime int8 x1.0-1.1, OpenVINO fp32 x1.1-1.2).
PREFERENCE = ("openvino/int8", "openvino/bf16", "onnxruntime/int8", "openvino/fp32",
              "onnxruntime/fp32", "onnxruntime/fp16")


def open_session(path: str | os.PathLike, backend: str, precision: str, threads: int = 1,
                 providers: list[str] | None = None, members: str = "auto") -> Session:
    """A session of ``backend`` running the file ``path`` at ``precision`` (no manifest check);
    ``members``: see OpenVinoSession (onnxruntime always runs the one graph)."""
    here = machine_runtimes()
    why = here.get(key(backend, precision))
    if why is None:
        raise BackendError(f"unknown runtime {key(backend, precision)!r}: backends {BACKENDS}, "
                           f"precisions {RUN_PRECISIONS}")
    if why:
        raise BackendError(f"{key(backend, precision)} cannot run on this machine: {why}; "
                           f"available here: {', '.join(available_here(here))}")
    if backend == "onnxruntime":
        return OrtSession(Path(path), threads, precision, providers)
    return OpenVinoSession(Path(path), threads, precision, members)


# ---- which runtime ------------------------------------------------------------------------


def manifest_checks(m: dict) -> dict[str, dict]:
    """The manifest's per-runtime checks; a manifest without ``checks`` (older exports, or a
    reduced-precision sub-folder) allows onnxruntime at its own precision, whose check the
    manifest's existence proves."""
    checks = m.get("checks")
    if checks:  # an entry for the folder's own model.onnx may leave its hash to the key sha256
        return {k: (dict(c, sha256=m["sha256"]) if c.get("model") == MODEL_NAME
                    and "sha256" not in c else dict(c)) for k, c in checks.items()}
    return {key("onnxruntime", m["precision"]): {
        "passed": True, "model": MODEL_NAME, "sha256": m["sha256"],
        "note": "older manifest without per-runtime checks: its own export check"}}


@dataclass(frozen=True)
class Choice:
    """The runtime picked: backend, precision, model file, and why (for logs and telemetry)."""

    backend: str
    precision: str
    path: Path
    reason: str

    @property
    def name(self) -> str:
        return key(self.backend, self.precision)


def _check_summary(c: dict) -> str:
    if not c.get("ran", True):
        return f"not run at export ({c.get('reason', 'no reason recorded')})"
    bits = [f"{k} {c[k]:.4g}" for k in ("mask_agreement", "dsc_change") if k in c]
    return "failed (" + ", ".join(bits + ([c["reason"]] if c.get("reason") else [])) + ")"


def candidates(m: dict, folder: Path, backend: str = "auto",
               precision: str = "auto") -> list[tuple[str, Path, float]]:
    """Passed, runnable (key, file, export latency s or inf) matching the request, fastest first.

    Raises BackendError for a bad name, or when an explicitly requested runtime cannot run here
    or has no passed check."""
    if backend not in ("auto", *BACKENDS):
        raise BackendError(f"backend {backend!r}: expected auto, {', '.join(BACKENDS)}")
    if precision not in ("auto", *RUN_PRECISIONS):
        raise BackendError(f"precision {precision!r}: expected auto, {', '.join(RUN_PRECISIONS)}")
    checks = manifest_checks(m)
    here = machine_runtimes()
    passed = [k for k, c in checks.items() if c.get("passed")]
    wanted = [k for k in here if (backend == "auto" or k.startswith(backend + "/"))
              and (precision == "auto" or k.endswith("/" + precision))]
    rows = []
    refused = []
    for k in wanted:
        c = checks.get(k)
        if here[k]:
            refused.append(f"{k}: {here[k]}")
        elif c is None:
            refused.append(f"{k}: no parity check in the manifest (not exported)")
        elif not c.get("passed"):
            refused.append(f"{k}: parity check {_check_summary(c)}")
        else:
            lat = c.get("latency_s")
            lat = float(lat) if isinstance(lat, (int, float)) else float("inf")
            rows.append((k, folder / str(c.get("model", MODEL_NAME)), lat))
    if not rows:
        raise BackendError(
            f"{folder}: no usable runtime for backend={backend} precision={precision}: "
            + "; ".join(refused) + f". Passed checks in the manifest: {', '.join(passed) or 'none'}"
            f"; runnable here: {', '.join(available_here(here))}")
    rows.sort(key=lambda r: (r[2], PREFERENCE.index(r[0]) if r[0] in PREFERENCE else 99))
    return rows


def verify_file(path: Path, check: dict, where: str) -> None:
    """Refuse a model file outside ``where`` (the model folder) or whose sha256 differs from the
    one its check recorded (a check without one is refused too)."""
    want = check.get("sha256")
    resolve_inside(where, str(check.get("model", path.name)), f"{where}/manifest.json model",
                   ManifestError)
    if not path.is_file():
        raise ManifestError(f"{where}: the manifest's check names {path}, which does not exist")
    if not want:
        raise ManifestError(f"{path}: the manifest's check ({where}) records no sha256: refusing "
                            "a model file that cannot be hash-checked")
    if sha256_file(path) != want:
        raise ManifestError(f"{path}: sha256 does not match the manifest's check ({where}): the "
                            "file is corrupted or belongs to another export")
