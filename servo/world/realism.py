"""Appearance for real frames: image-space effects that real endoscopy shows and our renders lack.

One function, :func:`apply_realism`, used by ``lumenseg-synth`` (a share of the cases, see
configs/synth.yaml ``realism``) and by training augmentation (``data.augment.realism``), so the
synthetic data and the augmented data see the same effects. Each effect is drawn per call with
its own probability; sizes scale with the image width (so the ranges hold at 128 px and 640 px).
The label follows the physics: a tool occludes the lumen (mask cleared under it), the black
field-of-view border is never lumen, everything else (highlights, bubbles, blur, JPEG, casts)
changes the image only. Ranges (defaults of :class:`Realism`):

- specular highlights on the wet wall: 0-14 soft white spots, radius 0.5-3 % of the width, wall only;
- fluid and bubbles: a translucent yellow-brown pool (opacity 0.15-0.45) and 1-6 bubbles (rings
  with a highlight, radius 1-5 % of the width);
- haustral folds: 1-3 dark arcs around the lumen (1.4-3.5 x its radius), shadow depth 20-60 %,
  with a bright rim, width 1-3 % of the width;
- tools: a metallic shaft from the border, 6-14 % of the width wide, 25-60 % of the diagonal long;
- motion blur: a line kernel of 3-7 % of the width at a random angle;
- compression: JPEG quality 15-60;
- haze (scattered light in fluid and optics): a veil of the frame's mean colour (x 0.8-1.2 per
  channel) blended in at 10-35 %, so the lumen is dark tissue colour rather than black;
- vignetting: extra radial fall-off 1 - s r^2, s in 0.3-0.7 (r = 1 at the corners);
- colour cast: per-channel gains 0.75-1.25;
- field-of-view border: circle or octagon, radius 0.72-0.95 of half the diagonal (pixels black).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import cv2
import numpy as np

from deploy.center import mask_center
from deploy.fov.shapes import scope_border
from deploy.plumbing.settings import bounded, check_fields, settings_from_dict


@dataclass
class Realism:
    """Per-effect probabilities (per call). ``p`` scales all of them (0 turns everything off)."""

    p: float = bounded(1.0, 0.0)            # scale of every probability below
    specular: float = bounded(0.7, 0.0, 1.0)
    fluid: float = bounded(0.25, 0.0, 1.0)
    bubbles: float = bounded(0.3, 0.0, 1.0)
    folds: float = bounded(0.5, 0.0, 1.0)
    tool: float = bounded(0.15, 0.0, 1.0)
    motion_blur: float = bounded(0.3, 0.0, 1.0)
    jpeg: float = bounded(0.4, 0.0, 1.0)
    vignetting: float = bounded(0.5, 0.0, 1.0)
    colour_cast: float = bounded(0.5, 0.0, 1.0)
    haze: float = bounded(0.6, 0.0, 1.0)
    border: float = bounded(0.3, 0.0, 1.0)

    @classmethod
    def from_dict(cls, d: dict | None) -> Realism:
        """Build from a mapping (configs/synth.yaml ``realism.params``); an unknown key or a value
        out of its bounds is a ValueError naming it."""
        return settings_from_dict(cls, d, "realism")

    def __post_init__(self) -> None:
        check_fields(self, "realism")

    def as_dict(self) -> dict:
        return asdict(self)


def _on(rng: np.random.Generator, prob: float, scale: float) -> bool:
    return prob * scale > 0 and rng.uniform() < prob * scale


def _center_radius(mask: np.ndarray) -> tuple[float, float, float]:
    """Lumen centre (x, y) px and the radius of a disc of its area; the image centre if empty."""
    h, w = mask.shape
    c = mask_center(mask)
    if c is None:
        return (w - 1) / 2, (h - 1) / 2, 0.05 * w
    return c[0], c[1], math.sqrt(np.count_nonzero(mask) / math.pi)


def _specular(img, mask, rng, w):
    layer = np.zeros(img.shape[:2], np.float32)
    h = img.shape[0]
    for _ in range(int(rng.integers(1, 15))):
        c = (int(rng.integers(0, w)), int(rng.integers(0, h)))
        r = max(1, int(w * rng.uniform(0.005, 0.03)))
        ax = (r, max(1, int(r * rng.uniform(0.4, 1.0))))
        cv2.ellipse(layer, c, ax, float(rng.uniform(0, 180)), 0, 360, 1.0, -1)
    layer = cv2.GaussianBlur(layer, (0, 0), max(0.6, 0.004 * w)) * (mask == 0)
    a = np.clip(layer, 0, 1)[..., None]
    return (img * (1 - a) + np.array([255, 255, 250], np.float32) * a)


def _fluid(img, rng, w):
    h = img.shape[0]
    layer = np.zeros((h, w), np.float32)
    c = (int(rng.uniform(0.1, 0.9) * w), int(rng.uniform(0.55, 1.0) * h))
    cv2.ellipse(layer, c, (int(w * rng.uniform(0.15, 0.4)), int(h * rng.uniform(0.08, 0.25))),
                float(rng.uniform(-20, 20)), 0, 360, 1.0, -1)
    a = cv2.GaussianBlur(layer, (0, 0), 0.02 * w)[..., None] * rng.uniform(0.15, 0.45)
    colour = np.array([rng.uniform(170, 230), rng.uniform(140, 190), rng.uniform(40, 90)],
                      np.float32)
    return img * (1 - a) + colour * a


def _bubbles(img, rng, w):
    h = img.shape[0]
    out = img.copy()
    for _ in range(int(rng.integers(1, 7))):
        c = (int(rng.integers(0, w)), int(rng.integers(0, h)))
        r = max(2, int(w * rng.uniform(0.01, 0.05)))
        cv2.circle(out, c, r, (230, 235, 235), max(1, r // 6), cv2.LINE_AA)
        cv2.circle(out, (c[0] - r // 3, c[1] - r // 3), max(1, r // 4), (255, 255, 255), -1)
    return out


def _folds(img, mask, rng, w):
    cx, cy, rl = _center_radius(mask)
    h = img.shape[0]
    gain = np.ones((h, w), np.float32)
    rim = np.zeros((h, w), np.float32)
    for _ in range(int(rng.integers(1, 4))):
        r = rl * rng.uniform(1.4, 3.5) + 0.05 * w
        t = max(1, int(w * rng.uniform(0.01, 0.03)))
        a0 = float(rng.uniform(0, 360))
        span = float(rng.uniform(120, 300))
        ax = (int(r), int(r * rng.uniform(0.7, 1.0)))
        band = np.zeros((h, w), np.float32)
        cv2.ellipse(band, (int(cx), int(cy)), ax, a0, 0, span, 1.0, t)
        gain -= rng.uniform(0.2, 0.6) * cv2.GaussianBlur(band, (0, 0), t)
        edge = np.zeros((h, w), np.float32)
        cv2.ellipse(edge, (int(cx), int(cy)), (ax[0] + t, ax[1] + t), a0, 0, span, 1.0,
                    max(1, t // 2))
        rim += 0.25 * cv2.GaussianBlur(edge, (0, 0), max(1, t // 2))
    wall = (mask == 0)[..., None]
    out = img * np.clip(gain, 0.2, 1)[..., None] + 255.0 * np.clip(rim, 0, 0.4)[..., None]
    return np.where(wall, out, img)


def _tool(img, mask, rng, w):
    h = img.shape[0]
    ang = rng.uniform(0, 2 * math.pi)
    diag = math.hypot(w, h)
    ex, ey = (w - 1) / 2 + 0.6 * diag * math.cos(ang), (h - 1) / 2 + 0.6 * diag * math.sin(ang)
    length = diag * rng.uniform(0.25, 0.6) + 0.1 * diag
    tx, ty = ex - length * math.cos(ang), ey - length * math.sin(ang)
    width = max(2, int(w * rng.uniform(0.06, 0.14)))
    shaft = np.zeros((h, w), np.uint8)
    cv2.line(shaft, (int(ex), int(ey)), (int(tx), int(ty)), 1, width)
    cv2.circle(shaft, (int(tx), int(ty)), width // 2, 1, -1)
    stripe = np.zeros((h, w), np.uint8)
    cv2.line(stripe, (int(ex), int(ey)), (int(tx), int(ty)), 1, max(1, width // 5))
    grey = rng.uniform(110, 170)
    out = img.copy()
    out[shaft > 0] = (grey, grey, grey * 1.03)
    out[stripe > 0] = (235, 235, 240)
    m = mask.copy()
    m[shaft > 0] = 0
    return out, m


def _motion_blur(img, rng, w):
    n = max(3, int(w * rng.uniform(0.03, 0.07)) | 1)
    k = np.zeros((n, n), np.float32)
    k[n // 2, :] = 1.0
    rot = cv2.getRotationMatrix2D(((n - 1) / 2, (n - 1) / 2), float(rng.uniform(0, 180)), 1.0)
    k = cv2.warpAffine(k, rot, (n, n))
    return cv2.filter2D(img, -1, k / max(k.sum(), 1e-6))


def _jpeg(img_u8, rng):
    ok, buf = cv2.imencode(".jpg", img_u8, [cv2.IMWRITE_JPEG_QUALITY, int(rng.integers(15, 61))])
    return cv2.imdecode(buf, cv2.IMREAD_UNCHANGED) if ok else img_u8


def border_mask(shape: tuple[int, int], kind: str, radius: float) -> np.ndarray:
    """Pixels outside a circle/octagon FOV of ``radius`` x half the diagonal (bool HxW)."""
    return scope_border(shape, kind, radius)


def apply_realism(img_rgb: np.ndarray, mask: np.ndarray, rng: np.random.Generator,
                  params: Realism | dict | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Apply the drawn effects to an RGB (or BGR: the casts are symmetric) uint8 HxWx3 frame and
    its {0,1} mask; returns new arrays (uint8)."""
    p = params if isinstance(params, Realism) else Realism.from_dict(params)
    s = float(p.p)
    h, w = img_rgb.shape[:2]
    mask = (np.asarray(mask) > 0).astype(np.uint8)
    img = img_rgb.astype(np.float32)
    if _on(rng, p.folds, s):
        img = _folds(img, mask, rng, w)
    if _on(rng, p.specular, s):
        img = _specular(img, mask, rng, w)
    if _on(rng, p.fluid, s):
        img = _fluid(img, rng, w)
    if _on(rng, p.bubbles, s):
        img = _bubbles(img, rng, w)
    if _on(rng, p.tool, s):
        img, mask = _tool(img, mask, rng, w)
    if _on(rng, p.haze, s):  # scattered light: the far lumen is dark tissue colour, not black
        a = float(rng.uniform(0.1, 0.35))
        veil = img.reshape(-1, 3).mean(axis=0) * rng.uniform(0.8, 1.2, 3).astype(np.float32)
        img = img * (1 - a) + veil * a
    if _on(rng, p.vignetting, s):
        yy, xx = np.mgrid[0:h, 0:w]
        r2 = ((xx - (w - 1) / 2) ** 2 + (yy - (h - 1) / 2) ** 2) / ((w / 2) ** 2 + (h / 2) ** 2)
        img = img * (1 - rng.uniform(0.3, 0.7) * r2)[..., None]
    if _on(rng, p.colour_cast, s):
        img = img * rng.uniform(0.75, 1.25, 3).astype(np.float32)
    if _on(rng, p.motion_blur, s):
        img = _motion_blur(img, rng, w)
    out = np.clip(img, 0, 255).astype(np.uint8)
    if _on(rng, p.border, s):
        outside = border_mask((h, w), "circle" if rng.uniform() < 0.5 else "octagon",
                              float(rng.uniform(0.72, 0.95)))
        out[outside] = 0
        mask = mask.copy()
        mask[outside] = 0
    if _on(rng, p.jpeg, s):
        out = _jpeg(out, rng)
    return np.ascontiguousarray(out), mask
