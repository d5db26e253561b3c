"""SIGTERM, SIGHUP and SIGINT all request the same stop: the servo loop sees the request at its
next tick (or when it returns from a blocking call), commands zero velocity first, then ends in
ABORT with the signal's name, flushes telemetry and writes summary.json; the command exits 3.

The handler only records the signal (it never raises inside a serial write or a render), so
the stop path runs in the loop's own code. A request stays set for the rest of the process: the
experiments' later trials abort at once instead of moving the robot again.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager

STOP_SIGNALS = tuple(s for s in (getattr(signal, n, None) for n in ("SIGTERM", "SIGHUP", "SIGINT"))
                     if s is not None)

_received: list[str] = []
_installed = False


def _handler(signum, frame) -> None:  # the signal module's signature
    _received.append(signal.Signals(signum).name)


def stop_requested() -> str | None:
    """The name of the first stop signal received (e.g. 'SIGTERM'), or None."""
    return _received[0] if _received else None


def request_stop(name: str) -> None:
    """Request the same stop as a signal, from code (the live view's STOP button): ``name`` is
    what the loop's ABORT reason and telemetry show."""
    _received.append(str(name))


def reset() -> None:
    """Forget received signals (tests; a new run in the same process)."""
    _received.clear()


@contextmanager
def stop_signals() -> Iterator[None]:
    """Route the stop signals to :func:`stop_requested` while the block runs (main thread only;
    elsewhere, and when already installed, it does nothing). Old handlers are restored after."""
    global _installed
    if _installed or threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {s: signal.getsignal(s) for s in STOP_SIGNALS}
    for s in STOP_SIGNALS:
        signal.signal(s, _handler)
    _installed = True
    try:
        yield
    finally:
        _installed = False
        for s, h in old.items():
            signal.signal(s, h if h is not None else signal.SIG_DFL)
