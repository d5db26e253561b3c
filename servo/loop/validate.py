"""Every numeric servo setting checked (type, finite, sign, range) before a rig is opened.

One table per config section: key -> (lower bound, upper bound, lower bound excluded, integer).
A value that breaks it is bad input: ValueError naming the key, the value and what was expected
(exit code 2). Keys not in a table (strings, flags, fields other modules add) are not checked
here. ``check_servo_config`` checks a whole ``lumenseg-servo`` config mapping; the dataclass
checks are also applied by ``ServoLoop`` itself, so the Python API cannot bypass them.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import fields, is_dataclass

from deploy.plumbing.config import plain_config

INF = math.inf

#: (lo, hi, lo excluded, integer)
CONTROLLER = {
    "gain": (0.0, INF, True, False),               # 1/s
    "gain_xy": (0.0, INF, True, False),            # each of (gx, gy), 1/s
    "delta_px": (0.0, INF, True, False),
    "delta_c_ratio": (0.0, 1.0, True, False),
    "qdot_step": (0.0, INF, False, False),         # mm/s
    "qdot_max": (0.0, INF, True, False),           # each of (rev/s, rev/s, mm/s)
    "smoothing_tau_s": (0.0, INF, False, False),
    "continuity_tau_s": (0.0, INF, False, False),
    "pinv_sigma_min": (0.0, INF, False, False),
    "pinv_damping": (0.0, INF, False, False),
    "min_area": (0.0, 1.0, False, False),
    "max_area": (0.0, 1.0, True, False),
}
LOOP = {
    "rate_hz": (0.0, 1000.0, True, False),
    "max_time_s": (0.0, INF, True, False),
    "lost_frames": (1, INF, False, True),
    "lost_timeout_s": (0.0, INF, True, False),
    "retract_speed": (0.0, INF, False, False),
    "retract_max_mm": (0.0, INF, False, False),
    "stale_frame_s": (0.0, INF, True, False),
    "stall_s": (0.0, INF, True, False),
    "stall_min_qdot": (0.0, INF, False, False),
    "stall_min_motion": (0.0, INF, False, False),
    "stall_ratio": (0.0, 1.0, False, False),
    "goal_mm": (-INF, INF, False, False),          # or null
}
CALIBRATION = {
    "step_rev": (0.0, INF, True, False),
    "backlash_rev": (0.0, INF, False, False),
    "speed_rev_s": (0.0, INF, True, False),
    "settle_s": (0.0, INF, False, False),
    "n_avg": (1, INF, False, True),
    "noise_k": (0.0, INF, False, False),
    "min_motion_px": (0.0, INF, False, False),
    "retries": (0, INF, False, True),
    "max_cond": (1.0, INF, False, False),
    "move_tol_rev": (0.0, INF, True, False),
    "move_timeout_s": (0.0, INF, True, False),
    "max_missing": (1, INF, False, True),
}
JACOBIAN_UPDATE = {
    "alpha": (0.0, 1.0, True, False),
    "forgetting": (0.0, 1.0, True, False),
    "min_dq_rev": (0.0, INF, False, False),
    "max_cond": (1.0, INF, False, False),
    "p0": (0.0, INF, True, False),
}
SIM_RIG = {
    "dt_phys_s": (0.0, 1.0, True, False),
    "latency_s": (0.0, INF, False, False),
    "pixel_noise_std": (0.0, INF, False, False),
    "drop_prob": (0.0, 1.0, False, False),
    "goal_mm": (0.0, INF, True, False),
    "oracle_noise_px": (0.0, INF, False, False),
    "tracker_hz": (0.0, INF, True, False),         # Hz
    "tracker_noise_mm": (0.0, INF, False, False),  # mm per axis (0: a clean record)
}
#: rig.robot (sim, hil): the stage drive (servo.world.robot; the rest: RobotParams.from_dict)
ROBOT = {
    "stage_kp": (0.0, INF, True, False),               # 1/s
    "stage_feedforward": (0.0, 1.0, False, False),
    "stage_bandwidth_hz": (0.0, INF, True, False),     # below 1 / (2 pi substep_s): RobotParams
    "stage_damping": (0.0, INF, True, False),
    "stage_max_accel_mm_s2": (0.0, INF, True, False),
    "stage_max_speed_mm_s": (0.0, INF, True, False),
}
#: rig.tracker (hil, hardware)
TRACKER = {
    "rate_hz": (0.0, INF, True, False),
    "noise_mm": (0.0, INF, False, False),
}
#: tracker_metrics (every rig); lowpass_hz also below the record's Nyquist rate
TRACKER_METRICS = {"lowpass_hz": (0.0, INF, True, False)}
MOTORS = {
    "baudrate": (1, INF, False, True),
    "timeout_s": (0.0, 10.0, True, False),
    "watchdog_ms": (50, 60000, False, True),
    "link_timeout_s": (0.0, 60.0, True, False),
}
TOP = {"threads": (1, 1024, False, True), "seed": (-INF, INF, False, True)}


def _fmt(x: float) -> str:
    return "inf" if x == INF else f"{x:g}"


def check_number(key: str, value: object, spec: tuple) -> float:
    """``value`` as a float within ``spec`` = (lo, hi, lo excluded, integer); else ValueError."""
    lo, hi, lo_open, integer = spec
    want = "an integer" if integer else "a number"
    if isinstance(value, bool) or isinstance(value, str | bytes) or value is None:
        raise ValueError(f"{key}={value!r}: expected {want}")
    try:
        x = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ValueError(f"{key}={value!r}: expected {want}") from None
    if not math.isfinite(x):
        raise ValueError(f"{key}={value!r}: expected a finite {want.split()[-1]}")
    if integer and x != int(x):
        raise ValueError(f"{key}={value!r}: expected an integer")
    if (x <= lo if lo_open else x < lo) or x > hi:
        rng = f"{'(' if lo_open else '['}{_fmt(lo)}, {_fmt(hi)}]"
        raise ValueError(f"{key}={value!r}: expected a value in {rng}")
    return x


def check_section(section: str, values: Mapping | object | None, table: Mapping) -> None:
    """Check the keys of ``table`` present in ``values`` (a mapping or a dataclass)."""
    if values is None:
        return
    if is_dataclass(values):
        values = {f.name: getattr(values, f.name) for f in fields(values)}
    if not isinstance(values, Mapping):
        raise ValueError(f"{section}: expected a mapping of settings, got {values!r}")
    for key, spec in table.items():
        if key not in values or values[key] is None:
            continue
        v = values[key]
        name = f"{section}.{key}" if section else key
        if isinstance(v, Sequence) and not isinstance(v, str | bytes):
            if len(v) == 0:
                raise ValueError(f"{name}={list(v)!r}: expected numbers")
            for i, x in enumerate(v):
                check_number(f"{name}[{i}]", x, spec)
        else:
            check_number(name, v, spec)


def check_dataclasses(control=None, loop=None, calibration=None) -> None:
    """The ControlConfig / LoopConfig / CalibrationConfig checks (used by ServoLoop)."""
    check_section("controller", control, CONTROLLER)
    if control is not None:
        qm = getattr(control, "qdot_max", None)
        if qm is not None and len(qm) != 3:
            raise ValueError(f"controller.qdot_max={list(qm)!r}: expected 3 values "
                             "[rev/s, rev/s, mm/s]")
        if control.min_area >= control.max_area:
            raise ValueError(f"controller.min_area={control.min_area} must be below "
                             f"controller.max_area={control.max_area}")
    check_section("loop", loop, LOOP)
    if loop is not None:
        check_section("loop.jacobian_update", loop.jacobian_update, JACOBIAN_UPDATE)
    check_section("calibration", calibration, CALIBRATION)


def check_servo_config(cfg: Mapping) -> None:
    """Check a whole ``lumenseg-servo`` config before any device is opened (ValueError)."""
    from servo.control.jacobian import CalibrationConfig
    from servo.control.law import split_controller
    from servo.loop.types import LoopConfig

    cfg = plain_config(cfg)
    check_section("controller", cfg["controller"], CONTROLLER)   # before any conversion
    check_section("loop", cfg.get("loop"), LOOP)
    ctrl, ju = split_controller(cfg["controller"])   # unknown keys / conversions name the key
    check_section("controller.jacobian_update", ju, JACOBIAN_UPDATE)
    loop = LoopConfig.from_dict({**dict(cfg.get("loop") or {}), "jacobian_update": {}})
    calib = CalibrationConfig.from_dict(cfg.get("calibration"))
    check_dataclasses(ctrl, loop, calib)
    check_section("", {k: cfg.get(k) for k in TOP}, TOP)
    J = cfg.get("J")
    if J is not None:
        try:
            rows = [list(r) for r in J]
        except TypeError:
            rows = []
        if len(rows) != 2 or any(len(r) != 2 for r in rows):
            raise ValueError(f"J={J!r}: expected [[j11, j12], [j21, j22]] (px/rev)")
        for r in rows:
            for x in r:
                if isinstance(x, bool | str) or not isinstance(x, int | float):
                    raise ValueError(f"J={J!r}: expected numbers, got {x!r}")
        # a non-finite J is a run-time abort (the loop's first tick), not bad input
    tta = cfg.get("tta") or "none"
    if tta != "none":
        from deploy.detector import TTA_FLIPS  # lazy: deploy.detector pulls the runtimes' code

        if tta not in TTA_FLIPS:
            raise ValueError(f"tta={tta!r}: expected one of {', '.join(TTA_FLIPS)}")
    if cfg.get("detector") == "onnx" and not cfg.get("model_path") and cfg.get("task") == "run":
        raise ValueError("detector=onnx needs model_path=PATH (an exported model.onnx or its folder)")
    rig = cfg.get("rig") or {}
    kind = rig.get("kind")
    if kind == "sim":
        check_section("rig", rig, SIM_RIG)
    elif kind in ("hardware", "hil"):
        check_section("rig.motors", rig.get("motors"), MOTORS)
        check_section("rig.tracker", rig.get("tracker"), TRACKER)
    if kind in ("sim", "hil"):
        check_section("rig.robot", rig.get("robot"), ROBOT)
    check_tracker_filter(cfg)


def check_tracker_filter(cfg: Mapping) -> None:
    """tracker_metrics.lowpass_hz: > 0 (or null) and below the Nyquist rate of the rig's tracker
    record (rig.tracker_hz on the sim, rig.tracker.rate_hz on the HIL bench and hardware)."""
    tm = cfg.get("tracker_metrics") or {}
    check_section("tracker_metrics", tm, TRACKER_METRICS)
    fc = tm.get("lowpass_hz")
    rig = cfg.get("rig") or {}
    key, rate = (("rig.tracker_hz", rig.get("tracker_hz")) if rig.get("kind") == "sim"
                 else ("rig.tracker.rate_hz", (rig.get("tracker") or {}).get("rate_hz")))
    if fc is None or rate is None:
        return
    if not float(fc) < float(rate) / 2.0:
        raise ValueError(f"tracker_metrics.lowpass_hz={fc!r}: expected a cut-off below the "
                         f"Nyquist rate {float(rate) / 2.0:g} Hz of the tracker record "
                         f"({key}={rate!r})")
