"""The servo loop: CALIBRATE -> CENTER <-> ADVANCE (LOST) -> DONE | ABORT at a fixed rate.

Every tick: read the newest frame (stale-frame watchdog), detect, decide, command, log one
telemetry row. Any exit path (goal, timeout, SIGTERM/SIGHUP/SIGINT, exception, rig fault)
commands zero first, then writes the last row and closes telemetry.csv. Frames and encoder
readbacks are validated on arrival (a non-finite or misshapen value is a rig fault), and every
numeric setting is checked when its settings are built (their fields' bounds, deploy.plumbing.settings). Its settings, states and
result are servo.loop.types' (LoopConfig, State, LoopResult).
"""

from __future__ import annotations

import math
import traceback
from pathlib import Path

import numpy as np

from deploy.decision import accepted
from servo.control.jacobian import CalibrationConfig, JacobianCalibrator, OnlineJacobian
from servo.control.law import ControlConfig, Controller
from servo.loop.signals import stop_requested, stop_signals
from servo.loop.telemetry import TelemetryWriter, detector_runtime, rig_columns
from servo.loop.types import LoopConfig, LoopResult, State
from servo.loop.watchdog import StallCheck
from servo.rigs.base import RigFault


class ServoLoop:
    """Drive ``rig`` with ``detector`` (deploy.LumenDetector-like) until DONE or ABORT."""

    def __init__(self, rig, detector, control: ControlConfig, loop: LoopConfig,
                 calibration: CalibrationConfig | None = None, telemetry_path: str | Path = "telemetry.csv",
                 J: np.ndarray | None = None, log=None):
        self.rig, self.detector = rig, detector
        self.runtime = detector_runtime(detector)  # the telemetry's runtime column
        self.ccfg, self.cfg = control, loop
        self.kcfg = calibration or CalibrationConfig()
        self.telemetry_path = Path(telemetry_path)
        self.dt = 1.0 / loop.rate_hz
        self.log = log or (lambda msg: None)
        self.J0 = None if J is None else np.asarray(J, dtype=float).reshape(2, 2)
        self.state = State.CALIBRATE
        self.reason = ""
        self.controller: Controller | None = None
        self.calibrator: JacobianCalibrator | None = None
        self.online: OnlineJacobian | None = None
        self.calibration: dict | None = None
        self.time_in_state: dict[str, float] = {}
        self.stall = StallCheck(loop.stall_s, loop.stall_min_qdot, loop.stall_min_motion,
                                loop.stall_ratio, self.dt)
        self._prev_center = None          # (raw centre, q) of the last CENTER tick with a detection
        self._miss = 0
        self.lost_after = loop.lost_ticks()   # misses of fresh frames that make the lumen LOST
        self._t_lost = 0.0
        self._q_lost = 0.0
        self._last_t_frame: float | None = None
        self._last_qdot = np.zeros(3)
        self.error: str | None = None
        self.signal: str | None = None

    # ---- exit paths -------------------------------------------------------------------------
    def _safe_stop(self) -> None:
        try:
            self.rig.stop()
        except Exception as e:  # the link may already be gone; the firmware watchdog stops it
            self.log(f"stop() failed: {e}")
        self._last_qdot = np.zeros(3)

    def _abort(self, reason: str) -> None:
        self._safe_stop()
        self.state, self.reason = State.ABORT, reason
        self.log(f"ABORT: {reason}")

    def _check_signal(self) -> bool:
        """ABORT (motors to zero first) when a stop signal arrived; True if it did."""
        name = stop_requested()
        if name is None or self.state == State.ABORT:
            return name is not None
        self.signal = name
        self._abort(f"signal {name}: stopped by the operator or the system")
        return True

    def _done(self, reason: str) -> None:
        self._safe_stop()
        self.state, self.reason = State.DONE, reason
        self.log(f"DONE: {reason}")

    # ---- main ---------------------------------------------------------------------------------
    def run(self) -> LoopResult:
        extra = []
        tele = getattr(self.rig, "telemetry", None)
        if callable(tele):
            try:
                extra = list(tele().keys())
            except Exception:
                extra = []
        writer = TelemetryWriter(self.telemetry_path, extra=extra)
        clock = self.rig.clock
        t0 = clock.now()
        with stop_signals():
            self._run(writer, clock, t0)
        J = None if self.controller is None else self.controller.J.tolist()
        return LoopResult(self.state, self.reason, clock.now() - t0, writer.rows, J, self.calibration,
                          str(self.telemetry_path), self.time_in_state,
                          self.online.updates if self.online else 0, self.error, self.signal)

    def _run(self, writer: TelemetryWriter, clock, t0: float) -> None:
        k = 0
        try:
            try:
                self._start(clock.now())
                while self.state not in (State.DONE, State.ABORT) and not self._check_signal():
                    t = clock.now()
                    row = self._tick(t, t - t0)
                    writer.write(row)
                    k = max(k + 1, int(math.floor((clock.now() - t0) / self.dt)))
                    if self.state not in (State.DONE, State.ABORT):
                        clock.sleep_until(t0 + k * self.dt)
            except KeyboardInterrupt:  # SIGINT where the stop handlers are not installed
                self.signal = "SIGINT"
                self._abort("signal SIGINT: interrupted (Ctrl-C)")
            except RigFault as e:
                self._abort(f"rig fault: {e}")
            except Exception as e:
                self.error = traceback.format_exc()
                self._abort(f"exception: {type(e).__name__}: {e}")
        finally:
            self._safe_stop()
            if self.state not in (State.DONE, State.ABORT):  # e.g. SystemExit
                self.state, self.reason = State.ABORT, self.reason or "loop left unexpectedly"
            try:
                writer.write(self._final_row(clock.now() - t0))
            finally:
                writer.close()

    def _start(self, t: float) -> None:
        if self.J0 is not None:
            self._set_jacobian(self.J0, {"J": self.J0.tolist(), "ok": True, "reason": "given"})
        else:
            self.calibrator = JacobianCalibrator(self.kcfg, self.rig.joints())
            self.state = State.CALIBRATE

    def _set_jacobian(self, J: np.ndarray, info: dict) -> None:
        self.calibration = info
        if not np.all(np.isfinite(J)):
            self._abort(f"J_hat is not finite: {np.asarray(J).tolist()}")
            return
        self.controller = Controller(self.ccfg, J, self.rig.frame_wh, self.dt)
        ju = dict(self.cfg.jacobian_update or {})
        if ju.pop("enabled", False):
            self.online = OnlineJacobian(J, **ju)
        self.state = State.CENTER
        self.log(f"J_hat = {np.round(J, 2).tolist()} px/rev ({info.get('reason')})")

    def _tick(self, t: float, t_rel: float) -> dict:
        t_frame, frame = self.rig.read_frame()
        self._check_frame(t, t_frame, frame)
        fresh = frame is not None and t_frame != self._last_t_frame
        age = t - t_frame if t_frame is not None else float("inf")
        if fresh:
            self._last_t_frame = t_frame
        det = self.detector.update(frame) if fresh else None
        q = np.asarray(self.rig.joints(), dtype=float)
        if q.shape != (3,) or not np.all(np.isfinite(q)):
            raise RigFault(f"encoder readback {q.tolist()} is not 3 finite values")
        state_before = self.state
        event = ""
        if age > self.cfg.stale_frame_s:
            self._abort(f"stale camera frame: {age:.2f} s old > {self.cfg.stale_frame_s} s")
            qdot = np.zeros(3)
        else:
            qdot, event = self._decide(t_rel, q, det, fresh)
            stalled = self.stall.check(t_rel, q, self._last_qdot)
            if stalled:
                self._abort(stalled)
                qdot = np.zeros(3)
        if self.state not in (State.DONE, State.ABORT) and not self._check_signal():
            self.rig.command(qdot)
            self._last_qdot = qdot
        else:
            qdot = np.zeros(3)
        self.time_in_state[state_before.value] = self.time_in_state.get(state_before.value, 0.0) + self.dt
        return self._row(t_rel, q, qdot, det, fresh, age, event or self.reason)

    def _check_frame(self, t: float, t_frame, frame) -> None:
        """A frame must be None (none yet) or uint8 HxWx3 of the rig's image size, with a finite
        capture time; anything else is a rig fault."""
        if frame is None:
            return
        w, h = self.rig.frame_wh
        if not isinstance(frame, np.ndarray) or frame.dtype != np.uint8 or frame.shape != (h, w, 3):
            shape = getattr(frame, "shape", None)
            raise RigFault(f"camera frame {getattr(frame, 'dtype', type(frame).__name__)} "
                           f"{shape}: expected uint8 {h}x{w}x3")
        if t_frame is None or not math.isfinite(float(t_frame)):
            raise RigFault(f"camera frame time {t_frame!r} is not finite")

    def _decide(self, t: float, q: np.ndarray, det, fresh: bool) -> tuple[np.ndarray, str]:
        """One tick's rates and event: the time limit, then the handler of the current state
        (CALIBRATE; LOST; CENTER and ADVANCE, which steer alike)."""
        if t >= self.cfg.max_time_s:
            return self._time_limit()
        if self.state == State.CALIBRATE:
            return self._calibrating(t, q, det, fresh)
        if self._goal(q):
            self._done("goal reached")
            return np.zeros(3), "goal reached"
        found = self._seen(det, fresh)
        handler = self._lost if self.state == State.LOST else self._tracking
        return handler(t, q, det, fresh, found)

    def _time_limit(self) -> tuple[np.ndarray, str]:
        msg = f"time limit {self.cfg.max_time_s} s reached"
        (self._done if self.cfg.on_timeout == "done" else self._abort)(msg)
        return np.zeros(3), msg

    def _calibrating(self, t: float, q: np.ndarray, det, fresh: bool) -> tuple[np.ndarray, str]:
        """CALIBRATE: the calibrator's excitation until it is done, then J_hat (or ABORT)."""
        zero = np.zeros(3)
        qdot = self.calibrator.step(t, q, det, fresh)
        if not self.calibrator.done:
            return qdot, ""
        res = self.calibrator.result
        if not res.ok:
            self.calibration = res.to_dict()
            self._abort(f"calibration failed: {res.reason}")
            return zero, "calibration failed"
        self._set_jacobian(res.J, res.to_dict())
        if self.state == State.ABORT:
            return zero, "calibration failed"
        if self.cfg.calibrate_only:
            self._done("calibrated")
        return zero, "calibrated"

    def _seen(self, det, fresh: bool) -> bool:
        """Whether this tick's detection is a lumen; counts consecutive misses of fresh frames."""
        # the detector decides "no lumen" (deploy/decision.py: empty, too large, non-finite, low
        # confidence); accepted() repeats the area rule for detectors that do not apply it, since
        # a full-frame mask has its centroid at the image centre and the gate would advance blind
        found = bool(fresh and accepted(det, self.ccfg.max_area))
        if fresh:
            self._miss = 0 if found else self._miss + 1
        return found

    def _lost(self, t: float, q: np.ndarray, det, fresh: bool,
              found: bool) -> tuple[np.ndarray, str]:
        """LOST: back to CENTER when the lumen is seen again; wait (or retract) until the
        timeout, then ABORT."""
        zero = np.zeros(3)
        if found:
            self.state = State.CENTER
            self.controller.restart()
            self._prev_center = None
            return zero, "lumen found again"
        if t - self._t_lost > self.cfg.lost_timeout_s:
            self._abort(f"lumen lost for more than {self.cfg.lost_timeout_s} s")
            return zero, ""
        if self.cfg.lost_policy == "retract" and q[2] > self._q_lost - self.cfg.retract_max_mm:
            return np.array([0.0, 0.0, -self.cfg.retract_speed]), ""
        return zero, ""

    def _tracking(self, t: float, q: np.ndarray, det, fresh: bool,
                  found: bool) -> tuple[np.ndarray, str]:
        """CENTER / ADVANCE: LOST after ``loop.lost_s`` of misses; hold on a miss; else advance
        when the insertion gate allows it, or bend towards the centre."""
        if self._miss >= self.lost_after:
            self.state, self._t_lost, self._q_lost = State.LOST, t, float(q[2])
            return np.zeros(3), f"lumen lost ({self._miss} frames)"
        if not found:  # stale frame or a single miss: hold still, never advance blind
            return np.zeros(3), ""
        ctrl = self.controller
        r = ctrl.error(det.center)
        rho = float(np.linalg.norm(r))
        confident = det.area >= self.ccfg.min_area
        if self.cfg.insertion and ctrl.insertion_allowed(rho, fresh, confident):
            self.state = State.ADVANCE
            self._prev_center = None
            return ctrl.insertion_rates(r), ""
        if self.state == State.ADVANCE:
            self.state = State.CENTER
            ctrl.restart()
        self._update_jacobian(q, det)
        qdot, _ = ctrl.bending_rates(r)
        return qdot, ""

    def _update_jacobian(self, q: np.ndarray, det) -> None:
        if self.online is None or det.raw_center is None or det.area < self.ccfg.min_area:
            return
        cur = (np.asarray(det.raw_center, dtype=float), q.copy())
        if self._prev_center is not None:
            s0, q0 = self._prev_center
            dq = q[:2] - q0[:2]
            if abs(q[2] - q0[2]) > 1e-6:
                self._prev_center = cur        # the stage moved: start a new secant
                return
            if np.linalg.norm(dq) < self.online.min_dq:
                return                         # keep accumulating excitation
            if self.online.update(dq, cur[0] - s0):
                self.controller.J = self.online.J
        self._prev_center = cur

    def _goal(self, q: np.ndarray) -> bool:
        if not self.cfg.insertion:
            return False
        fn = getattr(self.rig, "goal_reached", None)
        if callable(fn) and fn():
            return True
        return self.cfg.goal_mm is not None and q[2] >= self.cfg.goal_mm

    # ---- telemetry ------------------------------------------------------------------------
    def _row(self, t, q, qdot, det, fresh, age, event) -> dict:
        row = {"t": t, "state": self.state.value, "q1": q[0], "q2": q[1], "q3": q[2],
               "qdot1": qdot[0], "qdot2": qdot[1], "qdot3": qdot[2], "fresh": fresh,
               "frame_age_s": age, "event": event, "runtime": self.runtime}
        if det is not None:
            row.update(found=bool(det.found), latency_s=float(det.latency_s), area=float(det.area))
            if det.raw_center is not None:
                row.update(raw_x=det.raw_center[0], raw_y=det.raw_center[1])
            if det.center is not None and self.controller is not None:
                r = self.controller.error(det.center)
                v = self.controller.v_prev
                row.update(cx=det.center[0], cy=det.center[1], rx=r[0], ry=r[1],
                           rho=float(np.linalg.norm(r)), vx=v[0], vy=v[1])
            elif det.center is not None:
                row.update(cx=det.center[0], cy=det.center[1])
        row.update(rig_columns(self.rig))
        return row

    def _final_row(self, t: float) -> dict:
        try:
            q = np.asarray(self.rig.joints(), dtype=float)
        except Exception:
            q = np.full(3, np.nan)
        row = {"t": t, "state": self.state.value, "q1": q[0], "q2": q[1], "q3": q[2],
               "qdot1": 0.0, "qdot2": 0.0, "qdot3": 0.0, "event": f"end: {self.reason}",
               "runtime": self.runtime}
        try:
            row.update(rig_columns(self.rig))
        except Exception:
            pass
        return row
