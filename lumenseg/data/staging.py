"""Imports are atomic: every case is written into a temporary sibling of the output, then moved in.

``@atomic_import`` wraps an importer whose argument ``out`` is the dataset folder: the importer
writes into ``<parent>/.<out>.import-XXXX/dataset`` instead (an archive is extracted in a hidden
folder inside it). At the end a new dataset is one rename; into an existing dataset each new case
folder is renamed in, then ``dataset.json`` is rewritten (atomic), so a failed or interrupted
import leaves the dataset as it was. A case that already exists is never replaced unless the
caller passes ``overwrite=True`` (``lumenseg-data import ... --overwrite``); the replaced
folders are removed only after the new ``dataset.json`` is written. The temporary folder is
removed on every exit path: errors, Ctrl-C, and SIGTERM/SIGHUP (turned into ``SystemExit`` with
128 + the signal number while the import runs). Only SIGKILL can leave it behind: a hidden
``.<out>.import-*`` folder beside the output, never inside it.
"""

from __future__ import annotations

import functools
import inspect
import os
import shutil
import signal
import tempfile
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

from lumenseg.data.format import (
    DATASET_JSON,
    DatasetError,
    check_meta,
    read_json,
    write_dataset_json,
)

_SIGNALS = (signal.SIGTERM, signal.SIGHUP)


@contextmanager
def signals_as_exit() -> Iterator[None]:
    """SIGTERM and SIGHUP raise SystemExit(128 + signum) inside the block (main thread only),
    so that ``finally`` clauses (temporary folders) run; the previous handlers come back after."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, _frame):
        raise SystemExit(128 + signum)

    old = {s: signal.signal(s, handler) for s in _SIGNALS}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


class ImportStage:
    """The temporary sibling folder of one import into ``out`` (see the module docstring)."""

    def __init__(self, out: Path, overwrite: bool = False) -> None:
        self.out = Path(out)
        if self.out.exists() and not self.out.is_dir():
            raise DatasetError(f"--out {self.out}: exists and is not a folder")
        self.overwrite = overwrite
        self.made = _topmost_missing(self.out.parent.absolute())  # removed again on a failure
        self.out.parent.mkdir(parents=True, exist_ok=True)
        self.dir = Path(tempfile.mkdtemp(prefix=f".{self.out.name}.import-", dir=self.out.parent))
        self.root = self.dir / "dataset"   # where the importer writes its cases (and extracts
        self.root.mkdir()                  # an archive, in a hidden folder of its own)

    def existing(self) -> tuple[dict, list[str]]:
        """(dataset.json of ``out`` or {}, its cases); DatasetError when it is broken."""
        path = self.out / DATASET_JSON
        if not path.exists():
            return {}, []
        meta = read_json(path, "dataset.json")
        check_meta(meta, path)
        return meta, list(meta["cases"])

    def commit(self) -> list[str]:
        """Move the staged cases into ``out`` and write its dataset.json; the new case names."""
        staged = read_json(self.root / DATASET_JSON, "dataset.json")
        new = list(staged.get("cases", []))
        old_meta, old_cases = self.existing()
        name = old_meta.get("name", self.out.name)
        source = old_meta.get("source", staged.get("source"))
        extra = {k: v for k, v in old_meta.items()
                 if k not in ("cases", "name", "format_version", "source")}
        clash = [c for c in new if c in old_cases or (self.out / c).exists()]
        if clash and not self.overwrite:
            raise DatasetError(f"{self.out}: case(s) {clash[:10]} already exist; nothing was "
                               "written (--overwrite replaces them)")
        cases = old_cases + [c for c in new if c not in old_cases]
        if not self.out.exists():
            write_dataset_json(self.root, name, cases, source=source, **extra)
            os.rename(self.root, self.out)
            return new
        replaced = self.dir / "replaced"
        replaced.mkdir()
        moved: list[str] = []
        aside: list[str] = []
        try:
            for c in new:
                if (self.out / c).exists():
                    os.rename(self.out / c, replaced / c)
                    aside.append(c)
                os.rename(self.root / c, self.out / c)
                moved.append(c)
            write_dataset_json(self.out, name, cases, source=source, **extra)
        except BaseException:
            for c in moved:  # put the dataset back as it was
                os.rename(self.out / c, self.root / c)
            for c in aside:
                os.rename(replaced / c, self.out / c)
            raise
        return new

    def remove(self, failed: bool = False) -> None:
        """Remove the temporary folder (and, after a failure, the parents of ``out`` this
        import created, when empty)."""
        shutil.rmtree(self.dir, ignore_errors=True)
        if failed and self.made is not None:
            d = self.out.parent.absolute()
            while True:
                try:
                    d.rmdir()
                except OSError:
                    break
                if d == self.made:
                    break
                d = d.parent


def _topmost_missing(folder: Path) -> Path | None:
    if folder.exists():
        return None
    while not folder.parent.exists():
        folder = folder.parent
    return folder


def atomic_import(fn: Callable[..., list[str]]) -> Callable[..., list[str]]:
    """Make an importer ``fn(..., out, ...) -> case names`` atomic (module docstring); the
    wrapper takes one more keyword, ``overwrite`` (bool, default False)."""
    sig = inspect.signature(fn)

    @functools.wraps(fn)
    def wrapper(*args, overwrite: bool = False, **kwargs) -> list[str]:
        bound = sig.bind(*args, **kwargs)
        bound.apply_defaults()
        with signals_as_exit():
            stage = ImportStage(Path(bound.arguments["out"]), overwrite)
            failed = True
            try:
                bound.arguments["out"] = stage.root
                written = fn(*bound.args, **bound.kwargs)
                stage.commit()
                failed = False
                return written
            finally:
                stage.remove(failed)

    return wrapper
