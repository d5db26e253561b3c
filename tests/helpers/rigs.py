"""Test doubles of rigs: a linear toy rig (the lumen centre moves by a known Jacobian per motor
revolution) and fault injection around any rig (frame drops, a stalled motor, a failing link)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from servo.rigs.base import RigFault, SimClock


def backlash(out: np.ndarray, q: np.ndarray, play: float) -> np.ndarray:
    """Output of a play (dead band of width ``play``) driven by input q: moves only at the edges."""
    half = play / 2.0
    return np.clip(out, q - half, q + half)


class LinearRig:
    """Feature s = s0 + J (q_out - q0) px; a disk of ``radius_px`` at s is the lumen mask.

    ``drift_px_per_mm``: the centre drifts with the stage (a curved lumen) so insertion disturbs
    centring. ``play_rev``: backlash between motor encoder and cable. Joint units [rev, rev, mm].
    """

    def __init__(self, J: Sequence[Sequence[float]] = ((120.0, 10.0), (-15.0, 100.0)),
                 frame_wh: tuple[int, int] = (160, 120), s0: Sequence[float] | None = None,
                 radius_px: float = 10.0, drift_px_per_mm: Sequence[float] = (0.0, 0.0),
                 play_rev: float = 0.0, dt_phys: float = 0.01, goal_mm: float = 50.0,
                 qdot_max: Sequence[float] = (0.5, 0.5, 5.0)):
        self.J = np.asarray(J, dtype=float)
        self.frame_wh = (int(frame_wh[0]), int(frame_wh[1]))
        w, h = self.frame_wh
        self.c = np.array([(w - 1) / 2.0, (h - 1) / 2.0])
        self.s0 = self.c.copy() if s0 is None else np.asarray(s0, dtype=float)
        self.radius_px = float(radius_px)
        self.drift = np.asarray(drift_px_per_mm, dtype=float)
        self.play = float(play_rev)
        self.dt_phys = float(dt_phys)
        self.goal_mm = float(goal_mm)
        self.qdot_max = np.asarray(qdot_max, dtype=float)
        self.q = np.zeros(3)
        self.q_out = np.zeros(2)
        self.qdot = np.zeros(3)
        self.clock = SimClock(self._advance)
        self._mask: np.ndarray | None = None
        self._yy, self._xx = np.mgrid[0:h, 0:w]

    def feature(self) -> np.ndarray:
        """Current lumen centre (px), possibly outside the image."""
        return self.s0 + self.J @ self.q_out + self.drift * self.q[2]

    def _advance(self, t: float) -> None:
        while self.clock.t < t - 1e-12:
            dt = min(self.dt_phys, t - self.clock.t)
            self.q = self.q + np.clip(self.qdot, -self.qdot_max, self.qdot_max) * dt
            self.q_out = backlash(self.q_out, self.q[:2], self.play)
            self.clock.t += dt

    def read_frame(self) -> tuple[float, np.ndarray]:
        s = self.feature()
        self._mask = (((self._xx - s[0]) ** 2 + (self._yy - s[1]) ** 2)
                      <= self.radius_px**2).astype(np.uint8)
        frame = np.repeat((self._mask * 200 + 30)[:, :, None], 3, axis=2).astype(np.uint8)
        return self.clock.t, frame

    def ground_truth_mask(self) -> np.ndarray | None:
        return self._mask

    def command(self, qdot) -> None:
        self.qdot = np.asarray(qdot, dtype=float).reshape(3).copy()

    def joints(self) -> np.ndarray:
        return self.q.copy()

    def stop(self) -> None:
        self.qdot = np.zeros(3)

    def goal_reached(self) -> bool:
        return bool(self.q[2] >= self.goal_mm)

    def telemetry(self) -> dict:
        s = self.feature()
        return {"gt_x": float(s[0]), "gt_y": float(s[1])}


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


class HandClock:
    """A bench clock that moves only when a test sets ``t`` or sleeps on it (the interface of
    servo.rigs.base.ScaledClock: ``clock()``, ``now()``, ``sleep_until``, ``speed``), s."""

    speed = 1.0

    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t

    def now(self) -> float:
        return self.t

    def sleep_until(self, t: float) -> None:
        self.t = max(self.t, t)
