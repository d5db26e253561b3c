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
from servo.world.wall_turn import wall_turn_poses


def wall_clip(seed: int, frames: int = 8, size: tuple[int, int] = (320, 240),
              hues=TRAIN_HUES, angle_deg: tuple[float, float] = (60.0, 90.0),
              max_offset: float = 0.6, camera: dict | None = None) -> tuple[list[RenderResult], dict]:
    """One clip of ``frames`` consecutive views turning into the wall; (renders, info)."""
    rng = np.random.default_rng([seed, 61])
    path, hue = "ABCD"[seed % 4], float(hues[seed % len(hues)])
    ph = paper_phantom(path, hue=hue, seed=seed)
    cam = {k: v for k, v in dict(camera or {}).items() if k not in ("width", "height")}
    rd = Renderer(ph, width=int(size[0]), height=int(size[1]), **cam)
    poses, info = wall_turn_poses(ph, frames, rng, angle_deg, max_offset)
    out = [rd.render(p, r, seed=seed, t=t) for t, (p, r) in enumerate(poses)]
    return out, {"path": path, "hue": hue, **info}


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
