"""Views of the phantom wall close up, with no lumen in view (ours): clips that turn from the lumen
into the wall, for training data (``collect.wall_clips``) and for the no-lumen benchmark.

The camera sits inside the tube at a random arc length, offset from the centreline towards the
wall by up to ``max_offset`` of the radius, and turns from looking along the tube axis to
looking at the wall (``angle_deg`` from the axis) over the clip, so the last frames usually show
no lumen (their ground-truth mask is empty). Torch-free: servo.world only.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from servo.world.appearance import TRAIN_HUES
from servo.world.phantom import paper_phantom
from servo.world.render import Renderer, RenderResult


def _camera(tan: np.ndarray, d: np.ndarray, a: float) -> np.ndarray:
    """Rotation (columns x, y, z) looking ``a`` rad from the axis ``tan`` towards ``d``."""
    z = np.cos(a) * tan + np.sin(a) * d
    x = np.cross(tan, z) if a > 1e-6 else np.cross(d, tan)
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z], 1)


def wall_clip(seed: int, frames: int = 8, size: tuple[int, int] = (320, 240),
              hues=TRAIN_HUES, angle_deg: tuple[float, float] = (60.0, 90.0),
              max_offset: float = 0.6, camera: dict | None = None) -> tuple[list[RenderResult], dict]:
    """One clip of ``frames`` consecutive views turning into the wall; (renders, info)."""
    rng = np.random.default_rng([seed, 61])
    path, hue = "ABCD"[seed % 4], float(hues[seed % len(hues)])
    ph = paper_phantom(path, hue=hue, seed=seed)
    cam = {k: v for k, v in dict(camera or {}).items() if k not in ("width", "height")}
    rd = Renderer(ph, width=int(size[0]), height=int(size[1]), **cam)
    s = ph.s_opening + rng.uniform(10.0, 120.0)
    p0, fr = ph.frame_at(s)
    tan = fr[:, 2]
    phi = rng.uniform(0, 2 * np.pi)
    d = np.cos(phi) * fr[:, 0] + np.sin(phi) * fr[:, 1]
    off = rng.uniform(0.0, max_offset) * float(ph.radius_at(s))
    a_end = np.deg2rad(rng.uniform(*angle_deg))
    out = []
    for t, u in enumerate(np.linspace(0.0, 1.0, frames)):
        p = p0 + u * off * d
        out.append(rd.render(p, _camera(tan, d, u * a_end), seed=seed, t=t))
    return out, {"path": path, "hue": hue, "s_mm": float(s), "offset_mm": off,
                 "angle_deg": float(np.rad2deg(a_end))}


def empty_wall_views(n: int, size: tuple[int, int] = (320, 240), seed: int = 0,
                     hues=TRAIN_HUES, max_tries: int = 20) -> Iterator[tuple[np.ndarray, dict]]:
    """Up to ``n`` single views (BGR uint8, info) whose ground-truth mask is empty."""
    made = 0
    for k in range(n * max_tries):
        if made >= n:
            return
        renders, info = wall_clip(seed * 100000 + k, frames=2, size=size, hues=hues)
        last = renders[-1]
        if not last.mask.any():
            made += 1
            yield np.ascontiguousarray(last.image_rgb[..., ::-1]), info
