"""loop.rate_hz against the detector's measured start-up latency (servo.loop.rate)."""

from __future__ import annotations

import time

import numpy as np
import pytest

from servo.loop.rate import check_detector_rate
from servo.rigs.base import SimClock, WallClock


class _Rig:
    def __init__(self, clock):
        self.clock, self.k, self.commands = clock, 0, 0

    def read_frame(self):
        self.k += 1
        return float(self.k), np.zeros((48, 64, 3), np.uint8)

    def command(self, qdot):  # never called by the check
        self.commands += 1


class _Det:
    def __init__(self, cost_s):
        self.cost_s, self.resets, self.calls = cost_s, 0, 0

    def update(self, frame):
        self.calls += 1
        time.sleep(self.cost_s)

    def reset(self):
        self.resets += 1


def test_a_rate_the_detector_cannot_keep_is_refused_naming_the_latency():
    rig, det = _Rig(WallClock()), _Det(0.03)
    with pytest.raises(ValueError, match=r"loop.rate_hz=30: the detector takes \d+\.\d ms per frame "
                                         r"\(p90 of 5 start-up frames\) > 80 % of the 33.3 ms period; "
                                         r"use loop.rate_hz <= \d+\.\d"):
        check_detector_rate(rig, det, 30.0, n=5)
    assert rig.commands == 0 and det.resets == 1   # nothing moved, the detector starts fresh


def test_a_rate_it_keeps_passes_and_the_sim_rig_is_not_timed():
    det = _Det(0.001)
    assert 0.0 < check_detector_rate(_Rig(WallClock()), det, 10.0, n=5) < 0.08
    det = _Det(0.2)
    assert check_detector_rate(_Rig(SimClock(lambda t: None)), det, 30.0) is None and det.calls == 0
