"""Config mappings -> dataclasses: unknown keys are an error that names them."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import fields


def checked_keys(cls: type, d: Mapping | None, what: str) -> dict:
    """``d`` as a plain dict, after checking every key is a field of the dataclass ``cls``.

    Raises ValueError("<what>: unknown keys [...]; expected some of [...]").
    """
    d = dict(d or {})
    names = {f.name for f in fields(cls)}
    unknown = sorted(set(d) - names)
    if unknown:
        raise ValueError(f"{what}: unknown keys {unknown}; expected some of {sorted(names)}")
    return d
