"""results.json as strict JSON (RFC 8259: no NaN or Infinity literals, which Python writes by
default and other JSON readers refuse): every value that is not a finite number becomes null, and
the key ``null_reasons`` says, per JSON path, what it was. The in-memory results (tables,
figures) keep their NaN."""

from __future__ import annotations

import math
import os

from deploy.plumbing.fileio import write_json_atomic


def strict_json(obj, path: str = "", reasons: dict | None = None):
    """(``obj`` with every non-finite float replaced by None, {JSON path: what it was}) so that
    results.json holds no NaN/Infinity literal (strict JSON)."""
    reasons = {} if reasons is None else reasons
    if isinstance(obj, float) and not math.isfinite(obj):
        reasons[path or "$"] = f"{obj} (not computable from this telemetry)"
        return None, reasons
    if isinstance(obj, dict):
        return {k: strict_json(v, f"{path}.{k}" if path else str(k), reasons)[0]
                for k, v in obj.items()}, reasons
    if isinstance(obj, (list, tuple)):
        return [strict_json(v, f"{path}[{i}]", reasons)[0] for i, v in enumerate(obj)], reasons
    try:
        import numpy as np

        if isinstance(obj, np.generic):
            return strict_json(obj.item(), path, reasons)
        if isinstance(obj, np.ndarray):
            return strict_json(obj.tolist(), path, reasons)
    except ImportError:  # pragma: no cover
        pass
    return obj, reasons


def write_results_json(path: str | os.PathLike, results: dict) -> dict:
    """Write ``results`` (a dict) to ``path`` atomically as strict JSON (keys in their order);
    returns what was written."""
    out, nulls = strict_json(results)
    if nulls:
        out["null_reasons"] = nulls
    write_json_atomic(path, out, sort_keys=False)
    return out
