"""telemetry.csv: one row per control step, flushed at least every second and on close."""

from __future__ import annotations

import csv
import math
import time
from pathlib import Path

from servo.rigs.base import RigFault

#: Columns every loop writes (extra rig columns are appended after these). ``runtime``: the
#: detector's runtime (deploy.LumenDetector.runtime_label, e.g. "openvino/int8 threads=2
#: members=parallel post=camera"; another detector's class name), the same on every row.
COLUMNS = [
    "t", "state", "q1", "q2", "q3", "qdot1", "qdot2", "qdot3", "fresh", "found",
    "raw_x", "raw_y", "cx", "cy", "rx", "ry", "rho", "vx", "vy", "latency_s", "area",
    "frame_age_s", "tip_x", "tip_y", "tip_z", "event", "runtime",
]


def detector_runtime(detector) -> str:
    """What the ``runtime`` column says about ``detector``: its ``runtime_label`` or
    ``runtime`` (deploy.LumenDetector), else its class name (oracle, darkest region, ...)."""
    for name in ("runtime_label", "runtime"):
        v = getattr(detector, name, None)
        if isinstance(v, str) and v:
            return v
    return type(detector).__name__ if detector is not None else ""


def _fmt(v) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "1" if v else "0"
    if isinstance(v, float):
        return "" if math.isnan(v) else f"{v:.6g}"
    return str(v)


class TelemetryWriter:
    """CSV writer with a fixed header (COLUMNS + ``extra``); unknown keys are an error."""

    def __init__(self, path: str | Path, extra: list[str] | None = None, flush_s: float = 1.0):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.columns = COLUMNS + [c for c in (extra or []) if c not in COLUMNS]
        self._f = open(self.path, "w", newline="")
        self._w = csv.writer(self._f)
        self._w.writerow(self.columns)
        self._f.flush()
        self.flush_s = float(flush_s)
        self._last_flush = time.monotonic()
        self.rows = 0

    def write(self, row: dict) -> None:
        unknown = set(row) - set(self.columns)
        if unknown:
            raise KeyError(f"telemetry: unknown columns {sorted(unknown)}")
        self._w.writerow([_fmt(row.get(c)) for c in self.columns])
        self.rows += 1
        now = time.monotonic()
        if now - self._last_flush >= self.flush_s:
            self.flush()
            self._last_flush = now

    def flush(self) -> None:
        if not self._f.closed:
            self._f.flush()

    def close(self) -> None:
        if not self._f.closed:
            self._f.flush()
            self._f.close()

    def __enter__(self) -> TelemetryWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def rig_columns(rig) -> dict:
    """Optional columns a rig offers: tip pose (tip_pose()) and its telemetry() dict."""
    out = {}
    pose = getattr(rig, "tip_pose", None)
    if callable(pose):
        try:
            p = pose()
            if p is not None:
                out.update(tip_x=float(p[0][0]), tip_y=float(p[0][1]), tip_z=float(p[0][2]))
        except RigFault:
            raise             # a bad tracker value is a rig fault: the loop aborts
        except Exception:
            pass
    tele = getattr(rig, "telemetry", None)
    if callable(tele):
        try:
            out.update(tele())
        except Exception:
            pass
    return out


def read_telemetry(path: str | Path) -> dict[str, list]:
    """Columns of a telemetry.csv as lists (floats where parseable, else str; '' -> nan)."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    out: dict[str, list] = {}
    if not rows:
        return out
    for k in rows[0]:
        col = []
        for r in rows:
            v = r[k]
            try:
                col.append(float(v) if v != "" else float("nan"))
            except ValueError:
                col.append(v)
        out[k] = col
    return out
