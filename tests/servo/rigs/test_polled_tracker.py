"""The rig's tracker record is timed by the tracker's frames, not by the poll that saw them
(issue 27, the sim-vs-HIL comparison: HIL records had 20/30 ms intervals, fs read as 45 Hz)."""

import numpy as np

from servo.analysis.tracked_metrics import tracked_navigation_metrics
from servo.rigs.tracked import PolledTracker, frame_timed
from servo.rigs.tracker_record import registered_rows
from tests.helpers.rigs import HandClock

RATE = 40.0


class Device:
    """An EMTracker-like wrapper: a new frame every 1/40 s of ``clock``, the tip at ``speed``
    mm/s along z at the frame's time (0: at rest, every frame the same pose)."""

    def __init__(self, clock, speed_mm_s):
        self.clock, self.speed = clock, speed_mm_s

    def sample(self):
        n = int(np.floor(self.clock.t * RATE + 1e-9))
        return n, (np.array([0.0, 0.0, self.speed * n / RATE]), np.eye(3))

    def close(self):
        pass


def _log(speed_mm_s, seconds=4.0, poll_hz=100.0, phase_s=0.0007):
    """Poll by hand at ``poll_hz`` (the thread of the tracker is made to wait 1000 s)."""
    clock = HandClock()
    trk = PolledTracker(Device(clock, speed_mm_s), clock, poll_hz=1e-3, rate_hz=RATE)
    try:
        trk.start_log()
        for k in range(1, int(seconds * poll_hz) + 1):
            clock.t = k / poll_hz + phase_s
            trk._poll()
        return trk.stop_log()
    finally:
        trk.close()


def test_samples_are_timed_by_their_frames_and_kept_at_rest():
    rows = _log(0.0)
    t = np.array([r[0] for r in rows])
    # one sample per 40 Hz frame although every pose is the same (a clean record at rest)
    assert len(rows) == 160
    assert np.allclose(np.diff(t), 1.0 / RATE)
    # the earliest-seen sample sits at its poll time: within one poll period after its frame
    assert 0.0 <= t[0] - 1.0 / RATE * round(t[0] * RATE) < 0.01


def test_the_metric_pipeline_reads_the_tracker_rate_from_a_polled_record():
    rows = registered_rows(_log(2.0, seconds=20.0), 0.0, None)
    rec = {k: np.array([r[i] for r in rows]) for i, k in enumerate(("t", "x_trk", "y_trk", "z_trk",
                                                                   "x", "y", "z"))}
    m = tracked_navigation_metrics(rec, 20.0, np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 60.0]]), 2.0)
    assert abs(m["fs_hz"] - RATE) < 1e-6          # poll-timed: 1 / median(20, 30 ms) = 50 or 33 Hz
    sp = np.diff(rec["z"]) / np.diff(rec["t"])
    assert np.allclose(sp, 2.0)                   # a constant speed reads constant


def test_frame_timed_keeps_gaps_and_falls_back_to_poll_times():
    log = [(1.013, 10, 0.0, 0.0, 0.0), (1.061, 11, 0.0, 0.0, 1.0), (1.110, 13, 0.0, 0.0, 2.0)]
    t = [r[0] for r in frame_timed(log, RATE)]
    assert np.allclose(t, [1.013, 1.038, 1.088])   # frame 12 missed: a 50 ms gap, not 25
    assert [r[0] for r in frame_timed(log, None)] == [1.013, 1.061, 1.110]
    assert [r[0] for r in frame_timed([(2.0, None, 0, 0, 0)], RATE)] == [2.0]
    assert frame_timed([], RATE) == []
