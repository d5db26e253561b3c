"""Every servo setting checked (type, finite, sign, range) before a rig is opened.

The controller, loop and calibration settings are dataclasses whose fields carry their bounds
(deploy.plumbing.settings): building them checks them, so the Python API cannot bypass it. The
simulated robot and its wall are the world's dataclasses (servo.world.robot, contact). The
sections that stay mappings (the rigs', the view's, a few top-level keys) have one table each
here: key -> (lower bound, upper bound, lower bound excluded, integer). A value that breaks a
bound is bad input: ValueError naming the key, the value and what was expected (exit code 2).
``check_servo_config`` checks a whole ``lumenseg-servo`` config mapping.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from deploy.detector import TTA_FLIPS
from deploy.plumbing.config import plain_config
from deploy.plumbing.settings import check_section
from servo.control.jacobian import CalibrationConfig
from servo.control.law import split_controller
from servo.loop.types import JACOBIAN_UPDATE, LoopConfig
from servo.rigs.hardware import check_hardware_config
from servo.world.contact import ContactParams
from servo.world.robot import RobotParams

INF = math.inf

#: (lo, hi, lo excluded, integer) of the config sections that are mappings, not dataclasses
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
VIEW = {"fps": (0.0, 1000.0, True, False), "port": (0, 65535, False, True)}


def check_servo_config(cfg: Mapping) -> None:
    """Check a whole ``lumenseg-servo`` config before any device is opened (ValueError)."""
    cfg = plain_config(cfg)
    _, ju = split_controller(cfg["controller"])   # each setting's type and bounds name the key
    check_section("controller.jacobian_update", ju, JACOBIAN_UPDATE)
    LoopConfig.from_dict({**dict(cfg.get("loop") or {}), "jacobian_update": {}})
    CalibrationConfig.from_dict(cfg.get("calibration"))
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
    check_view(cfg.get("view") or {})
    for key, allowed in (("backend", ("auto", "onnxruntime", "openvino")),
                         ("precision", ("auto", "fp32", "bf16", "int8"))):
        if str(cfg.get(key) or "auto") not in allowed:
            raise ValueError(f"{key}={cfg.get(key)!r}: expected one of {', '.join(allowed)}")
    tta = cfg.get("tta") or "none"
    if tta != "none":
        if tta not in TTA_FLIPS:
            raise ValueError(f"tta={tta!r}: expected one of {', '.join(TTA_FLIPS)}")
    if cfg.get("detector") == "onnx" and not cfg.get("model_path") and cfg.get("task") == "run":
        raise ValueError("detector=onnx needs model_path=PATH (an exported model.onnx or its folder)")
    rig = cfg.get("rig") or {}
    kind = rig.get("kind")
    if kind == "sim":
        check_section("rig", rig, SIM_RIG)
        ContactParams.from_dict((rig.get("phantom") or {}).get("wall"), "rig.phantom.wall")
    elif kind in ("hardware", "hil"):
        check_section("rig.motors", rig.get("motors"), MOTORS)
        check_section("rig.tracker", rig.get("tracker"), TRACKER)
    if kind in ("sim", "hil"):
        RobotParams.from_dict(rig.get("robot"), "rig.robot")
    if kind == "hardware":
        check_hardware_config(rig)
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


def check_view(view: Mapping) -> None:
    """``view``: video true|false|auto, live a boolean, host a non-empty string, fps and port."""
    check_section("view", {k: view[k] for k in VIEW if k in view}, VIEW)
    if view.get("video", "auto") not in (True, False, "auto"):
        raise ValueError(f"view.video={view.get('video')!r}: expected true, false or auto")
    if not isinstance(view.get("live", False), bool):
        raise ValueError(f"view.live={view.get('live')!r}: expected true or false")
    if view.get("live", False):
        try:
            import aiohttp  # noqa: F401  (the server; checked before the rig opens)
        except ImportError:
            raise ValueError("view.live=true needs aiohttp: pip install -e '.[live]'") from None
    host = view.get("host", "127.0.0.1")
    if not isinstance(host, str) or not host.strip():
        raise ValueError(f"view.host={host!r}: expected an address to bind (127.0.0.1 = this computer only)")
