"""What the servo loop (servo.loop.servo_loop.ServoLoop) is given and returns: its settings (LoopConfig,
configs/servo.yaml ``loop``), its states (State) and a run's result (LoopResult). Light (no
controller, rig or telemetry code), for the modules that configure runs or read their outcome.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum

from deploy.plumbing.settings import INF, bounded, check_fields, check_section, settings_from_dict

#: Bounds of ``loop.jacobian_update`` (a mapping handed to servo.control.jacobian.OnlineJacobian).
JACOBIAN_UPDATE = {
    "alpha": (0.0, 1.0, True, False),
    "forgetting": (0.0, 1.0, True, False),
    "min_dq_rev": (0.0, INF, False, False),
    "max_cond": (1.0, INF, False, False),
    "p0": (0.0, INF, True, False),
}


class State(str, Enum):
    CALIBRATE = "CALIBRATE"
    CENTER = "CENTER"
    ADVANCE = "ADVANCE"
    LOST = "LOST"
    DONE = "DONE"
    ABORT = "ABORT"


@dataclass
class LoopConfig:
    """The loop's settings; the defaults are configs/servo.yaml ``loop`` (tests/test_defaults.py)."""

    rate_hz: float = bounded(10.0, 0.0, 1000.0, lo_open=True)            # control rate on the rig's clock (Hz)
    max_time_s: float = bounded(400.0, 0.0, lo_open=True)        # then on_timeout
    on_timeout: str = bounded("abort", choices=("abort", "done"))        # abort | done (the centring task ends on time)
    insertion: bool = True           # False: centre only (centring task)
    lost_s: float = bounded(0.3, 0.0, lo_open=True)             # consecutive misses this long (s; 3 ticks at 10 Hz) make the lumen LOST
    lost_policy: str = bounded("wait", choices=("wait", "retract"))        # wait | retract (stage backwards, slowly)
    lost_timeout_s: float = bounded(5.0, 0.0, lo_open=True)      # LOST for longer: ABORT
    retract_speed: float = bounded(1.0, 0.0)       # mm/s
    retract_max_mm: float = bounded(10.0, 0.0)     # at most this far back per loss
    stale_frame_s: float = bounded(1.0, 0.0, lo_open=True)       # newest frame older than this: ABORT (watchdog)
    stall_s: float = bounded(1.5, 0.0, lo_open=True)             # window of the stalled-motor check (s)
    stall_min_qdot: float = bounded(0.003, 0.0)    # rev/s (mm/s for the stage) commanded throughout the window
    stall_min_motion: float = bounded(0.01, 0.0)   # rev (mm): and at least this much motion commanded in it
    stall_ratio: float = bounded(0.1, 0.0, 1.0)         # moved less than this fraction of the commanded motion
    goal_mm: float | None = bounded(None)     # DONE when the stage reaches it (rigs may define their goal)
    calibrate_only: bool = False     # DONE right after a successful calibration
    jacobian_update: dict = field(default_factory=dict)  # {enabled, method, alpha, ...}

    @classmethod
    def from_dict(cls, d: dict | None) -> LoopConfig:
        return settings_from_dict(cls, d, "loop")

    def __post_init__(self) -> None:
        check_fields(self, "loop")
        check_section("loop.jacobian_update", self.jacobian_update, JACOBIAN_UPDATE)

    def lost_ticks(self) -> int:
        """``lost_s`` in ticks of the loop (at least 1; 3 at 10 Hz)."""
        return max(1, round(self.lost_s * self.rate_hz))


@dataclass
class LoopResult:
    state: State
    reason: str
    t_end: float
    steps: int
    J: list | None
    calibration: dict | None
    telemetry: str
    time_in_state: dict
    jacobian_updates: int = 0
    error: str | None = None
    signal: str | None = None        # the stop signal that ended the run (SIGTERM, ...)

    def to_dict(self) -> dict:
        d = dict(self.__dict__)
        d["state"] = self.state.value
        return d


