"""The operator's view of a trial: what the robot sees and what the loop decided.

Every control tick draws the newest camera frame with the detected lumen contour (green), the
detected centre (red cross), the image centre, the potential well's border delta (yellow circle)
and the insertion gate delta_c (cyan circle) around the image centre, the state and the command
[qdot1 rev/s, qdot2 rev/s, qdot3 mm/s]; written to an MP4 (``view.video``) and/or published to
the live browser page (``view.live``, servo.view.live). No window toolkit is needed: every tick
is one MP4 frame. ``ViewedLoop`` is the servo loop with this view attached.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from servo.control.law import scaled_px, split_controller
from servo.loop.servo_loop import ServoLoop

STATE_COLOURS = {"CALIBRATE": (200, 200, 200), "CENTER": (0, 200, 255), "ADVANCE": (0, 255, 0),
                 "LOST": (0, 0, 255), "DONE": (255, 255, 255), "ABORT": (0, 0, 255)}


class OperatorView:
    """Draws frames with overlays; writes ``path`` (MP4, mp4v) at ``fps`` and/or publishes them
    to ``live`` (a servo.view.live.LiveView, JPEG at most ``live_hz`` per second of wall time)."""

    def __init__(self, path: str | Path | None, fps: float, frame_wh: tuple[int, int],
                 delta_px: float, delta_c_px: float, live=None, min_width: int = 320,
                 live_hz: float = 15.0):
        import cv2

        self.cv2 = cv2
        w, h = int(frame_wh[0]), int(frame_wh[1])
        self.scale = max(1, int(np.ceil(min_width / w)))
        self.size = (w * self.scale, h * self.scale + 36)
        self.center = ((w - 1) / 2.0, (h - 1) / 2.0)
        self.delta, self.delta_c = float(delta_px), float(delta_c_px)
        self.live, self.live_period, self._live_t = live, 1.0 / float(live_hz), -1e9
        self.frames = 0
        self.writer = None
        self.path = None if path is None else Path(path)
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.tmp = self.path.with_name(f".{self.path.stem}.tmp{self.path.suffix}")
            self.writer = cv2.VideoWriter(str(self.tmp), cv2.VideoWriter_fourcc(*"mp4v"),
                                          float(fps), self.size)
            if not self.writer.isOpened():
                raise RuntimeError(f"view.video: OpenCV cannot write MP4 (mp4v) to {self.tmp}")

    def _pt(self, x: float, y: float) -> tuple[int, int]:
        s = self.scale
        return int(round((x + 0.5) * s - 0.5)), int(round((y + 0.5) * s - 0.5))

    def draw(self, frame_bgr: np.ndarray | None, det, row: dict) -> np.ndarray:
        """The overlay image (H*scale + 36 rows for the text band)."""
        cv2, s = self.cv2, self.scale
        w, h = self.size[0], self.size[1] - 36
        img = np.zeros((self.size[1], w, 3), np.uint8)
        if frame_bgr is not None:
            f = cv2.resize(frame_bgr, (w, h), interpolation=cv2.INTER_NEAREST)
            mask = getattr(det, "mask", None) if det is not None else None
            if mask is not None and mask.shape[:2] == frame_bgr.shape[:2]:
                m = cv2.resize((mask > 0).astype(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST)
                contours, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
                img[:h] = f
                cv2.drawContours(img, contours, -1, (0, 255, 0), 1)  # the contour, never a fill
            else:
                img[:h] = f
        c = self._pt(*self.center)
        cv2.circle(img, c, max(1, int(round(self.delta * s))), (0, 255, 255), 1)
        cv2.circle(img, c, max(1, int(round(self.delta_c * s))), (255, 255, 0), 1)
        cv2.drawMarker(img, c, (255, 255, 255), cv2.MARKER_CROSS, 8, 1)
        if det is not None and getattr(det, "center", None) is not None:
            p = self._pt(*det.center)
            cv2.drawMarker(img, p, (0, 0, 255), cv2.MARKER_TILTED_CROSS, 14, 2)
            cv2.line(img, c, p, (0, 0, 255), 1)
        state = str(row.get("state", ""))
        qd = [row.get(k, 0.0) or 0.0 for k in ("qdot1", "qdot2", "qdot3")]
        rho = row.get("rho")
        txt = (f"t {row.get('t', 0.0):6.1f} s {state:<9} qdot [{qd[0]:+.3f} {qd[1]:+.3f} rev/s "
               f"{qd[2]:+.2f} mm/s]")
        cv2.putText(img, txt, (4, h + 14), cv2.FONT_HERSHEY_SIMPLEX, 0.33,
                    STATE_COLOURS.get(state, (255, 255, 255)), 1, cv2.LINE_AA)
        ev = (f"rho {rho:.0f} px  " if rho is not None else "") + str(row.get("event") or "")
        if ev:
            cv2.putText(img, ev[:80], (4, h + 30), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (200, 200, 200), 1,
                        cv2.LINE_AA)
        return img

    def update(self, frame_bgr, det, row: dict) -> None:
        img = self.draw(frame_bgr, det, row)
        if self.writer is not None:
            self.writer.write(img)
        self.frames += 1
        if self.live is not None:
            now = time.monotonic()
            jpeg = None
            if now - self._live_t >= self.live_period:
                self._live_t = now
                ok, buf = self.cv2.imencode(".jpg", img, [self.cv2.IMWRITE_JPEG_QUALITY, 80])
                jpeg = buf.tobytes() if ok else None
            self.live.publish(jpeg, row)

    def close(self) -> Path | None:
        """Finish the MP4 (renamed into place); returns the video path."""
        if self.writer is None:
            return None
        self.writer.release()
        self.writer = None
        self.tmp.replace(self.path)
        return self.path


class _Tap:
    """Detector proxy that remembers the last frame and detection for the view."""

    def __init__(self, detector):
        self.detector, self.frame, self.det = detector, None, None

    def update(self, frame_bgr):
        self.frame = frame_bgr
        self.det = self.detector.update(frame_bgr)
        return self.det

    def reset(self) -> None:
        if hasattr(self.detector, "reset"):
            self.detector.reset()

    def __getattr__(self, name):
        return getattr(self.detector, name)


class ViewedLoop(ServoLoop):
    """ServoLoop that feeds every tick (frame, detection, telemetry row) to an OperatorView."""

    def __init__(self, *args, view: OperatorView | None = None, **kw):
        super().__init__(*args, **kw)
        self.detector = _Tap(self.detector)
        self.view = view

    def _tick(self, t: float, t_rel: float) -> dict:
        row = super()._tick(t, t_rel)
        if self.view is not None:
            try:
                self.view.update(self.detector.frame, self.detector.det, row)
            except Exception as e:  # the view must never stop the robot's loop
                self.log(f"operator view disabled: {e}")
                self.view = None
        return row


def video_on(plain: dict, default: bool) -> bool:
    """``view.video``: true, false, or auto (= ``default``: on for a rig session and task=run)."""
    v = (plain.get("view") or {}).get("video", "auto")
    return default if v == "auto" else bool(v)


def make_view(plain: dict, rig, path: Path | None, live=None) -> OperatorView | None:
    """The view of one trial (its MP4 at ``path``, None for no video; ``live``: the run's
    servo.view.live.LiveView or None); None when neither is wanted."""
    if path is None and live is None:
        return None
    ctrl, _ = split_controller(plain["controller"])
    d = scaled_px(ctrl.delta_px, rig.frame_wh[0])
    fps = plain["view"].get("fps") or plain["loop"]["rate_hz"]   # null: one frame per tick
    return OperatorView(path, float(fps), rig.frame_wh, d,
                        ctrl.delta_c_ratio * d, live=live)
