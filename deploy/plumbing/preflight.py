"""What a Hydra command checks before Hydra starts, so that bad input writes nothing.

Hydra creates its log folder (``runs/<name>/.hydra/...``) before the task runs, and a multirun
launches its jobs ("Launching 18 jobs") before any job sees its config. So
:func:`hydra_command <deploy.plumbing.commands.hydra_command>` first runs :func:`preflight`:

- :func:`flags_first`: Hydra's flags (``--cfg job``, ``--config-dir D``, ``-m``, ...) are moved in
  front of the overrides, so they work wherever they are placed;
- the config is composed once here (the command line's config groups, ``--config-dir``), and every
  ``key=value`` is checked against its default's type (:func:`check_override_types`: a word where
  a number, a list of numbers or true/false is expected);
- ``hydra/launcher=X`` whose plugin is missing names the ``pip install`` that adds it;
- the command's own ``check(cfg)`` (a function or ``"module:function"``) sees the composed config.

Each problem is a ValueError with one line naming the key, the value and what is expected (exit
code 2). A composition error (an unknown key, a missing group option) is left to Hydra's own
run, which reports it by name (commands.config_error). Torch-free, standard library + Hydra.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Sequence
from pathlib import Path

#: Hydra's flags that take a value (``hydra --help``)
FLAGS_WITH_VALUE = {"--cfg", "-c", "--package", "-p", "--config-path", "-cp", "--config-name",
                    "-cn", "--config-dir", "-cd", "--experimental-rerun", "--shell-completion",
                    "-sc"}
INFO_CHOICES = {"all", "config", "defaults", "defaults-tree", "plugins", "searchpath"}
NO_PREFLIGHT = {"--help", "-h", "--hydra-help", "--version", "--info", "-i",
                "--shell-completion", "-sc", "--experimental-rerun"}

#: launcher config -> (pip package, the project's extra or None)
LAUNCHER_PLUGINS = {"submitit": ("hydra-submitit-launcher", "slurm"),
                    "joblib": ("hydra-joblib-launcher", None),
                    "ray": ("hydra-ray-launcher", None),
                    "rq": ("hydra-rq-launcher", None)}


def split_argv(argv: Sequence[str]) -> tuple[list[str], list[str]]:
    """(Hydra's flags with their values, the overrides) of ``argv[1:]``."""
    flags: list[str] = []
    overrides: list[str] = []
    i = 1
    while i < len(argv):
        a = argv[i]
        if a.startswith("-") and not re.match(r"^-\d", a):
            flags.append(a)
            name = a.split("=", 1)[0]
            if "=" not in a and i + 1 < len(argv) and (
                    name in FLAGS_WITH_VALUE
                    or name in ("--info", "-i") and argv[i + 1] in INFO_CHOICES):
                flags.append(argv[i + 1])
                i += 1
        else:
            overrides.append(a)
        i += 1
    return flags, overrides


def flags_first(argv: Sequence[str]) -> list[str]:
    """``argv`` with Hydra's flags (and their values) before the overrides: argparse wants the
    overrides together, so ``name=x --cfg job lr=1`` would fail."""
    flags, overrides = split_argv(argv)
    return [argv[0], *flags, *overrides]


def flag_value(flags: Sequence[str], names: tuple[str, ...]) -> str | None:
    for i, a in enumerate(flags):
        name, eq, val = a.partition("=")
        if name in names:
            return val if eq else (flags[i + 1] if i + 1 < len(flags) else None)
    return None


def launcher_hint(text: str) -> str | None:
    """The one line for Hydra's "Could not load 'hydra/launcher/<plugin>'" (a launcher config
    whose plugin is not installed), with the pip command; None for any other error."""
    m = re.search(r"Could not load 'hydra/launcher/([A-Za-z0-9_]+)'", text)
    if not m:
        return None
    chosen = re.search(r"In 'hydra/launcher/([^']+)'", text)
    name = chosen.group(1) if chosen else m.group(1)
    plugin = m.group(1)
    pkg, extra = next((v for k, v in LAUNCHER_PLUGINS.items() if plugin.startswith(k)),
                      (f"the Hydra plugin providing {plugin}", None))
    also = f" (or pip install -e '.[{extra}]' in the project)" if extra else ""
    return (f"hydra/launcher={name}: its Hydra plugin is not installed ({plugin}): "
            f"pip install {pkg}{also}")


def _describe_expected(default: object) -> str | None:
    """What a value replacing ``default`` must be, when that can be told from its type."""
    if isinstance(default, bool):
        return "true or false"
    if isinstance(default, int):
        return "an integer"
    if isinstance(default, float):
        return "a number"
    if isinstance(default, list) and default and all(
            isinstance(x, int | float) and not isinstance(x, bool) for x in default):
        return "a list of numbers"
    return None


def check_override_types(defaults: object, overrides: Sequence[object]) -> None:
    """ValueError for the first ``key=value`` whose value is a word (a string) where its default
    (in the composed ``defaults``, a DictConfig) is a number, true/false or a list of numbers.

    A default that is an interpolation, null, a string or a mapping is not checked; a number
    default takes a list too (``image_size=[160,128]``).
    """
    from omegaconf import DictConfig, OmegaConf

    for o in overrides:
        if o.is_sweep_override() or o.is_delete() or o.package is not None:  # type: ignore[attr-defined]
            continue
        key = o.key_or_group  # type: ignore[attr-defined]
        head, _, leaf = key.rpartition(".")
        parent = OmegaConf.select(defaults, head, throw_on_resolution_failure=False) if head \
            else defaults
        if not isinstance(parent, DictConfig) or leaf not in parent \
                or OmegaConf.is_interpolation(parent, leaf):
            continue
        node = parent[leaf]
        default = OmegaConf.to_container(node) if OmegaConf.is_config(node) else node
        want = _describe_expected(default)
        if want is None:
            continue
        value = o.value()  # type: ignore[attr-defined]
        words = isinstance(value, str) or (
            want == "a list of numbers" and isinstance(value, list)
            and any(isinstance(x, str) or isinstance(x, bool) for x in value))
        if words:
            shown = default if not isinstance(default, bool) else str(default).lower()
            raise ValueError(f"{o.input_line}: expected {want} for {key} (default {shown})")  # type: ignore[attr-defined]


def _is_group(key: str, config_dirs: Sequence[Path]) -> bool:
    key = key.split("@")[0].lstrip("/")
    return "/" in key or any((d / key).is_dir() for d in config_dirs)


def preflight(config_dir: Path, config_name: str, argv: Sequence[str],
              check: Callable[[object], object] | None = None) -> None:
    """Compose the command line's config without running anything and check it (module doc).

    Raises ValueError (one line) for bad input; returns quietly when there is nothing to check
    or when the composition itself fails (Hydra's run then reports that error by name).
    """
    flags, args = split_argv(argv)
    if any(f.split("=")[0] in NO_PREFLIGHT for f in flags) or not args:
        return
    from hydra import compose, initialize_config_dir
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    try:
        parsed = OverridesParser.create().parse_overrides(list(args))
    except HydraException:
        return  # a malformed override: Hydra's run names it
    extra = flag_value(flags, ("--config-dir", "-cd"))
    dirs = [config_dir] + ([Path(extra).absolute()] if extra else [])
    groups, values = [], []
    for o in parsed:
        key = o.key_or_group
        if key.startswith("hydra/"):
            groups.append(o)   # the launcher and sweeper are config groups of Hydra's
        elif key == "hydra" or key.startswith("hydra."):
            continue
        elif _is_group(key, dirs) and not o.is_sweep_override():
            groups.append(o)
        elif not o.is_sweep_override():
            values.append(o)
    search = [f"hydra.searchpath=[file://{Path(extra).absolute()}]"] if extra else []
    hydra_groups = [o.input_line for o in groups if o.key_or_group.startswith("hydra/")]
    with initialize_config_dir(config_dir=str(config_dir), version_base="1.3"):
        try:
            if hydra_groups:  # a launcher without its plugin fails here, by name
                compose(config_name, overrides=search + hydra_groups, return_hydra_config=True)
            base = compose(config_name, overrides=search + [
                o.input_line for o in groups if not o.key_or_group.startswith("hydra/")])
        except (HydraException, OmegaConfBaseException) as e:
            hint = launcher_hint(f"{e} {e.__cause__ or ''}")
            if hint:
                raise ValueError(hint) from None
            return
        check_override_types(base, values)
        if check is None:
            return
        from hydra._internal.config_loader_impl import ConfigLoaderImpl

        try:
            ConfigLoaderImpl._apply_overrides_to_config(values, base)
        except (HydraException, OmegaConfBaseException):
            return
    check(base)
