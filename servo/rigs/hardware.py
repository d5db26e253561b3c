"""The real rig: tip camera (OpenCV thread), motor controller (serial), optional EM tracker."""

from __future__ import annotations

import time

import numpy as np

from deploy.plumbing.config import check_keys
from servo.rigs.base import RigFault, WallClock
from servo.rigs.camera import CameraThread
from servo.rigs.motors import MotorLink
from servo.rigs.ndi import EMTracker

#: A link fault (no reply, late reply, garbage, bad checksum, error reply, bad encoders) that
#: lasts longer than this ends the run (RigFault -> ABORT); docs/real-rig.md.
LINK_TIMEOUT_S = 0.5
FPS_WINDOW_S = 1.0   # dry run: how long the camera's frame rate is measured (s)
#: joints() waits at most this long (s; and at most rig.motors.timeout_s) for the reply to its
#: encoder query: a controller that stops answering then still gets the stop request that
#: follows a failed query well before its watchdog trips (the query does not feed it).
QUERY_TIMEOUT_S = 0.05


class HardwareRig:
    """Rig protocol over real devices; joints() reads the encoders (a ``Q`` request) while the
    link is up, else it is the encoder readback of the last valid reply.

    Link faults: a request that fails commands zero velocity at once (a stop request is the
    retry), and every later command is replaced by a stop until a valid reply comes back; if
    none does within ``link_timeout_s`` (s, counted from the first failed request), command()
    raises RigFault and the loop aborts. The firmware watchdog is the last line of defence.
    """

    def __init__(self, camera: CameraThread, motors: MotorLink, tracker=None, goal_mm=None,
                 link_timeout_s: float = LINK_TIMEOUT_S):
        self.camera, self.motors, self.tracker = camera, motors, tracker
        self.clock = WallClock()
        self.frame_wh = camera.frame_wh
        self.goal_mm = goal_mm
        self.link_timeout_s = float(link_timeout_s)
        self.motors.max_errors = 0          # faults are handled here, by time
        self.link_fault_since: float | None = None
        self.link_faults = 0                # fault episodes so far
        self._q = motors.query()
        if not motors.last_ok:
            raise RigFault(f"motor controller at {motors.port}: {motors.last_error}")

    def read_frame(self) -> tuple[float, np.ndarray]:
        return self.camera.latest()

    def command(self, qdot) -> None:
        """Send ``qdot`` [rev/s, rev/s, mm/s], or zero while the link is in fault (see class)."""
        if self.link_fault_since is None:
            t = time.monotonic()
            self._q = self.motors.velocity(qdot)
            if self.motors.last_ok:
                return
            self.link_fault_since = t
            self.link_faults += 1
        self._stop_request()

    def _stop_request(self) -> None:
        self._q = self.motors.stop()
        if self.motors.last_ok:
            self.link_fault_since = None    # the link is back; the next command goes through
            return
        waited = time.monotonic() - self.link_fault_since
        if waited > self.link_timeout_s:
            raise RigFault(f"motor link not back within {self.link_timeout_s} s "
                           f"({waited:.2f} s): {self.motors.last_error}")

    def joints(self) -> np.ndarray:
        """The encoders now [rev, rev, mm]: a query (``Q``) while the link is up, because the
        reply to the last command is one control period old (issue 27: on the HIL bench the loop
        saw every motion 100 ms late, its calibration moves overshot and J_hat came out 7-42 %
        below the sim's). A failed query (no reply within QUERY_TIMEOUT_S, or a bad one) starts
        the link-fault path at once (a stop request, as a failed command does); then, and while
        the link is in fault, the last valid readback."""
        if self.link_fault_since is None:
            t = time.monotonic()
            q = self.motors.query(QUERY_TIMEOUT_S)
            if self.motors.last_ok:
                self._q = q
            else:
                self.link_fault_since = t
                self.link_faults += 1
                self._stop_request()
        return np.asarray(self._q, dtype=float).copy()

    def stop(self) -> None:
        try:
            self._q = self.motors.stop()
            if not self.motors.last_ok and self.link_fault_since is None:
                self._q = self.motors.stop()  # one retry; then the firmware watchdog stops them
        except RigFault:
            pass  # the link is gone: the firmware watchdog stops the motors

    def tip_pose(self):
        return None if self.tracker is None else self.tracker.pose()

    def goal_reached(self) -> bool:
        return self.goal_mm is not None and float(self._q[2]) >= float(self.goal_mm)

    def telemetry(self) -> dict:
        return {"flags": self.motors.flags, "link_fault": self.link_fault_since is not None}

    def close(self) -> None:
        self.stop()
        self.motors.close()
        self.camera.close()
        if self.tracker is not None:
            self.tracker.close()


#: The keys of the ``rig`` config of kind hardware (configs/rig/hardware.yaml, lab_example.yaml).
TOP_KEYS = ("kind", "camera", "motors", "tracker", "goal_mm", "oracle_noise_px")
CAMERA_KEYS = ("source", "width", "height", "fps", "fov")
MOTOR_KEYS = ("port", "baudrate", "timeout_s", "watchdog_ms", "link_timeout_s", "max_abs_rev",
              "stage_range_mm")
TRACKER_KEYS = ("enabled", "type", "serial_port", "ports_to_probe", "tool_files", "tool",
                "pointer_tool", "rate_hz")
TRACKER_TYPES = ("aurora", "polaris", "vega", "dummy")
FOV_KINDS = ("circle", "octagon")


def _number(key: str, v, lo: float, integer: bool = False, lo_open: bool = True) -> None:
    ok = isinstance(v, int | float) and not isinstance(v, bool) and (not integer or float(v).is_integer())
    if not ok or not np.isfinite(float(v)) or (float(v) <= lo if lo_open else float(v) < lo):
        want = "an integer" if integer else "a number"
        raise ValueError(f"{key}={v!r}: expected {want} {'>' if lo_open else '>='} {lo:g}")


def _text(key: str, v, allow_none: bool = False) -> None:
    if v is None and allow_none:
        return
    if not isinstance(v, str) or not v.strip():
        raise ValueError(f"{key}={v!r}: expected a device path or URL"
                         + (" (or null)" if allow_none else ""))


def check_hardware_config(rig: dict) -> None:
    """Check every key of a hardware ``rig`` config (ValueError naming ``rig.<key>``, the value and
    what is expected) without opening any device; the numeric ranges of rig.motors are
    servo.loop.validate's."""
    check_keys(rig, TOP_KEYS, "rig (kind hardware)")
    cam = check_keys(rig.get("camera"), CAMERA_KEYS, "rig.camera")
    src = cam.get("source")
    if isinstance(src, bool) or not (isinstance(src, int) and src >= 0 or isinstance(src, str) and src.strip()):
        raise ValueError(f"rig.camera.source={src!r}: expected a device index (0, 1, ...), a device "
                         "path or a video path/URL")
    for k in ("width", "height"):
        if cam.get(k) is not None:
            _number(f"rig.camera.{k}", cam[k], 0, integer=True)
    if cam.get("fps") is not None:
        _number("rig.camera.fps", cam["fps"], 0)
    fov = cam.get("fov", "auto")
    if isinstance(fov, dict):
        check_keys(fov, ("kind", "cx", "cy", "r"), "rig.camera.fov")
        if fov.get("kind") not in FOV_KINDS:
            raise ValueError(f"rig.camera.fov.kind={fov.get('kind')!r}: expected one of {', '.join(FOV_KINDS)}")
        for k in ("cx", "cy", "r"):
            _number(f"rig.camera.fov.{k}", fov.get(k), 0, lo_open=(k == "r"))
    elif fov not in (None, "auto"):
        raise ValueError(f"rig.camera.fov={fov!r}: expected auto, null or "
                         "{kind: circle|octagon, cx: px, cy: px, r: px}")
    m = check_keys(rig.get("motors"), MOTOR_KEYS, "rig.motors")
    _text("rig.motors.port", m.get("port"))
    if m.get("max_abs_rev") is not None:
        _number("rig.motors.max_abs_rev", m["max_abs_rev"], 0)
    sr = m.get("stage_range_mm")
    if sr is not None:
        if not isinstance(sr, list | tuple) or len(sr) != 2:
            raise ValueError(f"rig.motors.stage_range_mm={sr!r}: expected [min, max] (mm)")
        for i, x in enumerate(sr):
            _number(f"rig.motors.stage_range_mm[{i}]", x, -np.inf)
        if not sr[0] < sr[1]:
            raise ValueError(f"rig.motors.stage_range_mm={list(sr)!r}: expected min < max (mm)")
    t = check_keys(rig.get("tracker"), TRACKER_KEYS, "rig.tracker")
    if not isinstance(t.get("enabled", False), bool):
        raise ValueError(f"rig.tracker.enabled={t['enabled']!r}: expected true or false")
    if t.get("type", "aurora") not in TRACKER_TYPES:
        raise ValueError(f"rig.tracker.type={t['type']!r}: expected one of {', '.join(TRACKER_TYPES)}")
    _text("rig.tracker.serial_port", t.get("serial_port"), allow_none=True)
    files = t.get("tool_files") or []
    if not isinstance(files, list | tuple) or not all(isinstance(f, str) and f for f in files):
        raise ValueError(f"rig.tracker.tool_files={files!r}: expected a list of .rom file paths")
    for k in ("ports_to_probe", "tool", "pointer_tool"):
        if t.get(k) is not None:
            _number(f"rig.tracker.{k}", t[k], 1 if k == "ports_to_probe" else 0, integer=True,
                    lo_open=False)
    if t.get("rate_hz") is not None:
        _number("rig.tracker.rate_hz", t["rate_hz"], 0)
    if rig.get("goal_mm") is not None:
        _number("rig.goal_mm", rig["goal_mm"], -np.inf)


def ndi_settings(tracker: dict) -> dict:
    """The scikit-surgerynditracker settings dict of a ``rig.tracker`` config (its keys have
    spaces, which a Hydra override cannot spell; ours are snake_case)."""
    s = {"tracker type": tracker.get("type", "aurora"),
         "ports to probe": int(tracker.get("ports_to_probe", 4))}
    if tracker.get("serial_port"):
        s["serial port"] = tracker["serial_port"]
    if tracker.get("tool_files"):
        s["romfiles"] = [str(f) for f in tracker["tool_files"]]
    return s


def camera_source(source) -> int | str:
    """A device index as an int (also when written "0"), anything else as the path/URL string."""
    return int(source) if isinstance(source, str) and source.strip().isdigit() else source


def _open_camera(cam: dict) -> CameraThread:
    return CameraThread(camera_source(cam["source"]), cam.get("width"), cam.get("height"),
                        cam.get("fps"))


def _open_motors(m: dict) -> MotorLink:
    return MotorLink(m["port"], int(m.get("baudrate", 115200)), float(m.get("timeout_s", 0.2)),
                     max_abs_rev=float(m.get("max_abs_rev", 100.0)),
                     stage_range_mm=tuple(m.get("stage_range_mm", (-50.0, 400.0))))


def _open_tracker(cfg: dict):
    if not cfg or not cfg.get("enabled", False):
        return None

    return EMTracker(ndi_settings(cfg), int(cfg.get("tool", 0)))


def open_hardware(cfg: dict) -> HardwareRig:
    """Open camera, motors (watchdog set) and tracker from the ``rig`` config (hardware.yaml),
    after checking it (check_hardware_config)."""
    check_hardware_config(cfg)
    camera = _open_camera(cfg["camera"])
    try:
        m = cfg["motors"]
        motors = _open_motors(m)
        motors.set_watchdog(int(m.get("watchdog_ms", 300)))
        tracker = _open_tracker(cfg.get("tracker") or {})
        return HardwareRig(camera, motors, tracker, cfg.get("goal_mm"),
                           float(m.get("link_timeout_s", LINK_TIMEOUT_S)))
    except BaseException:
        camera.close()
        raise


def dry_run(cfg: dict, log=print) -> dict:
    """Check every device and report what was found; sends no velocity command."""
    check_hardware_config(cfg)
    report: dict = {"ok": True}
    cam = cfg["camera"]
    try:
        camera = _open_camera(cam)
        n0, t0 = camera.frames, time.monotonic()
        time.sleep(FPS_WINDOW_S)
        fps = (camera.frames - n0) / (time.monotonic() - t0)
        report["camera"] = {"source": cam["source"], "size": list(camera.frame_wh), "fps": fps}
        camera.close()
    except RigFault as e:
        report["camera"], report["ok"] = {"error": str(e)}, False
    m = cfg["motors"]
    try:
        motors = _open_motors(m)
        info = motors.ping()
        q = motors.query()
        if not motors.last_ok:  # e.g. NaN encoders with a valid checksum
            raise RigFault(f"motor controller at {m['port']}: {motors.last_error}")
        report["motors"] = {"port": m["port"], **info, "encoders": q.tolist(), "flags": motors.flags}
        motors.close()
    except RigFault as e:
        report["motors"], report["ok"] = {"error": str(e)}, False
    tcfg = cfg.get("tracker") or {}
    if tcfg.get("enabled", False):
        try:
            tr = _open_tracker(tcfg)
            pose = tr.pose()
            report["tracker"] = {"seen": pose is not None,
                                 "tip_mm": None if pose is None else pose[0].tolist()}
            tr.close()
        except RigFault as e:
            report["tracker"], report["ok"] = {"error": str(e)}, False
    else:
        report["tracker"] = {"enabled": False}
    for k in ("camera", "motors", "tracker"):
        log(f"{k}: {report[k]}")
    return report
