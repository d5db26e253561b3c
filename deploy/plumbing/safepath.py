"""A path named inside an export or a manifest must stay inside that export's folder.

``resolve_inside(root, name)`` joins a name written in a file (a COCO ``file_name``, a CVAT
stem, a manifest's ``checks[...].model``) to its root and resolves ``..`` and symbolic links;
a result outside the resolved root (``../../x.png``, an absolute path, a symlink pointing out of
the folder) is refused. Symbolic links that stay inside the root are followed. Standard library.
"""

from __future__ import annotations

import os
from pathlib import Path


class OutsideRoot(ValueError):
    """A path that leaves its root; the message names the file it was read from and the path."""


def is_inside(path: str | os.PathLike, root: str | os.PathLike) -> bool:
    """True when ``path`` (resolved: ``..`` and symlinks) lies in or under resolved ``root``."""
    p, r = Path(path).resolve(), Path(root).resolve()
    return p == r or r in p.parents


def resolve_inside(root: str | os.PathLike, name: str, where: str,
                   error: type[ValueError] = OutsideRoot) -> Path:
    """``root / name`` resolved, or ``error`` (a ValueError subclass) naming ``where`` (the file
    that names the path) and ``name`` when it leaves ``root``."""
    if not isinstance(name, str) or not name or "\x00" in name:
        raise error(f"{where}: path {name!r} must be a non-empty string")
    r = Path(root).resolve()
    p = (r / name).resolve()
    if p != r and r not in p.parents:
        raise error(f"{where}: path {name!r} resolves to {p}, outside {r} (paths in an export "
                    "must stay inside its folder; symbolic links out of it are refused too)")
    return p
