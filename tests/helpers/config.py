"""``compose``: a config of configs/ with overrides, composed once per distinct call and copied
(Hydra's compose API; one initialisation for the whole session)."""

from __future__ import annotations

import copy
import functools

from deploy.plumbing.config import CONFIG_DIR


@functools.cache
def _composed(config: str, overrides: tuple[str, ...], return_hydra_config: bool):
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir

    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        return hydra_compose(config, overrides=list(overrides),
                             return_hydra_config=return_hydra_config)


def compose(config: str, *overrides: str, return_hydra_config: bool = False):
    """``configs/<config>.yaml`` composed with ``overrides`` (a fresh copy: tests may change it)."""
    return copy.deepcopy(_composed(config, tuple(overrides), return_hydra_config))
