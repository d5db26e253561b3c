"""The real rig: tip camera (OpenCV thread), motor controller (serial), optional EM tracker."""

from __future__ import annotations

import time

import numpy as np

from servo.rigs.base import RigFault, WallClock
from servo.rigs.camera import CameraThread
from servo.rigs.motors import MotorLink

#: A link fault (no reply, late reply, garbage, bad checksum, error reply, bad encoders) that
#: lasts longer than this ends the run (RigFault -> ABORT); docs/real-rig.md.
LINK_TIMEOUT_S = 0.5
FPS_WINDOW_S = 1.0   # dry run: how long the camera's frame rate is measured (s)


class HardwareRig:
    """Rig protocol over real devices; joints() is the encoder readback of the last valid reply.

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


def _open_tracker(cfg: dict):
    if not cfg or not cfg.get("enabled", False):
        return None
    from servo.rigs.ndi import EMTracker

    return EMTracker(dict(cfg.get("settings", {})), int(cfg.get("tool", 0)))


def open_hardware(cfg: dict) -> HardwareRig:
    """Open camera, motors (watchdog set) and tracker from the ``rig`` config (hardware.yaml)."""
    cam = cfg["camera"]
    camera = CameraThread(cam["source"], cam.get("width"), cam.get("height"), cam.get("fps"))
    try:
        m = cfg["motors"]
        motors = MotorLink(m["port"], int(m.get("baudrate", 115200)), float(m.get("timeout_s", 0.2)))
        motors.set_watchdog(int(m.get("watchdog_ms", 300)))
        tracker = _open_tracker(cfg.get("tracker") or {})
        return HardwareRig(camera, motors, tracker, cfg.get("goal_mm"),
                           float(m.get("link_timeout_s", LINK_TIMEOUT_S)))
    except BaseException:
        camera.close()
        raise


def dry_run(cfg: dict, log=print) -> dict:
    """Check every device and report what was found; sends no velocity command."""
    report: dict = {"ok": True}
    cam = cfg["camera"]
    try:
        camera = CameraThread(cam["source"], cam.get("width"), cam.get("height"), cam.get("fps"))
        n0, t0 = camera.frames, time.monotonic()
        time.sleep(FPS_WINDOW_S)
        fps = (camera.frames - n0) / (time.monotonic() - t0)
        report["camera"] = {"source": cam["source"], "size": list(camera.frame_wh), "fps": fps}
        camera.close()
    except RigFault as e:
        report["camera"], report["ok"] = {"error": str(e)}, False
    m = cfg["motors"]
    try:
        motors = MotorLink(m["port"], int(m.get("baudrate", 115200)), float(m.get("timeout_s", 0.2)))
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
