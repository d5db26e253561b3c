"""Endoscopic renderer: a pinhole camera at the robot tip inside a phantom tube.

Ray casting without a 3-D grid: near the camera the tube is intersected analytically as the local
cylinder; farther away every ray is intersected with the cross-section planes of the centreline at
increasing arc length (dense near, sparse far) and the wall crossing is interpolated between the
two planes where the ray's distance to the centreline first exceeds the wall radius. All rays go
at once in vectorised numpy; converged rays retire. Rays that reach ``march_mm`` of arc length
ahead of the camera, or the end of the tube, count as not hitting (depth = ``far_mm``).

Shading: a point light at the camera with inverse-square falloff, Lambert diffuse + Blinn-Phong
specular (the half vector equals the view direction), albedo from the texture in tube coordinates
(arc length, angle), ring folds (radius and normal), vignetting, gamma 2.2 and seeded artefacts.

Lumen mask: pixels whose ray travels farther than ``mask_depth_mm`` (25 mm by default) before it
meets the wall, i.e. the dark distant part an annotator labels as lumen. ``center_px`` is the
centroid (moments) of the mask in pixel index coordinates (x = column, y = row); the optical axis
is at ((W - 1) / 2, (H - 1) / 2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from servo.sim.appearance import TEX_DS_MM, TEX_NA
from servo.sim.phantom import Phantom


@dataclass
class RenderResult:
    image_rgb: np.ndarray               # uint8 HxWx3
    mask: np.ndarray                    # uint8 HxW in {0, 1}
    depth: np.ndarray                   # float32 HxW, distance along the ray (mm)
    center_px: tuple[float, float] | None


def _bounds(march: float) -> np.ndarray:
    """Arc-length offsets (mm) ahead of the camera where the cylinder pieces start and end."""
    b = [0.0, 3.0, 7.0, 12.0, 18.0, 25.0, 33.0, 42.0, 55.0, 70.0, 90.0, 120.0]
    return np.array([x for x in b if x < march] + [march])


class Renderer:
    """Renders RGB, lumen mask, depth and lumen centre for a camera pose inside ``phantom``."""

    def __init__(self, phantom: Phantom, width: int = 320, height: int = 240,
                 fov_deg: float = 100.0, mask_depth_mm: float = 25.0, far_mm: float = 500.0,
                 march_mm: float = 90.0, vignetting: float = 0.45,
                 gamma: float = 2.2, artefacts: bool = True) -> None:
        if width < 8 or height < 8:
            raise ValueError(f"Renderer: width and height must be >= 8 px, got {width}x{height}")
        if not 10.0 <= fov_deg <= 170.0:
            raise ValueError(f"Renderer: fov_deg must be in [10, 170], got {fov_deg}")
        self.phantom = phantom
        self.width, self.height = int(width), int(height)
        self.fov_deg = float(fov_deg)
        self.mask_depth_mm = float(mask_depth_mm)
        self.far_mm = float(far_mm)
        self.artefacts = bool(artefacts)
        self.bounds = _bounds(march_mm)
        self._slope = phantom.radius_slope.astype(np.float32)
        self.focal_px = 0.5 * self.width / math.tan(math.radians(fov_deg) / 2.0)
        u = np.arange(self.width) - (self.width - 1) / 2.0
        v = np.arange(self.height) - (self.height - 1) / 2.0
        uu, vv = np.meshgrid(u, v)
        d = np.stack([uu / self.focal_px, vv / self.focal_px, np.ones_like(uu)], -1)
        d /= np.linalg.norm(d, axis=-1, keepdims=True)
        d = d.reshape(-1, 3).astype(np.float32)
        self._dx, self._dy, self._dz = (np.ascontiguousarray(d[:, k]) for k in range(3))
        r2 = (uu ** 2 + vv ** 2) / ((self.width / 2.0) ** 2 + (self.height / 2.0) ** 2)
        self._vignette = (1.0 - vignetting * r2).astype(np.float32).reshape(-1)
        x = np.linspace(0.0, 1.0, 1024, dtype=np.float32)
        self._lut = np.round(255.0 * x ** (1.0 / gamma)).astype(np.uint8)
        app = phantom.appearance
        self._tex = app.texture.reshape(-1, 3)
        self._tex_ns = app.texture.shape[0]

    # ---- ray casting and shading --------------------------------------------------------------
    def _intervals(self, s0: float) -> list[tuple[float, float, np.ndarray, np.ndarray, np.ndarray,
                                                  np.ndarray]]:
        """Cylinder pieces ahead of arc length s0: (s_a, length, c_a, axis, N, B); the first one
        is the local cylinder at the camera (tangent at s0), then chords of the centreline."""
        ph = self.phantom
        out = []
        bounds = s0 + self.bounds
        bounds = bounds[bounds <= ph.length_mm]
        if len(bounds) < 2:
            bounds = np.array([s0, ph.length_mm])
        for i in range(len(bounds) - 1):
            sa, sb = float(bounds[i]), float(bounds[i + 1])
            ka, kb = int(round(sa / ph.ds)), int(round(sb / ph.ds))
            c = ph.points[ka]
            if i == 0:
                ax = ph.tangents[ka]
            else:
                ax = ph.points[kb] - c
                ax = ax / np.linalg.norm(ax)
            n = ph.normals[ka] - np.dot(ph.normals[ka], ax) * ax
            n /= np.linalg.norm(n)
            out.append((ph.s[ka], sb - sa, c, ax, n, np.cross(ax, n)))
        return out

    def cast(self, p: np.ndarray, r: np.ndarray) -> dict[str, np.ndarray]:
        """Per-ray depth (mm along the ray, far_mm when no wall within reach), hit arc length s
        (-1 if none), angle around the centreline (rad) and cosine of incidence (folds included)."""
        ph = self.phantom
        o = np.asarray(p, dtype=np.float64)
        rt = np.asarray(r, dtype=np.float64).T          # world -> camera
        n_rays = self._dx.size
        depth = np.full(n_rays, self.far_mm, np.float32)
        s_hit = np.full(n_rays, -1.0, np.float32)
        ang = np.zeros(n_rays, np.float32)
        ndl = np.zeros(n_rays, np.float32)
        s0, _ = ph.closest(o)
        idx = np.arange(n_rays)
        dx, dy, dz = self._dx, self._dy, self._dz
        rad = float(ph.radius_mm)
        for sa, length, c, ax, nn, bb in self._intervals(s0):
            w = o - c
            wa = float(w @ ax)
            wp = w - wa * ax
            a_c, wp_c = rt @ ax, rt @ wp
            cc = float(wp @ wp) - rad * rad
            da = dx * np.float32(a_c[0]) + dy * np.float32(a_c[1]) + dz * np.float32(a_c[2])
            dw = dx * np.float32(wp_c[0]) + dy * np.float32(wp_c[1]) + dz * np.float32(wp_c[2])
            aa = np.maximum(1.0 - da * da, 1e-9)
            t = (np.sqrt(np.maximum(dw * dw - aa * cc, 0.0)) - dw) / aa
            u = wa + t * da
            hit = u <= length
            if hit.any():
                hi = idx[hit]
                th, uh, dah = t[hit], u[hit], da[hit]
                n_c, b_c = rt @ nn, rt @ bb
                dxh, dyh, dzh = dx[hit], dy[hit], dz[hit]
                dn = dxh * np.float32(n_c[0]) + dyh * np.float32(n_c[1]) + dzh * np.float32(n_c[2])
                db = dxh * np.float32(b_c[0]) + dyh * np.float32(b_c[1]) + dzh * np.float32(b_c[2])
                x = np.float32(w @ nn) + th * dn
                y = np.float32(w @ bb) + th * db
                sh = (sa + uh).astype(np.float32)
                kk = np.clip((sh * (1.0 / ph.ds)).astype(np.int64), 0, len(ph.s) - 1)
                slope = self._slope[kk]
                cos_i = ((x * dn + y * db) * np.float32(1.0 / rad) - slope * dah)
                cos_i *= 1.0 / np.sqrt(1.0 + slope * slope)
                depth[hi] = th
                s_hit[hi] = sh
                ang[hi] = np.arctan2(y, x)
                ndl[hi] = np.clip(cos_i, 0.0, 1.0)
                keep = ~hit
                idx, dx, dy, dz = idx[keep], dx[keep], dy[keep], dz[keep]
                if idx.size == 0:
                    break
        return {"depth": depth, "s": s_hit, "angle": ang, "cos": ndl}

    def trace(self, p: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distance along each ray to the wall (mm, far_mm if none) and the hit arc length s."""
        g = self.cast(p, r)
        return g["depth"], g["s"]

    def shade(self, g: dict[str, np.ndarray]) -> np.ndarray:
        """Linear-RGB radiance (N, 3) float32 of every ray from ``cast`` (0 where no hit)."""
        app = self.phantom.appearance
        s, th, ndl = g["s"], g["depth"], g["cos"]
        ia = (g["angle"] * np.float32(TEX_NA / (2 * np.pi))).astype(np.int64) % TEX_NA
        i_s = np.clip((s * np.float32(1.0 / TEX_DS_MM)).astype(np.int64), 0, self._tex_ns - 1)
        albedo = self._tex[i_s * TEX_NA + ia]
        spec = ndl.copy()
        for _ in range(int(round(math.log2(max(app.shininess, 1))))):
            spec *= spec
        fall = np.minimum((np.float32(app.light_mm) / np.maximum(th, 1e-3)) ** 2, 4.0)
        fall *= self._vignette * np.float32(app.gain)
        fall[s < 0] = 0.0
        dif = (np.float32(app.ambient) + np.float32(app.diffuse) * ndl) * fall
        col = albedo * dif[:, None]
        col += (np.float32(app.specular) * spec * fall)[:, None]
        return col

    def render(self, p: np.ndarray, r: np.ndarray, seed: int = 0, t: int = 0) -> RenderResult:
        """Render the view from camera position ``p`` (3,) mm with rotation ``r`` (3,3) (columns:
        camera x right, y down, z forward). ``seed`` and frame index ``t`` seed the artefacts."""
        r = np.asarray(r, dtype=float)
        if r.shape != (3, 3) or np.asarray(p).shape != (3,):
            raise ValueError(f"Renderer.render: expected p (3,) and R (3,3), got "
                             f"{np.asarray(p).shape} and {r.shape}")
        h, w = self.height, self.width
        g = self.cast(p, r)
        depth = g["depth"]
        rad = self.shade(g)
        art = self.phantom.appearance.artefacts
        rng = np.random.default_rng([int(seed), int(t), 5]) if self.artefacts else None
        if rng is not None and art.flicker > 0:
            rad *= np.float32(1.0 + art.flicker * rng.uniform(-1.0, 1.0))
        img = self._lut[(np.clip(rad, 0.0, 1.0) * 1023.0).astype(np.int32)].reshape(h, w, 3)
        if rng is not None:
            img = self._artefacts(img, rng)
        depth = depth.reshape(h, w)
        mask = (depth > self.mask_depth_mm).astype(np.uint8)
        return RenderResult(img, mask, depth, mask_center(mask))

    def _artefacts(self, img: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        art = self.phantom.appearance.artefacts
        if art.blur_prob > 0 and rng.uniform() < art.blur_prob:
            k = int(rng.integers(1, 3)) * 2 + 1
            img = cv2.GaussianBlur(img, (k, k), 0)
        for _ in range(int(rng.integers(0, art.bubbles + 1)) if art.bubbles > 0 else 0):
            cx, cy = int(rng.integers(0, self.width)), int(rng.integers(0, self.height))
            rad = int(rng.integers(2, max(3, self.width // 30)))
            cv2.circle(img, (cx, cy), rad, (235, 235, 235), 1, cv2.LINE_AA)
            cv2.circle(img, (cx - rad // 3, cy - rad // 3), max(1, rad // 4), (255, 255, 255), -1)
        if art.noise_std > 0:
            noise = rng.normal(0.0, art.noise_std * 255.0, size=(self.height, self.width, 1))
            img = np.clip(img + noise.astype(np.float32), 0, 255).astype(np.uint8)
        return img


def mask_center(mask: np.ndarray) -> tuple[float, float] | None:
    """Centroid (x, y) px of a {0,1} mask from its moments; None if empty."""
    m = cv2.moments(mask, binaryImage=True)
    if m["m00"] <= 0:
        return None
    return float(m["m10"] / m["m00"]), float(m["m01"] / m["m00"])
