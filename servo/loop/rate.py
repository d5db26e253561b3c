"""Can the detector keep the loop's rate? Measured at start-up on a real-time rig (HIL bench,
hardware), on the first camera frames, before anything moves.

The loop's period is ``1 / loop.rate_hz`` s on the rig's clock; a detector whose update takes
longer than the period (its 90th percentile over ``n`` start-up frames, wall time scaled to the
rig's clock) would overrun every tick, so the run is refused as bad input (exit 2), naming the
measured latency and the highest rate it can keep. The simulated rig runs on simulated time and
models the camera latency itself (``rig.latency_s``): it is not checked.
"""

from __future__ import annotations

import time

import numpy as np

from servo.rigs.base import SimClock

#: Share of the period the detector may use (the rest: the rig's reads, the command, telemetry).
BUDGET = 0.8


def check_detector_rate(rig, detector, rate_hz: float, n: int = 10, timeout_s: float = 10.0) -> float | None:
    """Time ``detector.update`` on ``n`` fresh frames of ``rig`` (the motors are not commanded);
    return the p90 latency (s, on the rig's clock) or None on a simulated rig; ValueError when
    it exceeds BUDGET x the period. The detector is reset afterwards."""
    clock = rig.clock
    if isinstance(clock, SimClock):
        return None
    speed = float(getattr(clock, "speed", 1.0))  # HIL: bench seconds per wall second
    lat, last, t_end = [], None, time.monotonic() + timeout_s
    while len(lat) < n and time.monotonic() < t_end:
        t_frame, frame = rig.read_frame()
        if frame is None or t_frame == last:
            time.sleep(0.002)
            continue
        last = t_frame
        t0 = time.perf_counter()
        detector.update(frame)
        lat.append((time.perf_counter() - t0) * speed)
    if hasattr(detector, "reset"):
        detector.reset()
    if not lat:
        return None  # no frame yet: the loop's stale-frame watchdog decides
    p90 = float(np.percentile(lat, 90))
    period = 1.0 / float(rate_hz)
    if p90 > BUDGET * period:
        keep = BUDGET / p90
        raise ValueError(f"loop.rate_hz={rate_hz:g}: the detector takes {1000 * p90:.1f} ms per frame "
                         f"(p90 of {len(lat)} start-up frames) > {100 * BUDGET:.0f} % of the "
                         f"{1000 * period:.1f} ms period; use loop.rate_hz <= {keep:.1f} or a faster "
                         "runtime (backend=auto, INT8)")
    return p90
