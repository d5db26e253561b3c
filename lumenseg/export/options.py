"""The export settings that are checked before anything is written (configs/export.yaml): the
runtimes to parity-check, the INT8 methods and the reduced-precision variants. Light (no torch,
no onnx), so lumenseg-export answers bad values before Hydra starts (deploy.plumbing.preflight)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from deploy.manifest import PRECISIONS

ALL_RUNTIMES = ("onnxruntime/fp32", "openvino/fp32", "openvino/bf16", "onnxruntime/int8",
                "openvino/int8")
INT8_METHODS = ("onnxruntime", "nncf")


def option(cfg: Mapping | None, key: str, default=None):
    """``cfg[key]`` for a dotted ``key`` of a mapping or DictConfig; ``default`` when missing or null."""
    node = cfg
    for part in key.split("."):
        if node is None or not hasattr(node, "get"):
            return default
        node = node.get(part)
    return default if node is None else node


def wanted_runtimes(value: object) -> list[str]:
    """cfg.runtimes: 'auto' (every runtime), 'fp32' (onnxruntime/fp32 only) or a list of keys."""
    if value is None or str(value) == "auto":
        return list(ALL_RUNTIMES)
    if str(value) in ("fp32", "none", "[]"):
        return ["onnxruntime/fp32"]
    items = [str(v) for v in value] if isinstance(value, Sequence) and not isinstance(
        value, str) else [str(value)]
    bad = [v for v in items if v not in ALL_RUNTIMES]
    if bad:
        raise ValueError(f"runtimes={value}: {bad} unknown; expected auto, fp32 or a list of "
                         f"{', '.join(ALL_RUNTIMES)}")
    return ["onnxruntime/fp32"] + [v for v in items if v != "onnxruntime/fp32"]


def wanted_precisions(cfg: Mapping | None) -> list[str]:
    """``precisions`` of ``cfg``: a list of int8 / fp16 (ValueError naming the key otherwise)."""
    precisions = [str(p) for p in (option(cfg, "precisions", []) or [])]
    bad = [p for p in precisions if p not in PRECISIONS or p == "fp32"]
    if bad:
        raise ValueError(f"precisions={precisions}: {bad} unknown; expected a list of int8, fp16")
    return precisions


def check_export_options(cfg: Mapping | None) -> tuple[list[str], list[str]]:
    """(precisions, runtimes) of ``cfg`` after checking them and int8_methods (ValueError naming
    the key): lumenseg-export runs this before Hydra starts and ``export_model`` before it writes
    anything. runtimes: None means fp32 (the CLI's yaml says auto)."""
    precisions = wanted_precisions(cfg)
    wanted = wanted_runtimes(option(cfg, "runtimes", "fp32"))
    methods = option(cfg, "int8_methods", list(INT8_METHODS))
    items = [methods] if isinstance(methods, str) else list(methods)
    bad = [m for m in items if str(m) not in INT8_METHODS]
    if bad or not items:
        raise ValueError(f"int8_methods={items}: expected a list of {', '.join(INT8_METHODS)}")
    export_threshold(cfg)
    return precisions, wanted


def export_threshold(cfg: Mapping | None) -> float | None:
    """``threshold``: None keeps the checkpoint's; else the deploy threshold written into the
    manifest (e.g. chosen by benchmarks/decision_sweep.py on tuning frames), in (0, 1)."""
    v = option(cfg, "threshold", None)
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, int | float) or not 0.0 < float(v) < 1.0:
        raise ValueError(f"threshold={v!r}: expected a probability in (0, 1) or null")
    return float(v)
