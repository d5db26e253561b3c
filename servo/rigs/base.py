"""The Rig protocol and clocks. Joint order: [motor 1 (rev), motor 2 (rev), stage (mm)]."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Protocol, runtime_checkable

import numpy as np


class RigFault(RuntimeError):
    """A rig can no longer be driven safely (link closed, device error); the loop aborts.
    One that reaches the command (a device that cannot be opened) is bad input."""

    exit_code = 2  # deploy/plumbing/commands.py


@runtime_checkable
class Clock(Protocol):
    """Time source of a rig (s). ``sleep_until`` advances a simulated world, or sleeps."""

    def now(self) -> float: ...

    def sleep_until(self, t: float) -> None: ...


class WallClock:
    """time.monotonic (s) with sleep; the hardware rig's clock."""

    def now(self) -> float:
        return time.monotonic()

    def sleep_until(self, t: float) -> None:
        dt = t - time.monotonic()
        if dt > 0:
            time.sleep(dt)


@runtime_checkable
class Rig(Protocol):
    """What the servo loop needs from a rig.

    - ``clock``: a Clock; the loop runs at a fixed rate on it.
    - ``frame_wh``: (width, height) px of the frames (width first, as OpenCV sizes; lumenseg's
      ``image_size`` is (H, W), numpy's order, and never means this).
    - ``read_frame() -> (t, frame_bgr)``: the newest frame and its capture time on ``clock`` (s);
      returning the same t again means no new frame arrived.
    - ``command(qdot)``: joint velocities [rev/s, rev/s, mm/s]; raises RigFault when the rig fails.
    - ``joints() -> q``: [rev, rev, mm] from the encoders.
    - ``stop()``: all motors to zero now (must not raise when the link is already gone).
    Optional: ``tip_pose() -> (p (3,) mm, R (3, 3))``, ``ground_truth_mask()``, ``telemetry()``
    (dict of extra columns), ``goal_reached() -> bool``, ``close()``.
    """

    clock: Clock
    frame_wh: tuple[int, int]

    def read_frame(self) -> tuple[float, np.ndarray]: ...

    def command(self, qdot: np.ndarray) -> None: ...

    def joints(self) -> np.ndarray: ...

    def stop(self) -> None: ...


class SimClock:
    """Simulated time (s); ``sleep_until`` calls ``advance(t)`` which steps the world to t."""

    def __init__(self, advance: Callable[[float], None]):
        self.t = 0.0
        self._advance = advance

    def now(self) -> float:
        return self.t

    def sleep_until(self, t: float) -> None:
        if t > self.t:
            self._advance(t)
            self.t = t
