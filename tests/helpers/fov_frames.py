"""Synthetic endoscope frames with realistic borders for the FOV tests (generated, small).

``frame(shape, kind, degradation, seed)`` -> (BGR uint8 frame, true FOV uint8 {0,1}). The borders
are ours, derived from what real video endoscopes show (no real frames are committed): a black
level of 0-20 grey, circle / octagon / rounded rectangle / bars on two sides / a disc cut by all four sides, and the
degradations of real captures (sensor noise, dithering, JPEG and GIF compression, overlay text and
a logo in the border). The tissue is a lit, textured wall with a dark lumen and vignetting.
"""

from __future__ import annotations

import cv2
import numpy as np

from deploy.fov.shapes import circle_fov, octagon_fov

KINDS = ("circle", "octagon", "rounded_rect", "bars", "clipped_circle", "corners", "none")
DEGRADATIONS = ("clean", "noise", "dither", "jpeg", "gif", "text_logo")


def true_fov(shape: tuple[int, int], kind: str) -> np.ndarray:
    h, w = shape
    cx, cy = (w - 1) / 2, (h - 1) / 2
    if kind == "circle":
        return circle_fov(shape, cx, cy, 0.47 * min(h, w))
    if kind == "octagon":
        return octagon_fov(shape, cx, cy, 0.47 * min(h, w))
    if kind == "clipped_circle":  # cut by the top and bottom edges: border on the sides only
        return circle_fov(shape, cx, cy, 0.62 * h)
    if kind == "corners":  # cut by all four edges: only the corners are border
        return circle_fov(shape, cx, cy, 0.46 * float(np.hypot(h, w)))
    m = np.zeros(shape, np.uint8)
    if kind == "bars":  # black bars left and right, nothing at the top and bottom
        m[:, int(0.12 * w):w - int(0.12 * w)] = 1
    elif kind == "rounded_rect":
        x0, y0, x1, y1 = int(0.1 * w), int(0.06 * h), w - 1 - int(0.1 * w), h - 1 - int(0.06 * h)
        r = int(0.15 * min(h, w))
        cv2.rectangle(m, (x0 + r, y0), (x1 - r, y1), 1, -1)
        cv2.rectangle(m, (x0, y0 + r), (x1, y1 - r), 1, -1)
        for x, y in ((x0 + r, y0 + r), (x1 - r, y0 + r), (x0 + r, y1 - r), (x1 - r, y1 - r)):
            cv2.circle(m, (x, y), r, 1, -1)
    elif kind == "none":
        m[:] = 1
    else:
        raise ValueError(kind)
    return m


def tissue(shape: tuple[int, int], rng: np.random.Generator, lumen=(0.62, 0.4)) -> np.ndarray:
    """A lit wall (pink, texture, vignetting) with a dark lumen at ``lumen`` (fractions)."""
    h, w = shape
    small = rng.uniform(0.75, 1.0, (max(4, h // 16), max(4, w // 16), 1)).astype(np.float32)
    tex = cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC)[..., None]
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    r2 = ((xx - w / 2) ** 2 + (yy - h / 2) ** 2) / ((w / 2) ** 2 + (h / 2) ** 2)
    d2 = ((xx - lumen[0] * w) ** 2 + (yy - lumen[1] * h) ** 2) / (0.12 * min(h, w)) ** 2
    light = (1 - 0.45 * r2) * (1 - 0.9 * np.exp(-d2))
    img = np.array([110, 120, 200], np.float32) * tex * light[..., None]
    return np.clip(img, 0, 255).astype(np.uint8)


def degrade(img: np.ndarray, outside: np.ndarray, how: str, rng: np.random.Generator) -> np.ndarray:
    """The border (``outside``) filled with a real capture's black, then the degradation."""
    h, w = outside.shape
    level = int(rng.integers(0, 21))
    img = img.copy()
    img[outside] = level
    if how == "noise":
        n = rng.normal(0, 9, img.shape)
        img = np.clip(img + n, 0, 255).astype(np.uint8)
    elif how == "dither":  # ordered 2x2 dither of a dark grey: a pixel grid of 0 / 2 x level + 8
        grid = ((np.indices((h, w)).sum(0) % 2) == 0)
        d = np.where(grid, 0, 2 * level + 16).astype(np.uint8)
        img[outside] = d[outside][:, None]
    elif how == "jpeg":
        img = np.clip(img + rng.normal(0, 4, img.shape), 0, 255).astype(np.uint8)
        img = cv2.imdecode(cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 25])[1], 1)
    elif how == "gif":  # a 32-colour palette with error diffusion noise (what GIF captures do)
        noisy = img.astype(np.float32) + rng.uniform(-10, 10, img.shape)
        step = 256 / 3.2  # ~ 32 colours: 3.2 levels per channel
        img = np.clip(np.round(noisy / step) * step, 0, 255).astype(np.uint8)
    elif how == "text_logo":
        s = w / 640  # a small frame is a downscaled capture: its text is small too
        for i, line in enumerate(("PATIENT 0042", "2026-12-21", "EXP 12")):
            cv2.putText(img, line, (2, int((14 + 16 * i) * s) + 2), cv2.FONT_HERSHEY_SIMPLEX,
                        0.45 * s, (255, 255, 255), max(1, int(s)), cv2.LINE_AA)
        cv2.putText(img, "12:41:07", (int(w - 90 * s), int(h - 8 * s)),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.45 * s, (235, 235, 235), max(1, int(s)),
                    cv2.LINE_AA)
        x0, y0 = int(w - 40 * s) - 2, 2  # a filled logo in the top-right corner
        cv2.rectangle(img, (x0, y0), (x0 + int(34 * s), y0 + int(18 * s)), (40, 200, 240), -1)
        img[~outside] = img[~outside]  # the text sits in the border only where the border is
    elif how != "clean":
        raise ValueError(how)
    return img


def frame(shape: tuple[int, int], kind: str, how: str = "clean", seed: int = 0,
          lumen=(0.62, 0.4)) -> tuple[np.ndarray, np.ndarray]:
    """(BGR frame, true FOV) of a ``kind`` border with degradation ``how``."""
    rng = np.random.default_rng(seed)
    fov = true_fov(shape, kind)
    img = tissue(shape, rng, lumen)
    return degrade(img, fov == 0, how, rng), fov
