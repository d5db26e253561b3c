"""One writer per output folder: an advisory ``fcntl.flock`` on ``<folder>/.lock``.

The lock is held for the life of the run (the kernel drops it when the process dies, even on
kill -9). The file holds the holder's pid, host and start time, so a second writer can name it;
it is emptied (never deleted: deleting would let two processes lock two different inodes) on a
clean release. A non-empty file whose lock is free was left by a process that died: it is taken
over with a warning. Locks are re-entrant within a process (ablate -> train on the same folder).

Torch-free, so training, CV, evaluation, export and servo all use this one implementation.
"""

from __future__ import annotations

import fcntl
import json
import os
import socket
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

LOCK_NAME = ".lock"

_held: dict[str, list] = {}   # realpath of the lock file -> [fd, depth] (this process)
_guard = threading.Lock()


class LockHeld(ValueError):
    """Another live process holds the folder's lock (bad input: exit code 2)."""


def _describe(text: str) -> str:
    try:
        d = json.loads(text)
        return f"pid {d.get('pid')} on host {d.get('host')} (started {d.get('started')})"
    except (ValueError, AttributeError):
        return f"an unknown holder ({text.strip()[:80]!r})" if text.strip() else "an unknown holder"


def _read(fd: int) -> str:
    os.lseek(fd, 0, os.SEEK_SET)
    return os.read(fd, 4096).decode("utf-8", "replace")


def acquire(folder: str | os.PathLike, what: str = "run") -> Path:
    """Lock ``folder`` (created if needed) for this process or raise LockHeld naming the holder.

    Pair every call with :func:`release`; prefer the :func:`run_lock` context manager.
    """
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / LOCK_NAME
        key = os.path.realpath(path)
        with _guard:
            if key in _held:
                _held[key][1] += 1
                return path
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as e:
        raise LockHeld(f"{folder}: cannot create the {what} folder's lock file "
                       f"({e.strerror or e}); check runs_dir / out= is writable") from e
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        holder = _describe(_read(fd))
        os.close(fd)
        raise LockHeld(f"{folder}: this {what} folder is in use by {holder}; wait for it to "
                       f"finish, stop it, or use another name=/out=") from None
    old = _read(fd)
    if old.strip():
        print(f"warning: {folder}: taking over a stale lock left by {_describe(old)}, "
              f"which is no longer running", file=sys.stderr, flush=True)
    info = {"pid": os.getpid(), "host": socket.gethostname(),
            "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "what": what}
    os.ftruncate(fd, 0)
    os.lseek(fd, 0, os.SEEK_SET)
    os.write(fd, (json.dumps(info) + "\n").encode())
    os.fsync(fd)
    with _guard:
        _held[key] = [fd, 1]
    return path


def release(folder: str | os.PathLike) -> None:
    """Undo one :func:`acquire` of ``folder``; the last one empties the file and unlocks."""
    key = os.path.realpath(Path(folder) / LOCK_NAME)
    with _guard:
        ent = _held.get(key)
        if ent is None:
            return
        ent[1] -= 1
        if ent[1] > 0:
            return
        del _held[key]
    fd = ent[0]
    try:
        os.ftruncate(fd, 0)
    except OSError:
        pass
    finally:
        fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)


def _first_missing(folder: Path) -> Path | None:
    """The topmost of ``folder`` and its ancestors that does not exist yet (None: it exists)."""
    folder = Path(os.path.abspath(folder))
    if folder.exists():
        return None
    top = folder
    while not top.parent.exists():
        top = top.parent
    return top


def _remove_if_only_lock(folder: Path, top: Path) -> None:
    """Remove ``folder`` (and its ancestors up to ``top``) when it holds nothing but an empty
    ``.lock``: what a run left that failed before writing anything."""
    folder = Path(os.path.abspath(folder))
    lock = folder / LOCK_NAME
    try:
        if [p.name for p in folder.iterdir()] != [LOCK_NAME] or lock.stat().st_size:
            return
        lock.unlink()
        d = folder
        while True:
            d.rmdir()  # only when empty (OSError otherwise: stop)
            if d == top or top not in d.parents:
                break
            d = d.parent
    except OSError:
        pass


@contextmanager
def run_lock(folder: str | os.PathLike, what: str = "run") -> Iterator[Path]:
    """``with run_lock(run_dir):`` hold the folder's lock for the block (see module docstring).

    When the block raises and the folder did not exist before, a folder holding nothing but the
    lock file is removed again (a run that fails on bad input leaves nothing). Removing the file
    of a released lock is safe here: acquiring never waits, so no process holds its inode."""
    top = _first_missing(Path(folder))
    path = acquire(folder, what)
    done = False
    try:
        yield path
        done = True
    finally:
        release(folder)
        if not done and top is not None and os.path.realpath(path) not in _held:
            _remove_if_only_lock(Path(folder), top)
