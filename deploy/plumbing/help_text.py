"""``<command> --help``: every key of the composed config, its default and its one-line meaning.

The meanings are the comments beside the keys in configs/**/*.yaml (one home: the YAML), found by
the key's full name (the file's package, e.g. ``rig.`` for configs/rig/*.yaml, then the key's path
in the file), else by its longest tail of two names or more that names one key (a config mounted
elsewhere, e.g. ``/robot@rig.robot``). The header and footer are configs/common.yaml's ``hydra.help``.
"""

from __future__ import annotations

import re
from collections.abc import Iterator, Sequence
from pathlib import Path

from deploy.plumbing.config import CONFIG_DIR
from deploy.plumbing.preflight import flag_value, split_argv

_KEY = re.compile(r"""^(\s*)("[^"]*"|'[^']*'|[A-Za-z_][\w\-]*(?: [\w\-]+)*)\s*:(?=\s|$)(.*)$""")
_PACKAGE = re.compile(r"^#\s*@package\s+(\S+)")


def _comment(rest: str) -> str:
    """The comment of a YAML line's value part ('' when none); quotes are respected."""
    quote = None
    for i, ch in enumerate(rest):
        if quote:
            quote = None if ch == quote else quote
        elif ch in "'\"":
            quote = ch
        elif ch == "#" and (i == 0 or rest[i - 1].isspace()):
            return rest[i + 1:].strip()
    return ""


def file_comments(path: Path, package: str) -> dict[str, str]:
    """Dotted key (with ``package`` in front) -> the first line of its comment ('' when it has
    none), for one file."""
    out: dict[str, str] = {}
    stack: list[tuple[int, str]] = []
    for line in path.read_text(encoding="utf-8").splitlines():
        m_pkg = _PACKAGE.match(line.strip())
        if m_pkg:
            p = m_pkg.group(1)
            package = "" if p == "_global_" else p
            continue
        m = _KEY.match(line)
        if not m or line.lstrip().startswith(("#", "-")):
            continue
        indent, key, rest = len(m.group(1)), m.group(2).strip("'\""), m.group(3)
        while stack and stack[-1][0] >= indent:
            stack.pop()
        stack.append((indent, key))
        full = ".".join(([package] if package else []) + [k for _, k in stack])
        if _comment(rest) or full not in out:   # a key without a comment is known too ('')
            out[full] = out.get(full) or _comment(rest)
    return out


def all_comments(config_dirs: Sequence[Path], config_name: str,
                 chosen: Sequence[str] = ()) -> dict[str, str]:
    """Every file's comments; the command's own file first, then the group options it composed
    (``chosen``: "group/option"), then common.yaml, then the rest."""
    files: list[tuple[Path, str]] = []
    for d in config_dirs:
        for f in sorted(d.rglob("*.yaml")):
            rel = f.relative_to(d)
            files.append((f, ".".join(rel.parts[:-1])))
    first = [f"{config_name}.yaml", *(f"{c}.yaml" for c in chosen), "common.yaml"]
    rank = {name: i for i, name in enumerate(first)}

    def order(fp: tuple[Path, str]) -> int:
        rel = "/".join([*(fp[1].split(".") if fp[1] else []), fp[0].name])
        return rank.get(rel, len(first))

    files.sort(key=order)
    out: dict[str, str] = {}
    for f, pkg in files:
        for k, v in file_comments(f, pkg).items():
            if not out.get(k):
                out[k] = v
    return out


def meaning(key: str, comments: dict[str, str]) -> str:
    """The comment of ``key``: by its full name, else by the longest tail (two names or more)
    that names one key."""
    if key in comments:
        return comments[key]
    parts = key.split(".")
    for n in range(len(parts) - 1, 1, -1):
        tail = ".".join(parts[-n:])
        hits = {v for k, v in comments.items() if k == tail or k.endswith("." + tail)}
        if len(hits) == 1:
            return hits.pop()
        if hits:
            return ""  # ambiguous: better nothing than another key's meaning
    return ""


def _leaves(d: object, prefix: str = "") -> Iterator[tuple[str, object]]:
    if isinstance(d, dict) and d:
        for k, v in d.items():
            yield from _leaves(v, f"{prefix}.{k}" if prefix else str(k))
    else:
        yield prefix, d


def _show(v: object) -> str:
    if v is None:
        return "null"
    if isinstance(v, bool):
        return str(v).lower()
    return str(v)


def command_help(prog: str, config_name: str, argv: Sequence[str]) -> str:
    """The help text of a Hydra command for its command line ``argv`` (groups chosen there are
    shown with their keys)."""
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    flags, args = split_argv(argv)
    extra = flag_value(flags, ("--config-dir", "-cd"))
    dirs = [CONFIG_DIR] + ([Path(extra).absolute()] if extra else [])
    search = [f"hydra.searchpath=[file://{dirs[1]}]"] if extra else []
    groups = [a for a in args if "=" in a and not a.startswith("hydra") and "." not in a.split("=")[0]]
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3", job_name=prog):
        try:
            cfg = compose(config_name, overrides=search + groups, return_hydra_config=True)
        except Exception:  # a bad group on the help line: the command's own defaults
            cfg = compose(config_name, overrides=search, return_hydra_config=True)
    hydra_help = OmegaConf.to_container(cfg.hydra.help, resolve=True)
    body = OmegaConf.to_container(cfg, resolve=False)
    body.pop("hydra", None)
    choices = OmegaConf.to_container(cfg.hydra.runtime.choices)
    chosen = [f"{g.split('@')[0].lstrip('/')}/{o}" for g, o in choices.items()
              if isinstance(o, str) and not g.startswith("hydra")]
    comments = all_comments(dirs, config_name, chosen)
    rows = [(k, _show(v), meaning(k, comments)) for k, v in _leaves(body)]
    width = min(44, max(len(f"{k}: {v}") for k, v, _ in rows) + 2)
    lines = [f"{k}: {v}".ljust(width) + (f"# {m}" if m else "") for k, v, m in rows]
    group_lines = []
    for d in dirs:
        for g in sorted(p for p in d.iterdir() if p.is_dir() and p.name != "hydra"):
            opts = sorted(f.stem for f in g.glob("*.yaml"))
            if opts:
                group_lines.append(f"{g.name}: {', '.join(opts)}")
    return "\n".join([str(hydra_help.get("header", prog)), "",
                      "== Config groups (group=option; those in this command's defaults apply) ==",
                      *group_lines, "", "== Keys: default  # meaning ==", *lines, "",
                      str(hydra_help.get("footer", ""))])
