"""File and JSON output, atomic: a temporary file in the target's folder, then ``os.replace``.

The one implementation for the whole project (lumenseg, servo and the benchmarks import it from
here; deploy is the torch-free bottom layer, docs/contracts.md "Layering"): an interrupted write
never leaves a half file and never corrupts what was there before. Files are made readable by
others (0644), unlike mkstemp's 0600. JSON keys are sorted unless the caller asks for its own
order (``sort_keys=False``: servo's results, registration and run summaries).
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


@contextmanager
def atomic_path(path: str | os.PathLike, suffix: str = "") -> Iterator[Path]:
    """Yield a temporary path next to ``path``; on success it is renamed to ``path``.

    ``suffix`` keeps an extension libraries look at (``.png`` for cv2.imwrite/savefig).
    On an exception the temporary file is removed and ``path`` is left untouched.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix, dir=path.parent)
    os.close(fd)
    os.chmod(tmp, 0o644)
    try:
        yield Path(tmp)
        os.replace(tmp, path)
    finally:
        Path(tmp).unlink(missing_ok=True)


def write_text_atomic(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` to ``path`` atomically (creating the parent folder)."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)
    return Path(path)


def _json_default(o: object) -> object:
    try:
        import numpy as np

        if isinstance(o, np.generic):
            return o.item()
        if isinstance(o, np.ndarray):
            return o.tolist()
    except ImportError:  # pragma: no cover
        pass
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def write_json_atomic(path: str | os.PathLike, obj: object, sort_keys: bool = True) -> Path:
    """Write ``obj`` as indented JSON atomically (numpy scalars/arrays and paths converted);
    keys sorted (the same object, the same bytes) unless ``sort_keys=False`` (insertion order)."""
    text = json.dumps(obj, indent=2, sort_keys=sort_keys, default=_json_default) + "\n"
    return write_text_atomic(path, text)
