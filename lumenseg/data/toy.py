"""A tiny synthetic dataset (a dark disc = lumen on a textured wall) for tests and smoke runs."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from lumenseg.data.format import write_case, write_dataset_json


def toy_frames(n_frames: int, size: tuple[int, int], rng: np.random.Generator):
    """Frames (BGR uint8) and masks of a disc drifting smoothly across the image."""
    h, w = size
    c = rng.uniform([0.3 * w, 0.3 * h], [0.7 * w, 0.7 * h])
    vel = rng.normal(0, 0.03 * w, 2)
    r = rng.uniform(0.15, 0.3) * min(h, w)
    hue = rng.uniform(0, 180)
    base = np.full((h, w, 3), (hue, 150, 200), np.uint8)
    wall = cv2.cvtColor(base, cv2.COLOR_HSV2BGR).astype(np.float32)
    frames, masks = [], []
    for _ in range(n_frames):
        c = np.clip(c + vel, [r, r], [w - r, h - r])
        mask = np.zeros((h, w), np.uint8)
        cv2.circle(mask, (int(round(c[0])), int(round(c[1]))), int(round(r)), 1, -1)
        noise = rng.normal(0, 12, (h, w, 1)).astype(np.float32)
        img = wall + noise
        img[mask > 0] *= 0.15
        frames.append(np.clip(img, 0, 255).astype(np.uint8))
        masks.append(mask)
    return frames, masks


def make_toy_dataset(
    root: str | Path,
    n_cases: int = 5,
    n_frames: int = 6,
    size: tuple[int, int] = (32, 32),
    seed: int = 0,
    test_cases: list[str] | None = None,
) -> Path:
    """Write ``n_cases`` cases of ``n_frames`` frames of ``size`` = (H, W) px to ``root``."""
    root = Path(root)
    rng = np.random.default_rng(seed)
    ids = []
    for k in range(n_cases):
        cid = f"case{k:02d}"
        frames, masks = toy_frames(n_frames, size, rng)
        write_case(root, cid, frames, masks,
                   {"source": "synthetic", "subject": f"toy{k}", "hue": None, "fps": 10, "seed": seed})
        ids.append(cid)
    extra = {"source": "toy"}
    if test_cases is not None:
        extra["test_cases"] = list(test_cases)
    write_dataset_json(root, "toy", ids, **extra)
    return root
