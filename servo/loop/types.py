"""What the servo loop (servo.loop.servo_loop.ServoLoop) is given and returns: its settings (LoopConfig,
configs/servo.yaml ``loop``), its states (State) and a run's result (LoopResult). Light (no
controller, rig or telemetry code), for the modules that configure runs or read their outcome.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum

from deploy.plumbing.config import checked_keys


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

    rate_hz: float = 10.0            # control rate on the rig's clock (Hz)
    max_time_s: float = 400.0        # then on_timeout
    on_timeout: str = "abort"        # abort | done (the centring task ends on time)
    insertion: bool = True           # False: centre only (centring task)
    lost_frames: int = 3             # consecutive misses that make the lumen LOST
    lost_policy: str = "wait"        # wait | retract (stage backwards, slowly)
    lost_timeout_s: float = 5.0      # LOST for longer: ABORT
    retract_speed: float = 1.0       # mm/s
    retract_max_mm: float = 10.0     # at most this far back per loss
    stale_frame_s: float = 1.0       # newest frame older than this: ABORT (watchdog)
    stall_s: float = 1.5             # window of the stalled-motor check (s)
    stall_min_qdot: float = 0.003    # rev/s (mm/s for the stage) commanded throughout the window
    stall_min_motion: float = 0.01   # rev (mm): and at least this much motion commanded in it
    stall_ratio: float = 0.1         # moved less than this fraction of the commanded motion
    goal_mm: float | None = None     # DONE when the stage reaches it (rigs may define their goal)
    calibrate_only: bool = False     # DONE right after a successful calibration
    jacobian_update: dict = field(default_factory=dict)  # {enabled, method, alpha, ...}

    @classmethod
    def from_dict(cls, d: dict | None) -> LoopConfig:
        cfg = cls(**checked_keys(cls, d, "loop config"))
        if cfg.lost_policy not in ("wait", "retract"):
            raise ValueError(f"loop.lost_policy: expected wait or retract, got {cfg.lost_policy!r}")
        if cfg.on_timeout not in ("abort", "done"):
            raise ValueError(f"loop.on_timeout: expected abort or done, got {cfg.on_timeout!r}")
        if not cfg.rate_hz > 0:
            raise ValueError(f"loop.rate_hz must be > 0, got {cfg.rate_hz}")
        return cfg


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


