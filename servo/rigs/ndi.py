"""NDI Aurora EM tracker through scikit-surgerynditracker (the ``hw`` extra), imported lazily."""

from __future__ import annotations

import numpy as np

from servo.rigs.base import RigFault


class EMTracker:
    """Tip pose from one tracked tool: ``pose() -> (p (3,) mm, R (3, 3))`` or None when not seen.

    ``settings`` is the sksurgerynditracker dict, e.g. {"tracker type": "aurora", "ports to probe":
    4, "serial port": "/dev/ttyUSB1"}; ``tool`` indexes the tool (port handle order).
    """

    def __init__(self, settings: dict, tool: int = 0, max_range_mm: float = 2000.0):
        try:
            from sksurgerynditracker.nditracker import NDITracker
        except ImportError as e:
            raise RigFault("the EM tracker needs scikit-surgerynditracker: pip install "
                           "'lumenseg[hw]' (or set rig.tracker.enabled=false)") from e
        try:
            self.dev = NDITracker(dict(settings))
            self.dev.start_tracking()
        except Exception as e:  # the library raises plain exceptions for missing devices
            raise RigFault(f"EM tracker ({settings.get('tracker type', '?')}): {e}") from e
        self.tool = int(tool)
        self.max_range_mm = float(max_range_mm)

    def pose(self) -> tuple[np.ndarray, np.ndarray] | None:
        return self.sample()[1]

    def sample(self) -> tuple[int | None, tuple[np.ndarray, np.ndarray] | None]:
        """(the tracker's frame number of the tool's measurement, or None; ``pose()``): the
        frame number counts the tracker's own measurements (40 Hz on the Aurora), so a new
        frame is a new sample even where the pose repeats."""
        _ports, _ts, frames, tracking, _quality = self.dev.get_frame()
        if self.tool >= len(tracking):
            return None, None
        try:
            frame = int(frames[self.tool])
        except (IndexError, TypeError, ValueError):   # a device without frame numbers
            frame = None
        return frame, self._pose(tracking)

    def _pose(self, tracking) -> tuple[np.ndarray, np.ndarray] | None:
        T = np.asarray(tracking[self.tool], dtype=float)
        if T.shape != (4, 4):
            raise RigFault(f"EM tracker: tool {self.tool} pose has shape {T.shape}, expected 4x4")
        if not np.all(np.isfinite(T)):
            return None       # NaN is how the NDI API reports a tool it does not see
        p, R = T[:3, 3].copy(), T[:3, :3].copy()
        if np.linalg.norm(p) > self.max_range_mm:
            raise RigFault(f"EM tracker: tip position {p.round(1).tolist()} mm is outside the "
                           f"{self.max_range_mm:g} mm measurement range")
        if not np.allclose(R @ R.T, np.eye(3), atol=1e-2):
            raise RigFault(f"EM tracker: tool {self.tool} rotation is not orthonormal")
        return p, R

    def close(self) -> None:
        try:
            self.dev.stop_tracking()
            self.dev.close()
        except Exception:
            pass
