"""Toy frames (a dark disc = lumen on a textured wall) for benchmarks and smoke runs."""

from __future__ import annotations

import cv2
import numpy as np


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
