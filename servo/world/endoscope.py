"""Video-endoscope look for the renderer (ours, not the paper's): real-frame appearance with domain
randomisation, so a detector trained on renders meets real colonoscope/phantom video.

``Renderer(..., look=EndoscopeLook)`` shades the rays of ``Renderer.cast`` with this module instead
of the plain phantom shading. One :class:`EndoscopeLook` is drawn per case (:func:`draw_look`, from
the ranges of configs/endoscope/default.yaml, each ``[lo, hi]`` uniform): the scene stays consistent
over a video, the sensor effects (noise, flicker, motion blur, JPEG) are drawn per frame.

Physics (linear RGB radiance, then the camera):

- a point light at the tip: irradiance ``(light_mm / d) ** falloff`` (d: distance along the ray,
  mm; falloff 2 is the inverse square); ``light_mm`` is set so that the radiance at the lumen-mask
  depth is ``dark_at_mask`` of the radiance at ``light_mm``: the dark region an annotator labels
  as lumen is where the label is;
- vignetting ``cos(theta) ** vignette_pow`` (theta: the ray's angle to the optical axis);
- Lambert diffuse on a mucosa albedo (hue, saturation, value, vessels, ring folds of the
  phantom's appearance, :func:`look_appearance`), wet specular ``cos ** shininess`` broken up
  by a wetness map in tube coordinates (sparkles), which saturates to white;
- haze (light scattered in fluid and optics): ``haze * tissue * (1 - exp(-d / haze_mm))`` is
  added after the exposure (``haze`` is a fraction of the exposed level), so the far lumen is
  dark tissue colour, not black;
- white balance gains per channel; automatic exposure (the 75th percentile of the frame's
  luminance goes to ``exposure``), tone curve ``1 - exp(-x)``, gamma ``gamma``;
  shot + read noise (after the exposure gain, before the tone curve);
- image space: blood (a dark red translucent patch), the real-frame effects of
  servo/world/realism.py that belong to the scene (folds, bubbles, fluid, tool: drawn once
  per case), defocus blur (stronger near the tip), motion blur, JPEG;
- the scope's border (circle / octagon, ``deploy.fov.shapes.scope_border``, via the renderer): its
  pixels are dark noise at most ``border_level`` grey (below deploy.fov.detect.FovRule.black_max) and the
  lumen mask is cleared there.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from typing import Any

import cv2
import numpy as np

from deploy.plumbing.config import checked_keys
from servo.world.appearance import TEX_DS_MM, TEX_MAX, TEX_NA
from servo.world.realism import Realism, apply_realism

RANGE_KEYS = ("hue", "saturation", "value", "vessels", "fold_depth", "fold_period_mm",
              "fov_deg", "mask_depth_mm", "falloff", "dark_at_mask", "vignette_pow", "ambient",
              "specular", "shininess", "wetness", "haze", "haze_mm", "exposure", "gamma",
              "white_balance", "shot_noise", "read_noise", "flicker", "border_radius",
              "border_level", "jpeg_quality", "motion_blur_px", "defocus_px", "blood")
PROB_KEYS = ("border_prob", "octagon_prob", "motion_blur_prob", "defocus_prob", "jpeg_prob",
             "blood_prob", "realism_prob")
# the scene effects of servo/world/realism.py applied to a look with ``realism`` (the camera effects
# there are this module's own: off)
SCENE_REALISM = Realism(p=1.0, specular=0.3, fluid=0.25, bubbles=0.35, folds=0.6, tool=0.1,
                        motion_blur=0.0, jpeg=0.0, vignetting=0.0, colour_cast=0.0, haze=0.0,
                        border=0.0)
BORDER_LEVEL_MAX = 20  # grey; below deploy.fov.detect.FovRule.black_max (32): the border stays the FOV rule's black


@dataclass
class EndoscopeLook:
    """One case's drawn look (scalars; see the module docstring for the physics and units)."""

    hue: float                  # deg, the mucosa's base colour
    saturation: float
    value: float
    vessels: int
    fold_depth: float           # fraction of the radius (ring folds, shading normals)
    fold_period_mm: float
    fov_deg: float              # horizontal field of view of the camera
    mask_depth_mm: float        # the lumen label: rays longer than this (mm)
    falloff: float              # light fall-off exponent (2: inverse square)
    dark_at_mask: float         # relative irradiance at mask_depth_mm
    vignette_pow: float
    ambient: float
    specular: float
    shininess: float
    wetness: float              # fraction of the wall that is wet enough to sparkle
    haze: float                 # the veil (x tissue colour) at infinite depth, exposed units
    haze_mm: float
    exposure: float             # auto-exposure target at the tone curve's input
    gamma: float
    white_balance: tuple[float, float, float]
    shot_noise: float
    read_noise: float
    flicker: float
    border: str                 # none | circle | octagon
    border_radius: float        # fraction of half the image diagonal (deploy.fov.shapes.scope_border)
    border_level: int           # grey level of the border's dark noise (<= BORDER_LEVEL_MAX)
    jpeg_quality: tuple[int, int]
    motion_blur_px: tuple[float, float]   # fraction of the width: the kernel length range
    motion_blur_prob: float
    defocus_px: tuple[float, float]       # fraction of the width: the blur sigma range
    defocus_prob: float
    jpeg_prob: float
    blood: float                # opacity of the blood patch (0: none)
    realism: bool               # apply servo/world/realism.py scene effects (once per case)

    @property
    def light_mm(self) -> float:
        """Distance (mm) at which the light gives irradiance 1 (from dark_at_mask)."""
        return self.mask_depth_mm * self.dark_at_mask ** (1.0 / self.falloff)

    def as_dict(self) -> dict:
        d = asdict(self)
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in d.items()}


def check_ranges(cfg: dict, where: str = "endoscope") -> dict:
    """The ranges of configs/endoscope/default.yaml, checked: every key present, [lo, hi] with
    lo <= hi, probabilities in [0, 1]; returns a plain dict."""
    c = dict(cfg)
    missing = [k for k in RANGE_KEYS + PROB_KEYS if k not in c]
    extra = [k for k in c if k not in RANGE_KEYS + PROB_KEYS]
    if missing or extra:
        raise ValueError(f"{where}: missing keys {missing}, unknown keys {extra}")
    for k in RANGE_KEYS:
        v = c[k]
        if k == "white_balance":
            ok = len(v) == 2 and 0 < float(v[0]) <= float(v[1])
        else:
            ok = len(v) == 2 and float(v[0]) <= float(v[1])
        if not ok:
            raise ValueError(f"{where}.{k}: expected [lo, hi] with lo <= hi, got {v}")
    for k in PROB_KEYS:
        if not 0.0 <= float(c[k]) <= 1.0:
            raise ValueError(f"{where}.{k}: expected a probability in [0, 1], got {c[k]}")
    if not 0.3 <= float(c["border_radius"][0]) and float(c["border_radius"][1]) <= 1.0:
        raise ValueError(f"{where}.border_radius: expected within [0.3, 1], got {c['border_radius']}")
    if float(c["border_level"][1]) > BORDER_LEVEL_MAX:
        raise ValueError(f"{where}.border_level: expected <= {BORDER_LEVEL_MAX}, got {c['border_level']}")
    return c


def draw_look(ranges: dict, seed: int) -> EndoscopeLook:
    """One case's look, uniform within each ``[lo, hi]`` of ``ranges`` (seeded)."""
    c = check_ranges(ranges)
    rng = np.random.default_rng([int(seed), 41])

    def u(k: str) -> float:
        lo, hi = c[k]
        return float(rng.uniform(float(lo), float(hi)))

    d: dict[str, Any] = {k: u(k) for k in RANGE_KEYS if k not in (
        "white_balance", "jpeg_quality", "motion_blur_px", "defocus_px", "border_level",
        "vessels")}
    d["hue"] = d["hue"] % 360.0
    lo, hi = c["white_balance"]
    d["white_balance"] = tuple(float(x) for x in rng.uniform(float(lo), float(hi), 3))
    d["vessels"] = int(rng.integers(int(c["vessels"][0]), int(c["vessels"][1]) + 1))
    d["border_level"] = int(rng.integers(int(c["border_level"][0]), int(c["border_level"][1]) + 1))
    d["jpeg_quality"] = (int(c["jpeg_quality"][0]), int(c["jpeg_quality"][1]))
    d["motion_blur_px"] = (float(c["motion_blur_px"][0]), float(c["motion_blur_px"][1]))
    d["defocus_px"] = (float(c["defocus_px"][0]), float(c["defocus_px"][1]))
    d["border"] = ("none" if rng.uniform() >= float(c["border_prob"]) else
                   "octagon" if rng.uniform() < float(c["octagon_prob"]) else "circle")
    d["blood"] = d["blood"] if rng.uniform() < float(c["blood_prob"]) else 0.0
    d["realism"] = bool(rng.uniform() < float(c["realism_prob"]))
    for k in ("motion_blur_prob", "defocus_prob", "jpeg_prob"):
        d[k] = float(c[k])
    return EndoscopeLook(**d)


def look_from_dict(d: dict) -> EndoscopeLook:
    """An EndoscopeLook from its ``as_dict`` (e.g. a case.json's ``endoscope``)."""
    d = dict(checked_keys(EndoscopeLook, d, "endoscope look"))
    for k in ("white_balance", "jpeg_quality", "motion_blur_px", "defocus_px"):
        d[k] = tuple(d[k])
    missing = [f.name for f in fields(EndoscopeLook) if f.name not in d]
    if missing:
        raise ValueError(f"endoscope look: missing keys {missing}")
    return EndoscopeLook(**d)


def look_appearance(look: EndoscopeLook) -> dict:
    """Keywords for ``make_appearance`` (paper_phantom / random_phantom) giving the mucosa."""
    return {"hue": look.hue, "saturation": look.saturation, "value": look.value,
            "vessels": look.vessels, "fold_depth": look.fold_depth,
            "fold_period_mm": look.fold_period_mm}


def wet_map(seed: int, n_s: int) -> np.ndarray:
    """Sparse wet spots in tube coordinates (n_s, TEX_NA) float32 in [0, 1] (seeded)."""
    rng = np.random.default_rng([int(seed), 43])
    cell = 4
    g = rng.uniform(0.0, 1.0, size=(n_s // cell + 1, TEX_NA // cell)).astype(np.float32)
    big = cv2.resize(g, (TEX_NA, (n_s // cell + 1) * cell), interpolation=cv2.INTER_LINEAR)[:n_s]
    return big


class EndoscopeShader:
    """Shades ``Renderer.cast`` rays with an :class:`EndoscopeLook` (see the module docstring)."""

    def __init__(self, look: EndoscopeLook, dz: np.ndarray, width: int, height: int,
                 texture: np.ndarray, seed: int) -> None:
        self.look = look
        self.width, self.height = int(width), int(height)
        self._tex = texture.reshape(-1, 3)
        self._tex_ns = texture.shape[0]
        self._vig = np.power(np.clip(dz, 1e-3, 1.0), look.vignette_pow).astype(np.float32)
        self._wet = wet_map(seed, self._tex_ns).reshape(-1)
        self._wet_thr = np.float32(1.0 - look.wetness)
        mean_tex = texture[:: 16, :: 16].reshape(-1, 3).mean(axis=0) / TEX_MAX
        self._tissue = (mean_tex / max(float(mean_tex.max()), 1e-6)).astype(np.float32)

    def radiance(self, g: dict[str, np.ndarray], gain: float) -> np.ndarray:
        """Linear radiance (N, 3) float32 of the rays of ``cast`` (white balance included)."""
        lk = self.look
        s, d, cos, kind = g.get("s_tex", g["s"]), g["depth"], g["cos"], g["kind"]
        ia = (g["angle"] * np.float32(TEX_NA / (2 * np.pi))).astype(np.int32) & (TEX_NA - 1)
        i_s = np.clip((s * np.float32(1.0 / TEX_DS_MM)).astype(np.int32), 0, self._tex_ns - 1)
        idx = i_s * TEX_NA + ia
        albedo = np.take(self._tex, idx, axis=0).astype(np.float32) * np.float32(1.0 / TEX_MAX)
        fall = np.power(np.float32(lk.light_mm) / np.maximum(d, np.float32(0.05)),
                        np.float32(lk.falloff))
        np.minimum(fall, np.float32(12.0), out=fall)
        fall *= self._vig * np.float32(gain)
        surf = s >= 0
        fall[~surf] = 0.0
        dif = (np.float32(lk.ambient) + cos) * fall
        albedo *= dif[:, None]
        wet = np.take(self._wet, idx) - self._wet_thr
        np.maximum(wet, 0.0, out=wet)
        wet *= np.float32(1.0 / max(lk.wetness, 1e-3))
        spec = np.power(cos, np.float32(lk.shininess)) * np.float32(lk.specular) * (0.25 + 2.5 * wet)
        spec *= fall
        albedo += spec[:, None]
        albedo[kind == 0] = np.float32(0.002 * gain) * self._tissue
        albedo *= np.asarray(lk.white_balance, np.float32)[None, :]
        return albedo

    def veil(self, g: dict[str, np.ndarray]) -> np.ndarray:
        """Scattered light (N, 3), in units of the exposed image: ``haze`` x tissue colour x
        (1 - exp(-d / haze_mm)), white balance included."""
        lk = self.look
        v = np.float32(lk.haze) * (1.0 - np.exp(-g["depth"] / np.float32(lk.haze_mm)))
        tint = self._tissue * np.asarray(lk.white_balance, np.float32)
        return v[:, None] * tint[None, :]

    def auto_exposure(self, x: np.ndarray) -> float:
        """The gain (the scope's automatic exposure) that maps the 75th percentile of the frame's
        luminance to ``exposure`` at the tone curve's input."""
        lum = x[::7].mean(axis=1)
        p75 = float(np.partition(lum, int(0.75 * (lum.size - 1)))[int(0.75 * (lum.size - 1))])
        return self.look.exposure / max(p75, 1e-4)

    def image(self, g: dict[str, np.ndarray], rng: np.random.Generator) -> np.ndarray:
        """The camera image (uint8 HxWx3 RGB) of ``cast`` rays; ``rng`` draws the frame's sensor
        effects (flicker, noise)."""
        lk = self.look
        gain = 1.0 + lk.flicker * float(rng.uniform(-1.0, 1.0))
        x = self.radiance(g, gain)
        x *= np.float32(self.auto_exposure(x))
        x += self.veil(g)
        sig = np.sqrt(np.float32(lk.shot_noise) * np.maximum(x, 0.0) + np.float32(lk.read_noise) ** 2)
        x += sig * rng.standard_normal(x.shape, dtype=np.float32)
        np.maximum(x, 0.0, out=x)
        x = 1.0 - np.exp(-x)
        x = np.power(x, np.float32(1.0 / lk.gamma))
        return (x * 255.0 + 0.5).astype(np.uint8).reshape(self.height, self.width, 3)


def blood_patch(img: np.ndarray, rng: np.random.Generator, opacity: float) -> np.ndarray:
    """A dark red translucent patch (blood) at a random place, ``opacity`` at its centre."""
    h, w = img.shape[:2]
    layer = np.zeros((h, w), np.float32)
    c = (int(rng.uniform(0.0, 1.0) * w), int(rng.uniform(0.0, 1.0) * h))
    ax = (max(2, int(w * rng.uniform(0.05, 0.2))), max(2, int(h * rng.uniform(0.03, 0.15))))
    cv2.ellipse(layer, c, ax, float(rng.uniform(0, 180)), 0, 360, 1.0, -1)
    a = cv2.GaussianBlur(layer, (0, 0), 0.015 * w)[..., None] * np.float32(opacity)
    colour = np.array([rng.uniform(70, 130), rng.uniform(5, 25), rng.uniform(5, 25)], np.float32)
    return (img.astype(np.float32) * (1 - a) + colour * a).astype(np.uint8)


def sensor_effects(img: np.ndarray, depth: np.ndarray, look: EndoscopeLook,
                   rng: np.random.Generator) -> np.ndarray:
    """Per-frame defocus blur (stronger where the wall is nearer than 4 mm), motion blur and JPEG
    of a uint8 RGB frame."""
    w = img.shape[1]
    if rng.uniform() < look.defocus_prob:
        sigma = w * float(rng.uniform(*look.defocus_px))
        if sigma >= 0.3:
            blur = cv2.GaussianBlur(img, (0, 0), sigma)
            near = np.clip((4.0 - depth) / 3.0, 0.0, 1.0)
            a = np.clip(0.5 + near, 0.0, 1.0)[..., None].astype(np.float32)
            img = (img * (1 - a) + blur * a).astype(np.uint8)
    if rng.uniform() < look.motion_blur_prob:
        n = max(3, int(w * float(rng.uniform(*look.motion_blur_px))) | 1)
        k = np.zeros((n, n), np.float32)
        k[n // 2, :] = 1.0
        rot = cv2.getRotationMatrix2D(((n - 1) / 2, (n - 1) / 2), float(rng.uniform(0, 180)), 1.0)
        k = cv2.warpAffine(k, rot, (n, n))
        img = cv2.filter2D(img, -1, k / max(float(k.sum()), 1e-6))
    if rng.uniform() < look.jpeg_prob:
        q = int(rng.integers(look.jpeg_quality[0], look.jpeg_quality[1] + 1))
        ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, q])
        if ok:
            img = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED)
    return img


def dark_border(img: np.ndarray, outside: np.ndarray, level: int,
                rng: np.random.Generator) -> np.ndarray:
    """Outside-FOV pixels set to dark noise in [0, level] grey (a real scope's border)."""
    img = img.copy()
    n = int(np.count_nonzero(outside))
    if level <= 0 or n == 0:
        img[outside] = 0
        return img
    img[outside] = rng.integers(0, level + 1, size=(n, 1), dtype=np.uint8)
    return img



def finish_frame(img: np.ndarray, mask: np.ndarray, depth: np.ndarray, look: EndoscopeLook,
                 outside: np.ndarray | None, seed: int, t: int) -> tuple[np.ndarray, np.ndarray]:
    """The image-space part of the look on a shaded frame and its lumen mask: blood and the scene
    effects (seeded per case), then defocus, motion blur, JPEG (per frame) and the dark border;
    the mask is cleared outside the FOV (and under a tool)."""
    rng_case = np.random.default_rng([int(seed), 47])
    rng_frame = np.random.default_rng([int(seed), int(t), 53])
    if look.blood > 0:
        img = blood_patch(img, rng_case, look.blood)
    if look.realism:
        img, mask = apply_realism(img, mask, rng_case, SCENE_REALISM)
    img = sensor_effects(img, depth, look, rng_frame)
    if outside is not None:
        img = dark_border(img, outside, look.border_level, rng_frame)
        mask = mask.copy()
        mask[outside] = 0
    return np.ascontiguousarray(img), mask
