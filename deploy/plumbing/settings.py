"""Typed settings: dataclasses whose fields carry their bounds (``bounded``), built from a config
mapping by one function (``settings_from_dict``) and checked by one number checker.

The defaults live in configs/*.yaml (tests/test_defaults.py compares them with the fields'); the
bounds live here, on the fields they bound. A bound is (lo, hi, lo excluded, integer); a field
holding a sequence (e.g. ``qdot_max``) has each element checked.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import field, fields, is_dataclass
from typing import Any, TypeVar

from deploy.plumbing.config import checked_keys

INF = math.inf
T = TypeVar("T")


def bounded(default: Any, lo: float = -INF, hi: float = INF, *, lo_open: bool = False,
            integer: bool = False, choices: Sequence | None = None) -> Any:
    """A dataclass field with its bounds (numbers) or its allowed values (``choices``)."""
    meta: dict = {"bounds": (lo, hi, lo_open, integer)} if choices is None else {"choices": tuple(choices)}
    return field(default=default, metadata=meta)


def _fmt(x: float) -> str:
    return "inf" if x == INF else f"{x:g}"


def check_number(key: str, value: object, spec: tuple) -> float:
    """``value`` as a float within ``spec`` = (lo, hi, lo excluded, integer); else ValueError
    naming ``key``, the value and the range."""
    lo, hi, lo_open, integer = spec
    want = "an integer" if integer else "a number"
    if isinstance(value, bool) or isinstance(value, str | bytes) or value is None:
        raise ValueError(f"{key}={value!r}: expected {want}")
    try:
        x = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ValueError(f"{key}={value!r}: expected {want}") from None
    if not math.isfinite(x):
        raise ValueError(f"{key}={value!r}: expected a finite {want.split()[-1]}")
    if integer and x != int(x):
        raise ValueError(f"{key}={value!r}: expected an integer")
    if (x <= lo if lo_open else x < lo) or x > hi:
        rng = f"{'(' if lo_open else '['}{_fmt(lo)}, {_fmt(hi)}]"
        raise ValueError(f"{key}={value!r}: expected a value in {rng}")
    return x


def check_value(name: str, v: object, spec: tuple) -> None:
    """One setting (a number, or each number of a sequence) within ``spec``."""
    if isinstance(v, Sequence) and not isinstance(v, str | bytes):
        if len(v) == 0:
            raise ValueError(f"{name}={list(v)!r}: expected numbers")
        for i, x in enumerate(v):
            check_number(f"{name}[{i}]", x, spec)
    else:
        check_number(name, v, spec)


def check_section(section: str, values: Mapping | object | None, table: Mapping) -> None:
    """Check the keys of ``table`` present in ``values`` (a mapping or a dataclass)."""
    if values is None:
        return
    if is_dataclass(values):
        values = {f.name: getattr(values, f.name) for f in fields(values)}
    if not isinstance(values, Mapping):
        raise ValueError(f"{section}: expected a mapping of settings, got {values!r}")
    for key, spec in table.items():
        if key not in values or values[key] is None:
            continue
        check_value(f"{section}.{key}" if section else key, values[key], spec)


def check_fields(obj: object, section: str) -> None:
    """Every bounded field of the dataclass instance ``obj`` (None values are unset)."""
    for f in fields(obj):  # type: ignore[arg-type]
        v = getattr(obj, f.name)
        name = f"{section}.{f.name}" if section else f.name
        if v is None:
            continue
        if "bounds" in f.metadata:
            check_value(name, v, f.metadata["bounds"])
        elif "choices" in f.metadata and v not in f.metadata["choices"]:
            raise ValueError(f"{name}={v!r}: expected one of {', '.join(map(str, f.metadata['choices']))}")


def settings_from_dict(cls: type[T], d: Mapping | None, section: str) -> T:
    """``cls`` (a dataclass with ``bounded`` fields) from a config mapping: unknown keys, values
    of the wrong type or out of bounds are a ValueError naming ``section.key``; lists become
    tuples; integers stay integers where the bound says so."""
    d = checked_keys(cls, d, f"{section} config")
    out = {}
    meta = {f.name: f.metadata for f in fields(cls)}  # type: ignore[arg-type]
    for k, v in d.items():
        if isinstance(v, Sequence) and not isinstance(v, str | bytes | Mapping):
            v = tuple(v)
        spec = meta[k].get("bounds")
        if spec is not None and v is not None:
            if isinstance(v, tuple):
                check_value(f"{section}.{k}", v, spec)
                v = tuple(int(x) if spec[3] else float(x) for x in v)
            else:
                x = check_number(f"{section}.{k}", v, spec)
                v = int(x) if spec[3] else x
        out[k] = v
    obj = cls(**out)
    check_fields(obj, section)
    return obj
