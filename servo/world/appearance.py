"""Phantom appearance: base hue, procedural wall texture and vessels, folds, shading constants and
optional image artefacts. Everything is generated from a seed.

The texture is indexed by tube coordinates: arc length s (``TEX_DS_MM`` per texel) and the angle
around the centreline (``TEX_NA`` texels per turn). Colours are linear RGB in [0, 1].
"""

from __future__ import annotations

import colorsys
from dataclasses import dataclass, field

import cv2
import numpy as np

from deploy.plumbing.config import checked_keys
from deploy.plumbing.settings import bounded, check_fields, settings_from_dict

# Ten phantom colours (hue, degrees) used for training, and one held out for testing
# (the paper tests on a phantom whose hue the training set never shows).
TRAIN_HUES: tuple[float, ...] = (0.0, 12.0, 24.0, 36.0, 50.0, 200.0, 225.0, 265.0, 300.0, 335.0)
HELD_OUT_HUE: float = 150.0
TEX_DS_MM = 0.125
TEX_NA = 512
TEX_LEN_MM = 300.0
TEX_MAX = 65535         # textures are stored as uint16 linear RGB, 0..TEX_MAX


@dataclass
class Artefacts:
    """Optional image artefacts (all seeded per frame). Probabilities are per frame."""

    noise_std: float = bounded(0.012, 0.0)        # additive Gaussian noise, fraction of full scale
    flicker: float = bounded(0.08, 0.0)           # brightness flicker amplitude (fraction)
    blur_prob: float = bounded(0.1, 0.0, 1.0)     # motion/defocus blur
    bubbles: int = bounded(0, 0, integer=True)    # number of bubbles/debris specks per frame (max)

    @classmethod
    def from_dict(cls, d: dict | None) -> Artefacts:
        """Build from a mapping; an unknown key or a value out of its bounds names it."""
        return settings_from_dict(cls, d, "artefacts")

    def __post_init__(self) -> None:
        check_fields(self, "artefacts")


@dataclass
class Appearance:
    """How a phantom looks. ``texture`` is (n_s, TEX_NA, 3) uint16 linear-RGB albedo
    (TEX_MAX = 1)."""

    hue: float
    saturation: float
    value: float
    texture: np.ndarray
    fold_depth: float = 0.08        # fraction of the radius removed at a fold crest
    fold_period_mm: float = 14.0
    fold_phase_mm: float = 0.0
    fold_width_mm: float = 2.5
    ambient: float = 0.04
    diffuse: float = 1.0
    specular: float = 0.35
    shininess: int = 64
    light_mm: float = 6.0           # distance at which the light gives full brightness
    gain: float = 1.0
    artefacts: Artefacts = field(default_factory=Artefacts)

    def fold_profile(self, s: np.ndarray) -> np.ndarray:
        """Relative radius reduction (0..fold_depth) at arc length s (mm): ring folds."""
        if self.fold_depth <= 0:
            return np.zeros_like(s)
        u = np.mod(s - self.fold_phase_mm, self.fold_period_mm) - 0.5 * self.fold_period_mm
        return self.fold_depth * np.exp(-0.5 * (u / self.fold_width_mm) ** 2)


def hue_rgb(hue: float, saturation: float, value: float) -> np.ndarray:
    """Linear RGB (3,) of an HSV colour (hue in degrees)."""
    rgb = np.array(colorsys.hsv_to_rgb((hue % 360.0) / 360.0, saturation, value))
    return (rgb ** 2.2).astype(np.float32)


def _smooth_noise(rng: np.random.Generator, n_s: int, n_a: int, cell: int) -> np.ndarray:
    """Smooth noise in [-1, 1] of shape (n_s, n_a), periodic in the angle (cubic upsampling)."""
    gs, ga = n_s // cell + 3, max(n_a // cell, 2)
    g = rng.uniform(-1.0, 1.0, size=(gs, ga)).astype(np.float32)
    # (float32 throughout: the texture is large)
    g = np.concatenate([g[:, -2:], g, g[:, :2]], axis=1)
    big = cv2.resize(g, ((ga + 4) * cell, gs * cell), interpolation=cv2.INTER_CUBIC)
    return big[:n_s, 2 * cell: 2 * cell + n_a]


def make_texture(rng: np.random.Generator, base: np.ndarray, n_s: int,
                 vessels: int = 40) -> np.ndarray:
    """Albedo texture: base colour x (low-frequency mottling, fine grain) with darker vessels."""
    n_a = TEX_NA
    k = 0.25 / TEX_DS_MM                   # texels per 0.25 mm
    mott = _smooth_noise(rng, n_s, n_a, int(48 * k))
    spots = _smooth_noise(rng, n_s, n_a, int(12 * k))
    grain = _smooth_noise(rng, n_s, n_a, int(3 * k))
    shade = 1.0 + 0.3 * mott + 0.15 * spots + 0.1 * grain
    # vessels: random walks drawn in (angle, s) texel space, periodic in angle via 3 copies
    canvas = np.zeros((n_s, 3 * n_a), np.uint8)
    for _ in range(vessels):
        n = 60
        a = rng.uniform(0, n_a) + k * np.cumsum(rng.normal(0, 3.0, n) + rng.normal(0, 2.0))
        s = rng.uniform(0, n_s) + k * np.cumsum(rng.normal(0, 2.0, n) + rng.choice([-5, 5]))
        pts = np.stack([a + n_a, s], 1).astype(np.int32).reshape(-1, 1, 2)
        cv2.polylines(canvas, [pts], False, int(rng.uniform(100, 255)),
                      thickness=int(k * rng.integers(1, 3)), lineType=cv2.LINE_AA)
    canvas = cv2.GaussianBlur(canvas, (0, 0), 0.8 * k)
    ves = (canvas[:, :n_a].astype(np.float32) + canvas[:, n_a:2 * n_a] + canvas[:, 2 * n_a:])
    ves = np.minimum(ves * np.float32(1.0 / 255.0), np.float32(1.0))
    vessel_rgb = np.array([0.35, 0.03, 0.03], np.float32) * np.float32(0.25)
    tex = np.empty((n_s, n_a, 3), np.uint16)
    for ch in range(3):  # per channel in float32 to keep memory and time down
        v = base[ch] * shade * (1.0 - 0.55 * ves) + vessel_rgb[ch] * ves
        tex[..., ch] = np.round(np.clip(v, 0.0, 1.0) * TEX_MAX)
    return tex


def make_appearance(seed: int = 0, hue: float | None = None, saturation: float | None = None,
                    value: float | None = None, artefacts: dict | None = None,
                    vessels: int = 40, **overrides: float) -> Appearance:
    """A seeded appearance. ``hue`` None picks one of TRAIN_HUES from the seed; other scalar
    fields of Appearance (fold_depth, specular, ...) can be overridden by keyword; ``vessels``
    is the number of vessels drawn in the texture."""
    rng = np.random.default_rng([seed, 11])
    if hue is None:
        hue = TRAIN_HUES[int(rng.integers(len(TRAIN_HUES)))]
    sat = float(rng.uniform(0.45, 0.8)) if saturation is None else float(saturation)
    val = float(rng.uniform(0.75, 0.95)) if value is None else float(value)
    base = hue_rgb(float(hue), sat, val)
    tex = make_texture(rng, base, int(TEX_LEN_MM / TEX_DS_MM), vessels=int(vessels))
    checked_keys(Appearance, overrides, "make_appearance")
    app = Appearance(hue=float(hue), saturation=sat, value=val, texture=tex,
                     fold_phase_mm=float(rng.uniform(0, 14.0)),
                     fold_depth=float(rng.uniform(0.03, 0.12)),
                     fold_period_mm=float(rng.uniform(9.0, 18.0)),
                     artefacts=Artefacts.from_dict(artefacts))
    for k, v in overrides.items():
        setattr(app, k, type(getattr(app, k))(v))
    return app
