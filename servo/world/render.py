"""Endoscopic renderer: a pinhole camera at the robot tip inside a phantom tube.

Ray casting without a 3-D grid: the tube ahead of the camera is split into cylinder pieces (the
local cylinder at the camera for the first 3 mm of arc length, then chords of the centreline of
4-15 mm, shorter near the camera) and every ray is intersected analytically with them in order;
a ray hits the piece whose exit point lies within that piece's length. For the paths here (radius
of curvature >= 150 mm) hit points lie within about 0.1 mm of the true wall (tested against a
brute-force reference).
All rays go at once in vectorised numpy; converged rays retire. Rays that pass ``march_mm`` of
arc length ahead of the camera, or the end of the tube, count as not hitting (depth = far_mm).
Folds change the shading normals, not the geometry.

Shading: a point light at the camera with inverse-square falloff, Lambert diffuse + Blinn-Phong
specular (the half vector equals the view direction), albedo from the texture in tube coordinates
(arc length, angle), ring folds (normals), vignetting, an exposure tone curve, gamma 2.2 and
seeded artefacts.

The opening: the tube ends at z = 0 in the face of its mould. A camera in front of it (z < 0)
sees the face (the plane z = 0, ``MOULD_HALF_MM`` to each side, with the phantom's texture and
the same shading), the mouth and, through it, the tube; rays that miss the mould, or leave the tube
backwards through the opening, see the room (uniform, dimly lit: ``ROOM_RADIANCE``; never lumen).

Lumen mask: pixels whose ray enters the tube and travels farther than ``mask_depth_mm`` (25 mm by
default, measured from the camera) before it meets the wall, i.e. the dark distant part an
annotator labels as lumen. ``center_px`` is the
centroid (moments) of the mask in pixel index coordinates (x = column, y = row); the optical axis
is at ((W - 1) / 2, (H - 1) / 2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from deploy.center import mask_center
from deploy.fov.shapes import scope_border
from servo.world.appearance import TEX_DS_MM, TEX_LEN_MM, TEX_MAX, TEX_NA
from servo.world.endoscope import EndoscopeLook, EndoscopeShader, finish_frame
from servo.world.phantom import MOULD_HALF_MM, Phantom

LUT_SCALE = 1024.0   # tone-curve table entries per unit of linear radiance
LUT_SIZE = 4096
MIN_DEPTH_MM = 0.1   # a camera pushed out of the tube sees the wall at this distance
ROOM_RADIANCE = 0.12  # linear radiance of the lit room seen past the mould (not lumen-dark)


@dataclass
class RenderResult:
    image_rgb: np.ndarray               # uint8 HxWx3
    mask: np.ndarray                    # uint8 HxW in {0, 1}
    depth: np.ndarray                   # float32 HxW, distance along the ray (mm)
    center_px: tuple[float, float] | None


def _bounds(march: float) -> np.ndarray:
    """Arc-length offsets (mm) ahead of the camera where the cylinder pieces start and end."""
    b = [0.0, 3.0, 7.0, 12.0, 18.0, 25.0, 33.0, 42.0, 52.0, 64.0, 77.0, 90.0, 105.0, 120.0]
    return np.array([x for x in b if x < march] + [march])


class Renderer:
    """Renders RGB, lumen mask, depth and lumen centre for a camera pose inside ``phantom``."""

    def __init__(self, phantom: Phantom, width: int = 320, height: int = 240,
                 fov_deg: float = 100.0, mask_depth_mm: float = 25.0, far_mm: float = 500.0,
                 march_mm: float = 90.0, vignetting: float = 0.45,
                 gamma: float = 2.2, artefacts: bool = True, border: str = "none",
                 border_radius: float = 0.8, look: EndoscopeLook | None = None) -> None:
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
        self._inv_norm = (1.0 / np.sqrt(1.0 + phantom.radius_slope ** 2)).astype(np.float32)
        self._noise: np.ndarray | None = None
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
        # tone curve (exposure 1 - exp(-1.4 x), then gamma) over linear radiance [0, 4]
        x = np.arange(LUT_SIZE, dtype=np.float64) / LUT_SCALE
        self._lut = np.round(255.0 * (1.0 - np.exp(-1.4 * x)) ** (1.0 / gamma)).astype(np.uint8)
        app = phantom.appearance
        self._tex = app.texture.reshape(-1, 3)
        self._tex_ns = app.texture.shape[0]
        self._outside = self._border(border, border_radius)
        # the video-endoscope look (servo/world/endoscope.py) replaces the shading below
        self.look = look
        self._shader = None if look is None else EndoscopeShader(
            look, self._dz, self.width, self.height, app.texture, phantom.seed)

    # ---- ray casting and shading --------------------------------------------------------------
    def _intervals(self, s0: float) -> tuple[np.ndarray, ...]:
        """Cylinder pieces ahead of arc length s0 as arrays: start s (K,), length (K,), axis point
        c (K,3), axis a (K,3), normal N (K,3), binormal B (K,3). The first piece is the local
        cylinder at the camera (tangent at s0), the others are chords of the centreline."""
        ph = self.phantom
        bounds = s0 + self.bounds
        bounds = bounds[bounds <= ph.length_mm]
        if len(bounds) < 2:
            bounds = np.array([s0, ph.length_mm])
        k = np.round(bounds / ph.ds).astype(np.int64)
        ka, kb = k[:-1], k[1:]
        c = ph.points[ka]
        ax = ph.points[kb] - c
        ax[0] = ph.tangents[ka[0]]
        ax /= np.linalg.norm(ax, axis=1, keepdims=True)
        n = ph.normals[ka]
        n = n - np.sum(n * ax, axis=1, keepdims=True) * ax
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        return ph.s[ka], np.diff(bounds), c, ax, n, np.cross(ax, n)

    def cast(self, p: np.ndarray, r: np.ndarray) -> dict[str, np.ndarray]:
        """Per-ray depth (mm along the ray, far_mm when no wall within reach), hit arc length s
        (-1 if none), angle around the centreline (rad), cosine of incidence (folds included),
        ``kind`` (0 nothing: the room behind the phantom; 1 through the tube; 2 the mould face)
        and the texture coordinate ``s_tex`` (mm)."""
        ph = self.phantom
        o = np.asarray(p, dtype=np.float64)
        n_rays = self._dx.size
        depth = np.full(n_rays, self.far_mm, np.float32)
        s_hit = np.full(n_rays, -1.0, np.float32)
        s_tex = np.full(n_rays, -1.0, np.float32)
        ang = np.zeros(n_rays, np.float32)
        ndl = np.zeros(n_rays, np.float32)
        kind = np.ones(n_rays, np.uint8)
        r = np.asarray(r, dtype=np.float64)               # world vectors in camera coordinates
        idx = None
        dx, dy, dz = self._dx, self._dy, self._dz
        w0 = o - ph.points[0]
        a0 = float(w0 @ ph.tangents[0])
        if a0 < 0:  # camera in front of the mould face: rays meet the plane of the opening
            tc, nc0, bc0 = (ph.tangents[0] @ r, ph.normals[0] @ r, ph.binormals[0] @ r)
            dt = (dx * tc[0] + dy * tc[1] + dz * tc[2]).astype(np.float32)
            fwd = dt > 1e-6
            tp = np.where(fwd, -a0 / np.maximum(dt, 1e-6), 0.0).astype(np.float32)
            x = np.float32(w0 @ ph.normals[0]) + tp * (dx * nc0[0] + dy * nc0[1] + dz * nc0[2])
            y = np.float32(w0 @ ph.binormals[0]) + tp * (dx * bc0[0] + dy * bc0[1] + dz * bc0[2])
            rho2 = x * x + y * y
            mouth = fwd & (rho2 < np.float32(ph.radius_mm ** 2))
            face = fwd & ~mouth & (np.abs(x) <= MOULD_HALF_MM) & (np.abs(y) <= MOULD_HALF_MM)
            kind[:] = 0
            kind[face] = 2
            kind[mouth] = 1
            depth[face] = tp[face]
            s_tex[face] = np.float32(TEX_LEN_MM - 1.0) - (np.sqrt(rho2[face]) - np.float32(ph.radius_mm))
            ang[face] = np.arctan2(y[face], x[face])
            ndl[face] = dt[face]
            idx = np.flatnonzero(mouth)
            dx, dy, dz = dx[idx], dy[idx], dz[idx]
        s0, _ = ph.closest(o)
        sa_all, length_all, c_all, ax_all, n_all, b_all = self._intervals(s0)
        w_all = o - c_all                                  # camera relative to each axis point
        wa_all = np.sum(w_all * ax_all, axis=1)
        wp_all = w_all - wa_all[:, None] * ax_all
        cc_all = np.sum(wp_all * wp_all, axis=1) - float(ph.radius_mm) ** 2
        a_c, wp_c = (ax_all @ r).astype(np.float32), (wp_all @ r).astype(np.float32)
        n_c, b_c = (n_all @ r).astype(np.float32), (b_all @ r).astype(np.float32)
        wn_all, wb_all = np.sum(w_all * n_all, axis=1), np.sum(w_all * b_all, axis=1)
        inv_r = np.float32(1.0 / ph.radius_mm)
        n_tube = n_rays if idx is None else idx.size
        for j in range(len(sa_all) if n_tube else 0):
            ac, wc = a_c[j], wp_c[j]
            da = dx * ac[0] + dy * ac[1] + dz * ac[2]
            dw = dx * wc[0] + dy * wc[1] + dz * wc[2]
            aa = np.maximum(np.float32(1.0) - da * da, np.float32(1e-9))
            disc = dw * dw - aa * np.float32(cc_all[j])
            t = (np.sqrt(np.maximum(disc, np.float32(0.0))) - dw) / aa
            np.maximum(t, np.float32(MIN_DEPTH_MM), out=t)  # camera outside the tube: in the wall
            u = np.float32(wa_all[j]) + t * da
            hit = u <= np.float32(length_all[j])
            if not hit.any():
                continue
            all_hit = bool(hit.all())
            if all_hit:
                hi, th, uh, dah, dxh, dyh, dzh = idx, t, u, da, dx, dy, dz
            else:
                hi = np.flatnonzero(hit) if idx is None else idx[hit]
                th, uh, dah, dxh, dyh, dzh = t[hit], u[hit], da[hit], dx[hit], dy[hit], dz[hit]
            nc, bc = n_c[j], b_c[j]
            dn = dxh * nc[0] + dyh * nc[1] + dzh * nc[2]
            db = dxh * bc[0] + dyh * bc[1] + dzh * bc[2]
            x = np.float32(wn_all[j]) + th * dn
            y = np.float32(wb_all[j]) + th * db
            sh = np.float32(sa_all[j]) + uh
            kk = np.clip((sh * np.float32(1.0 / ph.ds)).astype(np.int32), 0, len(ph.s) - 1)
            slope = self._slope[kk]
            cos_i = ((x * dn + y * db) * inv_r - slope * dah) * self._inv_norm[kk]
            sel = slice(None) if hi is None else hi
            depth[sel] = th
            s_hit[sel] = sh
            ang[sel] = np.arctan2(y, x)
            ndl[sel] = np.clip(cos_i, 0.0, 1.0)
            if all_hit:
                break
            keep = ~hit
            idx = np.flatnonzero(keep) if idx is None else idx[keep]
            dx, dy, dz = dx[keep], dy[keep], dz[keep]
        out_back = (kind == 1) & (s_hit < 0) & (depth < self.far_mm)
        if out_back.any():  # out through the opening (camera inside, looking back): the room
            kind[out_back], depth[out_back], ndl[out_back] = 0, self.far_mm, 0.0
        tube = kind == 1
        s_tex[tube] = s_hit[tube]
        return {"depth": depth, "s": s_hit, "angle": ang, "cos": ndl, "kind": kind, "s_tex": s_tex}

    def trace(self, p: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distance along each ray to the wall (mm, far_mm if none) and the hit arc length s."""
        g = self.cast(p, r)
        return g["depth"], g["s"]

    def shade(self, g: dict[str, np.ndarray], gain: float = 1.0) -> np.ndarray:
        """Linear-RGB radiance (N, 3) float32 of every ray from ``cast`` (0 where no hit);
        vignetting included, ``gain`` scales the light (flicker)."""
        app = self.phantom.appearance
        s, th, ndl = g.get("s_tex", g["s"]), g["depth"], g["cos"]
        ia = (g["angle"] * np.float32(TEX_NA / (2 * np.pi))).astype(np.int32) & (TEX_NA - 1)
        i_s = np.clip((s * np.float32(1.0 / TEX_DS_MM)).astype(np.int32), 0, self._tex_ns - 1)
        i_s *= TEX_NA
        i_s += ia
        albedo = np.take(self._tex, i_s, axis=0).astype(np.float32)
        spec = ndl * ndl
        for _ in range(int(round(math.log2(max(app.shininess, 2)))) - 1):
            spec *= spec
        fall = np.float32(app.light_mm) / th
        fall *= fall
        np.minimum(fall, np.float32(8.0), out=fall)
        fall *= self._vignette
        fall *= np.float32(app.gain * gain)
        fall[s < 0] = 0.0                      # no surface: the dark room
        dif = (np.float32(app.ambient) + np.float32(app.diffuse) * ndl) * fall
        dif *= np.float32(1.0 / TEX_MAX)
        albedo *= dif[:, None]
        spec *= np.float32(app.specular)
        spec *= fall
        albedo += spec[:, None]
        kind = g.get("kind")
        if kind is not None:
            albedo[kind == 0] = np.float32(ROOM_RADIANCE * gain) * self._vignette[kind == 0, None]
        return albedo

    def render(self, p: np.ndarray, r: np.ndarray, seed: int = 0, t: int = 0) -> RenderResult:
        """Render the view from camera position ``p`` (3,) mm with rotation ``r`` (3,3) (columns:
        camera x right, y down, z forward). ``seed`` and frame index ``t`` seed the artefacts."""
        r = np.asarray(r, dtype=float)
        if r.shape != (3, 3) or np.asarray(p).shape != (3,):
            raise ValueError(f"Renderer.render: expected p (3,) and R (3,3), got "
                             f"{np.asarray(p).shape} and {r.shape}")
        h, w = self.height, self.width
        g = self.cast(p, r)
        if self._shader is not None:
            return self._render_look(g, seed, t)
        art = self.phantom.appearance.artefacts
        rng = np.random.default_rng([int(seed), int(t), 5]) if self.artefacts else None
        gain = 1.0
        if rng is not None and art.flicker > 0:
            gain = 1.0 + art.flicker * float(rng.uniform(-1.0, 1.0))
        rad = self.shade(g, gain)
        rad *= np.float32(LUT_SCALE)
        np.minimum(rad, np.float32(LUT_SIZE - 1), out=rad)
        img = np.take(self._lut, rad.astype(np.int16)).reshape(h, w, 3)
        if self._outside is not None:  # the scope's black border: never lumen
            img[self._outside] = 0
        if rng is not None:
            img = self._artefacts(img, rng)
        depth = g["depth"].reshape(h, w)
        mask = ((depth > self.mask_depth_mm) & (g["kind"] == 1).reshape(h, w)).view(np.uint8)
        if self._outside is not None:
            mask = mask.copy()
            mask[self._outside] = 0
        return RenderResult(img, mask, depth, mask_center(mask))

    def _render_look(self, g: dict[str, np.ndarray], seed: int, t: int) -> RenderResult:
        """render() with the video-endoscope look (the same geometry, label rule and FOV)."""
        h, w = self.height, self.width
        img = self._shader.image(g, np.random.default_rng([int(seed), int(t), 5]))
        depth = g["depth"].reshape(h, w)
        mask = ((depth > self.mask_depth_mm) & (g["kind"] == 1).reshape(h, w)).view(np.uint8)
        img, mask = finish_frame(img, mask, depth, self.look, self._outside, seed, t)
        return RenderResult(img, mask, depth, mask_center(mask))

    def _border(self, kind: str, radius: float) -> np.ndarray | None:
        """Pixels outside a real scope's field of view (``border`` circle | octagon, radius as a
        fraction of half the image diagonal), or None for ``none``."""
        if kind == "none":
            return None
        if kind not in ("circle", "octagon") or not 0.3 <= radius <= 1.0:
            raise ValueError(f"Renderer: border {kind!r} radius {radius}: expected none|circle|"
                             f"octagon and a radius in [0.3, 1] of half the diagonal")

        return scope_border((self.height, self.width), kind, radius)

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
            if self._noise is None:  # a fixed bank of noise; each frame takes a random window
                bank = np.random.default_rng(12345).normal(
                    0.0, art.noise_std * 255.0, size=(2 * self.height, self.width, 1))
                self._noise = np.repeat(np.round(bank), 3, axis=2).astype(np.int16)
            o = int(rng.integers(0, self.height))
            img = cv2.add(img, self._noise[o:o + self.height], dtype=cv2.CV_8U)
        return img


