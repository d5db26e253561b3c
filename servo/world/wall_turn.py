"""Camera poses that turn from looking along the tube into the wall close up (ours): the views of
a scope pressed against the mucosa, whose lumen leaves the field of view. Used by the collected
wall clips (lumenseg/collection/wall_views.py) and by ``lumenseg-synth``'s wall cases
(``wall_cases`` in configs/synth.yaml). Angles in rad unless named ``_deg``; lengths in mm."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from deploy.plumbing.settings import bounded, check_fields, settings_from_dict
from servo.world.phantom import Phantom


@dataclass(frozen=True)
class WallCases:
    """``lumenseg-synth``'s ``wall_cases`` (configs/synth.yaml): ``share`` of the look cases turn
    into the wall (the rest: the arguments of :func:`wall_turn_poses`)."""

    share: float = bounded(0.0, 0.0, 1.0)
    angle_deg: tuple[float, float] = bounded((55.0, 95.0), 0.0, 180.0)  # [low, high] deg
    max_offset: float = bounded(0.7, 0.0, 1.0)   # fraction of the radius
    turn: float = bounded(0.35, 0.0, 1.0, lo_open=True)  # fraction of the frames
    drift_mm: float = bounded(8.0, 0.0)
    wobble_deg: float = bounded(8.0, 0.0)

    @classmethod
    def from_dict(cls, d: dict | None) -> WallCases:
        """An unknown key or a value out of its bounds is a ValueError naming it."""
        return settings_from_dict(cls, d, "wall_cases")

    def __post_init__(self) -> None:
        check_fields(self, "wall_cases")
        if len(self.angle_deg) != 2 or self.angle_deg[0] > self.angle_deg[1]:
            raise ValueError(f"wall_cases.angle_deg={list(self.angle_deg)!r}: expected [low, high]")

    def turn_args(self) -> dict:
        """The keyword arguments of :func:`wall_turn_poses`."""
        return {k: v for k, v in asdict(self).items() if k != "share"}


def look_towards(tan: np.ndarray, d: np.ndarray, a: float) -> np.ndarray:
    """Rotation (columns x, y, z) looking ``a`` rad from the axis ``tan`` towards ``d``."""
    z = np.cos(a) * tan + np.sin(a) * d
    x = np.cross(tan, z) if a > 1e-6 else np.cross(d, tan)
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z], 1)


def wall_turn_poses(ph: Phantom, frames: int, rng: np.random.Generator,
                    angle_deg: tuple[float, float] = (60.0, 90.0), max_offset: float = 0.6,
                    s_mm: tuple[float, float] = (10.0, 120.0), turn: float = 1.0,
                    drift_mm: float = 0.0, wobble_deg: float = 0.0
                    ) -> tuple[list[tuple[np.ndarray, np.ndarray]], dict]:
    """``frames`` poses (position mm, rotation) and their info: the camera sits at arc length
    ``s_mm`` past the opening, moves up to ``max_offset`` of the radius towards the wall and turns
    to ``angle_deg`` from the axis over the first ``turn`` of the frames; the rest dwell there,
    drifting up to ``drift_mm`` along the tube with ``wobble_deg`` of angle. ``turn=1`` is the
    plain turn of the collected wall clips (the same draws, the same poses)."""
    s = ph.s_opening + rng.uniform(*s_mm)
    p0, fr = ph.frame_at(s)
    tan = fr[:, 2]
    phi = rng.uniform(0, 2 * np.pi)
    d = np.cos(phi) * fr[:, 0] + np.sin(phi) * fr[:, 1]
    off = rng.uniform(0.0, max_offset) * float(ph.radius_at(s))
    a_end = np.deg2rad(rng.uniform(*angle_deg))
    n_turn = frames if turn >= 1.0 else max(2, min(frames, int(round(turn * frames))))
    poses = [(p0 + u * off * d, look_towards(tan, d, u * a_end))
             for u in np.linspace(0.0, 1.0, n_turn)]
    n_dwell = frames - n_turn
    if n_dwell > 0:
        v = np.linspace(0.0, 1.0, n_dwell + 1)[1:]
        along = rng.uniform(-1.0, 1.0) * drift_mm * v
        wob = np.deg2rad(wobble_deg) * np.sin(2 * np.pi * rng.uniform(0.3, 1.5) * v
                                              + rng.uniform(0, 2 * np.pi))
        for a_s, w in zip(along, wob, strict=True):
            poses.append((p0 + off * d + a_s * tan, look_towards(tan, d, a_end + w)))
    return poses, {"s_mm": float(s), "offset_mm": off, "angle_deg": float(np.rad2deg(a_end))}
