"""Config mappings, torch-free: a config as a plain dict, and the unknown-key check.

The one implementation for deploy, servo (its simulated world included) and lumenseg (deploy is
the bottom layer, docs/contracts.md "Layering"). OmegaConf is imported only when a config is one.
"""

from __future__ import annotations

import copy
from collections.abc import Iterable, Mapping
from dataclasses import fields
from pathlib import Path

REPO_ROOT: Path = Path(__file__).resolve().parents[2]
CONFIG_DIR: Path = REPO_ROOT / "configs"  # the project's Hydra configs (one home)


def plain_config(cfg: object) -> dict:
    """``cfg`` as a plain dict: an OmegaConf config resolved (interpolations filled in), any
    other mapping deep-copied (so that the caller's object is never changed); None -> {}."""
    if type(cfg).__module__.startswith("omegaconf"):
        from omegaconf import OmegaConf

        return OmegaConf.to_container(cfg, resolve=True)  # type: ignore[return-value]
    return copy.deepcopy(dict(cfg or {}))  # type: ignore[call-overload]


def check_keys(d: Mapping | None, known: Iterable[str], what: str) -> dict:
    """``d`` as a plain dict, after checking every key is one of ``known``.

    Raises ValueError("<what>: unknown keys [...]; expected some of [...]").
    """
    d = dict(d or {})
    names = set(known)
    unknown = sorted(set(d) - names)
    if unknown:
        raise ValueError(f"{what}: unknown keys {unknown}; expected some of {sorted(names)}")
    return d


def checked_keys(cls: type, d: Mapping | None, what: str) -> dict:
    """``d`` as a plain dict, after checking every key is a field of the dataclass ``cls``."""
    return check_keys(d, (f.name for f in fields(cls)), what)
