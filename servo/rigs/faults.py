"""Fault injection around any rig: frame drops, a stalled motor, a link that fails."""

from __future__ import annotations

import numpy as np

from servo.rigs.base import RigFault


class FaultyRig:
    """Wraps a rig. ``drop_prob``: a read returns the previous frame (same timestamp);
    ``drop_after_s``: from then on no new frames at all; ``stall_motor``: that joint ignores its
    command; ``fail_after_s``: command() raises RigFault (link closed) from then on."""

    def __init__(self, rig, drop_prob: float = 0.0, drop_after_s: float | None = None,
                 stall_motor: int | None = None, fail_after_s: float | None = None, seed: int = 0):
        self.rig = rig
        self.clock = rig.clock
        self.frame_wh = rig.frame_wh
        self.drop_prob = float(drop_prob)
        self.drop_after_s = drop_after_s
        self.stall_motor = stall_motor
        self.fail_after_s = fail_after_s
        self.rng = np.random.default_rng(seed)
        self._last: tuple[float, np.ndarray] | None = None
        self.stopped = False

    def __getattr__(self, name):  # optional methods (ground_truth_mask, tip_pose, ...) pass through
        return getattr(self.rig, name)

    def read_frame(self):
        t = self.clock.now()
        dropped = self._last is not None and (
            self.rng.random() < self.drop_prob
            or (self.drop_after_s is not None and t >= self.drop_after_s))
        if not dropped:
            self._last = self.rig.read_frame()
        return self._last

    def command(self, qdot) -> None:
        if self.fail_after_s is not None and self.clock.now() >= self.fail_after_s:
            self.rig.stop()  # the firmware watchdog of a real controller would do this
            raise RigFault("serial link closed (injected)")
        q = np.asarray(qdot, dtype=float).copy()
        if self.stall_motor is not None:
            q[self.stall_motor] = 0.0
        self.stopped = False
        self.rig.command(q)

    def joints(self):
        return self.rig.joints()

    def stop(self) -> None:
        self.stopped = True
        self.rig.stop()
