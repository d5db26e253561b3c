"""OpenCV camera in a thread that keeps only the newest frame, timestamped on time.monotonic; and
PatternCapture, a cv2.VideoCapture stand-in for tests and benchmarks of the hardware code path."""

from __future__ import annotations

import threading
import time

import numpy as np

from servo.rigs.base import RigFault


class CameraThread:
    """Grabs frames continuously; ``latest()`` returns (t, frame_bgr) of the newest one.

    ``source`` is a device index or a video path/URL; ``capture_factory`` (tests) replaces
    cv2.VideoCapture. Old frames are dropped, so the loop never processes a backlog.
    ``clock`` (s) stamps the frames (default time.monotonic; the HIL bench passes its clock).
    """

    def __init__(self, source: int | str = 0, width: int | None = None, height: int | None = None,
                 fps: float | None = None, capture_factory=None, open_timeout_s: float = 3.0,
                 clock=None):
        if capture_factory is None:
            import cv2

            capture_factory = cv2.VideoCapture
        self.source = source
        self.clock = clock or time.monotonic
        self.cap = capture_factory(source)
        if not self.cap.isOpened():
            raise RigFault(f"camera {source!r}: cannot open (check the device index/path)")
        try:
            import cv2

            for prop, val in ((cv2.CAP_PROP_FRAME_WIDTH, width), (cv2.CAP_PROP_FRAME_HEIGHT, height),
                              (cv2.CAP_PROP_FPS, fps)):
                if val:
                    self.cap.set(prop, val)
        except ImportError:  # pragma: no cover
            pass
        self._lock = threading.Lock()
        self._latest: tuple[float, np.ndarray] | None = None
        self._stop = threading.Event()
        self.frames = 0
        self.failures = 0
        self.thread = threading.Thread(target=self._run, daemon=True, name="camera")
        self.thread.start()
        t_end = time.monotonic() + open_timeout_s
        while self._latest is None and time.monotonic() < t_end and self.thread.is_alive():
            time.sleep(0.005)
        if self._latest is None:
            self.close()
            raise RigFault(f"camera {source!r}: no frame within {open_timeout_s} s")

    def _run(self) -> None:
        while not self._stop.is_set():
            ok, frame = self.cap.read()
            t = self.clock()
            if not ok or frame is None:
                self.failures += 1
                time.sleep(0.01)
                continue
            with self._lock:
                self._latest = (t, frame)
                self.frames += 1

    def latest(self) -> tuple[float, np.ndarray]:
        with self._lock:
            if self._latest is None:
                raise RigFault(f"camera {self.source!r}: no frame yet")
            return self._latest

    @property
    def frame_wh(self) -> tuple[int, int]:
        f = self.latest()[1]
        return int(f.shape[1]), int(f.shape[0])

    def close(self) -> None:
        self._stop.set()
        if self.thread.is_alive() and threading.current_thread() is not self.thread:
            self.thread.join(timeout=1.0)
        self.cap.release()


class PatternCapture:
    """cv2.VideoCapture stand-in (``CameraThread(..., capture_factory=PatternCapture)``): uniform
    ``size`` (w, h) BGR frames whose grey level counts up, one every ``period_s``; ``fail``: a
    camera that does not open."""

    def __init__(self, source=0, size: tuple[int, int] = (64, 48), period_s: float = 0.005,
                 fail: bool = False):
        self.size, self.period_s, self.fail, self.n = size, float(period_s), fail, 0

    def isOpened(self) -> bool:  # cv2's name
        return not self.fail

    def set(self, *a) -> bool:
        return True

    def read(self):
        time.sleep(self.period_s)
        self.n += 1
        return True, np.full((self.size[1], self.size[0], 3), self.n % 255, np.uint8)

    def release(self) -> None:
        pass
