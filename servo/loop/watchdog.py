"""Watchdogs of the loop that look at the joints: a joint commanded to move that does not."""

from __future__ import annotations

from collections import deque

import numpy as np


class StallCheck:
    """Over a window of ``window_s``, a joint commanded with the same sign and at least
    ``min_qdot`` throughout, for a total of at least ``min_motion`` (rev or mm), that moved less
    than ``ratio`` of it is stalled (or at a limit). ``check`` returns the reason or ''."""

    def __init__(self, window_s: float, min_qdot: float, min_motion: float, ratio: float, dt: float):
        self.window_s, self.min_qdot, self.min_motion = window_s, min_qdot, min_motion
        self.ratio, self.dt = ratio, dt
        self.hist: deque = deque()

    def check(self, t: float, q: np.ndarray, last_qdot: np.ndarray) -> str:
        """Add the sample (t s, joints q, command sent since the previous sample)."""
        self.hist.append((t, np.asarray(q, dtype=float).copy(), np.asarray(last_qdot).copy()))
        while self.hist and self.hist[0][0] < t - self.window_s:
            self.hist.popleft()
        if len(self.hist) < 3 or self.hist[-1][0] - self.hist[0][0] < self.window_s - 1.5 * self.dt:
            return ""
        cmds = np.array([h[2] for h in list(self.hist)[1:]])
        moved = self.hist[-1][1] - self.hist[0][1]
        for i in range(cmds.shape[1]):
            c = cmds[:, i]
            if np.all(np.abs(c) >= self.min_qdot) and (np.all(c > 0) or np.all(c < 0)):
                expected = float(np.sum(c) * self.dt)
                if abs(expected) >= self.min_motion and abs(moved[i]) < self.ratio * abs(expected):
                    return (f"joint {i + 1} stalled (or at its limit): moved {moved[i]:.4f} of "
                            f"{expected:.4f} commanded in {self.window_s} s")
        return ""
