"""The tracker record of a trial: one file name and one set of columns for every rig.

``telemetry/<trial>.tracker.csv`` beside the trial's telemetry, written by the simulated rig
(servo.rigs.simulated, its EM-like tracker), the HIL bench and the hardware (servo.experiments.rig,
the NDI tracker's samples): ``t`` (s from the trial's start), the tip in the tracker frame
(``x_trk``, ``y_trk``, ``z_trk``, mm) and registered to the mould / phantom frame (``x``, ``y``,
``z``, mm; the sim's tracker frame is its world frame). The simulated rig adds its ground truth
(TRUTH_COLUMNS: the true tip, e_z, wall indentation, contact force and state, the wall-bound
row); the metrics (servo.analysis.tracked_metrics) read the registered tip alone, so the same
record gives the same metrics whichever rig wrote it. Floats at full precision (repr):
``read_record`` returns the very values the metrics saw.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from deploy.plumbing.fileio import write_text_atomic

#: The columns every tracker record has: t (s), tracker frame (mm), registered frame (mm).
TRACKER_COLUMNS = ("t", "x_trk", "y_trk", "z_trk", "x", "y", "z")
#: The simulated rig's ground truth after them: true tip (mm), e_z (mm), wall state.
TRUTH_COLUMNS = ("tip_x", "tip_y", "tip_z", "e_mm", "indent_mm", "contact_force_n", "contact",
                 "bound_mm")
SUFFIX = ".tracker.csv"


def record_path(tel_path: str | Path) -> Path:
    """``<trial>.tracker.csv`` beside the telemetry file ``<trial>.csv``."""
    p = Path(tel_path)
    return p.with_name(p.stem + SUFFIX)


def _cell(v) -> str:
    return str(int(v)) if isinstance(v, bool | np.bool_) else repr(float(v))


def write_record(path: str | Path, rows, truth: bool = False) -> Path:
    """Write rows (TRACKER_COLUMNS, + TRUTH_COLUMNS when ``truth``) atomically, full precision."""
    cols = TRACKER_COLUMNS + (TRUTH_COLUMNS if truth else ())
    lines = [",".join(cols)]
    for r in rows:
        if len(r) != len(cols):
            raise ValueError(f"tracker record {path}: a row has {len(r)} values, expected "
                             f"{len(cols)} ({', '.join(cols)})")
        lines.append(",".join(_cell(v) for v in r))
    write_text_atomic(path, "\n".join(lines) + "\n")
    return Path(path)


def registered_rows(samples, t0: float, entry: dict | None) -> list[tuple]:
    """Rig rows from tracker samples (t clock s, x, y, z tracker mm): t - t0 and the registered
    tip R p + t of the registration ``entry`` (None: the tracker frame is the mould's)."""
    rows = []
    for t, x, y, z in samples:
        p = np.array([x, y, z], dtype=float)
        m = p if entry is None else np.asarray(entry["R"]) @ p + np.asarray(entry["t"])
        rows.append((float(t) - float(t0), *map(float, p), *map(float, m)))
    return rows


def read_record(path: str | Path) -> dict[str, np.ndarray]:
    """A tracker record as arrays keyed by its columns (ValueError naming the file otherwise)."""
    with open(path) as f:
        head = tuple(f.readline().strip().split(","))
        if head not in (TRACKER_COLUMNS, TRACKER_COLUMNS + TRUTH_COLUMNS):
            raise ValueError(f"{path}: not a tracker record (columns {list(head)}, expected "
                             f"{list(TRACKER_COLUMNS)} [+ {list(TRUTH_COLUMNS)}])")
        try:
            a = np.loadtxt(f, delimiter=",", dtype=float, ndmin=2).reshape(-1, len(head))
        except ValueError as e:  # a non-number, a short or long row
            raise ValueError(f"{path}: not a tracker record of numbers ({' '.join(str(e).split())})") from None
    if not np.all(np.isfinite(a[:, 0])):
        raise ValueError(f"{path}: column t holds a value that is not finite")
    return {k: a[:, i] for i, k in enumerate(head)}


def is_sim_record(path: str | Path) -> bool:
    """Whether the record at ``path`` carries the simulated rig's ground truth (its header)."""
    with open(path) as f:
        return tuple(f.readline().strip().split(",")) == TRACKER_COLUMNS + TRUTH_COLUMNS
