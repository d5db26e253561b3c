"""The tracker on the rig: a thread that polls it (its own 40 Hz samples, logged per trial) and
the rig seen through it, registered to the mould frame (the navigation task's tip pose and goal
plane). Used by servo.experiments.rig.
"""

from __future__ import annotations

import threading

import numpy as np


class PolledTracker:
    """Owns a tracker wrapper (``pose()``) in a thread polling at ``poll_hz``; ``pose()`` returns the
    newest sample; between ``start_log()`` and ``stop_log()`` every new sample (t on ``clock``,
    position mm) is kept, i.e. the tracker's own rate (40 Hz), not the control rate.

    A wrapper with ``sample()`` (servo.rigs.ndi.EMTracker: the frame number with the pose) makes a
    new frame number a new sample (also where the pose repeats, as a clean record of a tip at
    rest does), and with ``rate_hz`` (rig.tracker.rate_hz) ``stop_log`` times the samples by
    their frame numbers: t = t_first + (frame - frame_first) / rate_hz, where t_first puts
    the earliest-seen sample at its poll time. Without it a sample's t is the poll that saw it
    (up to one poll period late: intervals of 20 and 30 ms for 40 Hz samples polled at
    100 Hz, whose median the metric pipeline would read as the sample rate)."""

    def __init__(self, inner, clock, poll_hz: float = 100.0, rate_hz: float | None = None):
        self.inner, self.clock, self.period = inner, clock, 1.0 / float(poll_hz)
        self.rate_hz = None if rate_hz is None else float(rate_hz)
        self.tool = getattr(inner, "tool", 0)
        self._lock = threading.Lock()
        self._latest = None
        self._frame: int | None = None
        self._log: list | None = None
        self._stop = threading.Event()
        self._poll()
        self.thread = threading.Thread(target=self._run, daemon=True, name="tracker")
        self.thread.start()

    def _poll(self) -> None:
        if hasattr(self.inner, "sample"):
            frame, pose = self.inner.sample()
        else:
            frame, pose = None, self.inner.pose()
        t = self.clock.now()
        with self._lock:
            if frame is not None:
                new = pose is not None and frame != self._frame
            else:
                new = pose is not None and (self._latest is None
                                            or not np.array_equal(pose[0], self._latest[0]))
            self._latest, self._frame = pose, frame
            if new and self._log is not None:
                self._log.append((t, frame, *np.asarray(pose[0], float).tolist()))

    def _run(self) -> None:
        while not self._stop.wait(self.period / max(getattr(self.clock, "speed", 1.0), 1.0)):
            try:
                self._poll()
            except Exception:
                with self._lock:
                    self._latest = None

    def pose(self):
        with self._lock:
            return self._latest

    def start_log(self) -> None:
        with self._lock:
            self._log = []

    def stop_log(self) -> list:
        """The samples since start_log: [(t s, x, y, z mm)], timed by their frame numbers where
        the wrapper gives them and ``rate_hz`` is set (see the class), else by the poll."""
        with self._lock:
            log, self._log = self._log or [], None
        return frame_timed(log, self.rate_hz)

    def close(self) -> None:
        self._stop.set()
        self.thread.join(timeout=1.0)
        self.inner.close()


def frame_timed(log: list, rate_hz: float | None) -> list[tuple]:
    """[(t, x, y, z)] of logged (t_poll s, frame number or None, x, y, z) samples: t from the
    frame numbers, t_first + (frame - frame_first) / rate_hz, with t_first the smallest
    t_poll - (frame - frame_first) / rate_hz (the sample seen soonest after it was taken);
    the poll times when a frame number or the rate is missing."""
    if not log:
        return []
    if rate_hz is None or any(e[1] is None for e in log):
        return [(e[0], *e[2:]) for e in log]
    f = np.asarray([e[1] for e in log], dtype=float)
    rel = (f - f[0]) / float(rate_hz)
    t_first = float(np.min(np.asarray([e[0] for e in log], dtype=float) - rel))
    return [(t_first + float(r), *e[2:]) for r, e in zip(rel, log, strict=True)]


class RegisteredRig:
    """A rig whose tip pose is the tracker's, registered to the mould frame; the goal is the
    registered goal plane z >= goal_mm. Raw tracker positions go to telemetry as trk_x/y/z."""

    def __init__(self, rig, entry: dict):
        self.rig, self.entry = rig, entry
        self.clock, self.frame_wh = rig.clock, rig.frame_wh
        self.R, self.t = np.asarray(entry["R"], float), np.asarray(entry["t"], float)
        self.goal_mm = float(entry["goal_mm"])

    def __getattr__(self, name):
        return getattr(self.rig, name)

    def read_frame(self):
        return self.rig.read_frame()

    def command(self, qdot) -> None:
        self.rig.command(qdot)

    def joints(self):
        return self.rig.joints()

    def stop(self) -> None:
        self.rig.stop()

    def _raw(self):
        tr = getattr(self.rig, "tracker", None)
        return None if tr is None else tr.pose()

    def tip_pose(self):
        pose = self._raw()
        if pose is None:
            return None
        return self.R @ np.asarray(pose[0], float) + self.t, self.R @ np.asarray(pose[1], float)

    def goal_reached(self) -> bool:
        p = self.tip_pose()
        return p is not None and float(p[0][2]) >= self.goal_mm

    def telemetry(self) -> dict:
        out = dict(self.rig.telemetry()) if hasattr(self.rig, "telemetry") else {}
        pose = self._raw()
        p = [None] * 3 if pose is None else [float(x) for x in pose[0]]
        out.update(trk_x=p[0], trk_y=p[1], trk_z=p[2])
        return out

