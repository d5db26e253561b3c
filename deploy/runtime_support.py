"""Which inference runtimes exist (``backend/precision``) and which of them this machine can
run: onnxruntime always, OpenVINO when it is installed (``pip install lumenseg[fast]``) and, for
bf16, when its CPU plugin lists BF16. Torch-free; OpenVINO is imported only when asked about.
"""

from __future__ import annotations

import functools

from deploy.manifest import ManifestError

BACKENDS = ("onnxruntime", "openvino")
RUN_PRECISIONS = ("fp32", "bf16", "int8", "fp16")  # fp16: the onnxruntime FP16 variant folder


class BackendError(ManifestError):
    """A runtime that cannot be used here; the message names what is available instead."""


def key(backend: str, precision: str) -> str:
    """'openvino/bf16'."""
    return f"{backend}/{precision}"


@functools.lru_cache(maxsize=1)
def openvino_status() -> tuple[bool, str]:
    """(importable, version or the import error)."""
    try:
        import openvino as ov
    except ImportError as e:
        return False, f"openvino is not installed ({e}; pip install 'lumenseg[fast]')"
    return True, ov.__version__


@functools.lru_cache(maxsize=1)
def openvino_capabilities() -> tuple[str, ...]:
    """OpenVINO's CPU OPTIMIZATION_CAPABILITIES (e.g. FP32, BF16, INT8), () without openvino."""
    ok, _ = openvino_status()
    if not ok:
        return ()
    import openvino as ov

    try:
        return tuple(str(c) for c in ov.Core().get_property("CPU", "OPTIMIZATION_CAPABILITIES"))
    except Exception:  # a CPU plugin that cannot report is treated as FP32-only
        return ("FP32",)


def machine_runtimes() -> dict[str, str]:
    """Every runtime key -> '' when this machine can run it, else why not."""
    ok, why = openvino_status()
    caps = openvino_capabilities()
    out = {"onnxruntime/fp32": "", "onnxruntime/int8": "", "onnxruntime/bf16":
           "onnxruntime has no bf16 CPU kernels (use openvino/bf16)"}
    out["onnxruntime/fp16"] = ""
    for p in RUN_PRECISIONS:
        out[key("openvino", p)] = "" if ok else why
    out["openvino/fp16"] = "not offered (OpenVINO's CPU plugin runs FP16 graphs as bf16/fp32)"
    if ok and "BF16" not in caps:
        out["openvino/bf16"] = (f"this CPU has no native bf16 (OpenVINO capabilities "
                                f"{', '.join(caps)}; needs AVX512-BF16 or AMX)")
    return out


def available_here(here: dict[str, str] | None = None) -> list[str]:
    """The runtime keys this machine can run (of ``here``, a machine_runtimes() already read)."""
    return [k for k, why in (machine_runtimes() if here is None else here).items() if not why]

