"""One mapping from exceptions to exit codes and one-line messages for every lumenseg command.

Exit codes (docs/contracts.md, "Exit codes"): 0 done; 1 failed while running (a bug, a fault,
the disk filling up); 2 bad input (file, key, value, a run folder locked by another run), found
before anything was changed. Tracebacks are not shown for these; set LUMENSEG_TRACEBACK=1 to see
them.
"""

from __future__ import annotations

import os
import sys
import traceback
from collections.abc import Callable
from pathlib import Path

BAD_INPUT, FAILED = 2, 1


def one_line(e: BaseException) -> str:
    """The message of ``e`` on one line (a DataLoader worker's embedded traceback reduced to
    its last line, which names the original error)."""
    text = str(e).strip() or type(e).__name__
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    if len(lines) > 1 and "Traceback" in text:
        return f"{lines[0]} {lines[-1]}"
    return " ".join(lines)


def classify(e: BaseException) -> tuple[int, str]:
    """(exit code, one-line message) for an exception raised by a command."""
    if isinstance(e, (ValueError, FileNotFoundError, NotADirectoryError)):
        return BAD_INPUT, one_line(e)
    if isinstance(e, PermissionError):
        return BAD_INPUT, f"{e.filename}: permission denied (cannot write there)"
    if isinstance(e, OSError):
        where = f"{e.filename}: " if e.filename else ""
        return FAILED, f"{where}{e.strerror or one_line(e)}"
    msg = one_line(e)
    if isinstance(e, RuntimeError) and ("unexpected pos" in msg or "file write failed" in msg):
        return FAILED, f"writing a file failed (disk full?): {msg}"
    return FAILED, f"{type(e).__name__}: {msg}"


def run_command(prog: str, fn: Callable[..., object], *args: object) -> int:
    """Call ``fn(*args)``; 0 on success, else print ``<prog>: error: <message>`` and return the
    exit code of :func:`classify`. KeyboardInterrupt/SystemExit pass through."""
    try:
        fn(*args)
        return 0
    except Exception as e:  # noqa: BLE001 - every failure becomes one line and an exit code
        code, msg = classify(e)
        if os.environ.get("LUMENSEG_TRACEBACK"):
            traceback.print_exc()
        if "worker" in str(e).lower() and "DataLoader" in str(e):
            msg = f"a DataLoader worker failed: {msg}"
        print(f"{prog}: error: {msg}", file=sys.stderr, flush=True)
        return code


def check_runs_dir_arg(prog: str, argv: list[str], key: str = "runs_dir",
                       default: str = "runs") -> None:
    """Exit 2 with one line when the ``runs_dir=`` of the command line cannot be written.

    Hydra creates its log folder under runs_dir before our code runs, and reports a failure
    there as a traceback; this check runs first. The nearest existing ancestor must be a
    writable folder.
    """
    val = default
    for a in argv[1:]:
        k, sep, v = a.partition("=")
        if sep and k.lstrip("+") == key:
            val = v
    p = Path(val).absolute()
    while not p.exists() and p != p.parent:
        p = p.parent
    why = ""
    if not p.is_dir():
        why = f"{p} is not a folder"
    elif not os.access(p, os.W_OK | os.X_OK):
        why = f"{p} is not writable"
    if why:
        print(f"{prog}: error: {key}={val}: cannot create the run folder there ({why})",
              file=sys.stderr, flush=True)
        raise SystemExit(BAD_INPUT)
