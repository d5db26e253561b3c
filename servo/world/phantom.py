"""Phantoms: a tube of inner diameter 15 mm around a smooth 3-D centreline, plus an appearance.

World frame (mm): z = stage/insertion axis, x = lateral right, y = down. The tube ends at the
opening z = 0 in the face of its mould (the plane z = 0, ``MOULD_HALF_MM`` to each side); in front
of it (z < 0) is free space where the robot starts, as on the paper's bench (tip at the opening,
steerable segment outside). Every centreline starts at the opening heading along +z (s = 0 there);
the paper's paths run about 130 mm along z and continue straight for ``TAIL_MM`` (what the camera
sees beyond the end of the path). ``clearance`` is the signed distance of a point to the phantom's
solid (tube wall and mould face), used by the contact model (servo.world.contact).

Paths (all in the x-z plane, y = 0 except random ones):
  A  straight.
  B  straight to z = 50, then a left arc (towards -x) of radius 200 mm up to z = 130
     (23.6 deg heading, lateral offset -16.7 mm at z = 130), then straight.
  C  mirror image of B (right, +x).
  D  S curve: straight to z = 30, left arc R = 200 mm over 50 mm of z (14.5 deg), right arc
     R = 200 mm back to heading 0 at z = 130 (lateral offset -12.7 mm), then straight.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from servo.world.appearance import Appearance, make_appearance

RADIUS_MM = 7.5
SLEEVE_MM = 0.0        # no entry sleeve any more: the tube starts at the opening z = 0
MOULD_HALF_MM = 40.0   # the mould face around the opening: a square of 80 mm
TRAVEL_MM = 130.0
TAIL_MM = 100.0
DS_MM = 0.25
PAPER_PATHS = ("A", "B", "C", "D")
ARC_RADIUS_MM = 200.0


def _integrate(yaw: np.ndarray, pitch: np.ndarray, ds: float) -> tuple[np.ndarray, np.ndarray]:
    """Points and unit tangents of a curve from heading angles (rad) sampled every ``ds`` mm."""
    t = np.stack([np.sin(yaw) * np.cos(pitch), np.sin(pitch), np.cos(yaw) * np.cos(pitch)], 1)
    pts = np.zeros_like(t)
    pts[0] = (0.0, 0.0, -SLEEVE_MM)
    pts[1:] = pts[0] + np.cumsum(0.5 * (t[1:] + t[:-1]) * ds, axis=0)
    return pts, t


def _frames(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotation-minimising (parallel transport) normals N and binormals B along tangents t."""
    n = np.zeros_like(t)
    n[0] = (1.0, 0.0, 0.0)
    for i in range(1, len(t)):
        v = n[i - 1] - np.dot(n[i - 1], t[i]) * t[i]
        n[i] = v / np.linalg.norm(v)
    b = np.cross(t, n)
    return n, b


@dataclass
class Phantom:
    """A tube around a centreline sampled every ``ds`` mm of arc length ``s`` (s = 0 at the
    opening). ``radius_profile`` is the wall radius at each sample (folds make it vary)."""

    name: str
    points: np.ndarray          # (n, 3) mm
    tangents: np.ndarray        # (n, 3) unit
    appearance: Appearance
    radius_mm: float = RADIUS_MM
    ds: float = DS_MM
    seed: int = 0
    normals: np.ndarray = field(init=False)
    binormals: np.ndarray = field(init=False)
    s: np.ndarray = field(init=False)
    radius_profile: np.ndarray = field(init=False)
    radius_slope: np.ndarray = field(init=False)
    _z: np.ndarray = field(init=False, repr=False)
    _z_monotonic: bool = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.normals, self.binormals = _frames(self.tangents)
        self.s = np.arange(len(self.points)) * self.ds
        self.radius_profile = self.radius_mm * (1.0 - self.appearance.fold_profile(self.s))
        self.radius_slope = np.gradient(self.radius_profile, self.ds)
        self._z = self.points[:, 2].copy()
        self._z_monotonic = bool(np.all(np.diff(self._z) > 0))

    @property
    def length_mm(self) -> float:
        """Arc length of the whole centreline (path and tail), mm."""
        return float(self.s[-1])

    @property
    def s_opening(self) -> float:
        """Arc length at the opening z = 0 (where the robot tip starts), mm: 0 (no sleeve)."""
        return SLEEVE_MM

    def entry_coords(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(axial mm, lateral mm) of points (..., 3) in the frame of the opening: axial along the
        entry tangent from the opening (negative in front of the face), lateral from its axis."""
        w = np.asarray(p, dtype=float) - self.points[0]
        a = w @ self.tangents[0]
        lat = np.linalg.norm(w - a[..., None] * self.tangents[0], axis=-1)
        return a, lat

    def axis_error(self, p: np.ndarray) -> float:
        """Distance (mm) from ``p`` (3,) to the centreline, extended straight back through the
        opening for points in front of the face (there: the lateral distance from the axis)."""
        a, lat = self.entry_coords(p)
        if a < 0:
            return float(lat)
        return self.closest(p)[1]

    def nearest_index(self, pts: np.ndarray) -> np.ndarray:
        """Index (N,) of the centreline sample nearest to each of the points (N, 3) mm."""
        pts = np.asarray(pts, dtype=float).reshape(-1, 3)
        cl, lo = self.points, 0
        if self._z_monotonic:  # only the centreline samples near the points can be the closest
            lo = int(np.searchsorted(self._z, pts[:, 2].min() - 2.0 * self.radius_mm - 5.0))
            hi = int(np.searchsorted(self._z, pts[:, 2].max() + 2.0 * self.radius_mm + 5.0))
            lo = max(lo - 1, 0)
            hi = max(hi + 1, lo + 2)
            win = self._point_windows(pts)
            if win is not None and win[1] < hi - lo:
                return self._nearest_in_windows(pts, *win)
            cl = cl[lo: hi]
        d2 = np.sum((pts[:, None, :] - cl[None, :, :]) ** 2, axis=2)
        return lo + np.argmin(d2, axis=1)

    def _point_windows(self, pts: np.ndarray) -> tuple[np.ndarray, int] | None:
        """Per point, the centreline samples that can be its nearest (z monotonic): the sample
        at the point's z is at some distance r0, and a nearer sample c has |z_c - z_p| <=
        |c - p| <= r0. Returns (first index (N,), window length) or None (a point far from the
        centreline: one common window is cheaper)."""
        z, n = self._z, len(self._z)
        pz = pts[:, 2]
        i0 = np.minimum(np.searchsorted(z, pz), n - 1)
        r0 = np.sqrt(np.sum((pts - self.points[i0]) ** 2, axis=1)) * (1.0 + 1e-9) + 1e-9
        first = np.maximum(np.searchsorted(z, pz - r0, side="left") - 1, 0)
        last = np.minimum(np.searchsorted(z, pz + r0, side="right") + 1, n)
        width = int(np.max(last - first))
        return (first, width) if width <= 4 * self.radius_mm / self.ds else None

    def _nearest_in_windows(self, pts: np.ndarray, first: np.ndarray, width: int) -> np.ndarray:
        idx = np.minimum(first[:, None] + np.arange(width), len(self._z) - 1)     # (N, W)
        d2 = np.sum((pts[:, None, :] - self.points[idx]) ** 2, axis=2)
        return idx[np.arange(len(pts)), np.argmin(d2, axis=1)]

    def axis_offset(self, pts: np.ndarray, idx: np.ndarray | None = None) -> np.ndarray:
        """Offset vectors (N, 3) mm of points (N, 3) from the centreline: from the nearest
        sample's tangent line (the local axis), so |offset| is the distance to the centreline
        to second order in the sample spacing (smooth, unlike the distance to the samples)."""
        pts = np.asarray(pts, dtype=float).reshape(-1, 3)
        idx = self.nearest_index(pts) if idx is None else idx
        w = pts - self.points[idx]
        t = self.tangents[idx]
        return w - np.sum(w * t, axis=1, keepdims=True) * t

    def clearance(self, pts: np.ndarray) -> np.ndarray:
        """Signed distance (mm) from points (N, 3) to the phantom's solid (tube wall beyond the
        opening, mould face z = 0 around it): > 0 free, < 0 inside the wall or the mould.
        Inside the tube: R - e (e the distance to the centreline, ``axis_offset``); in front of
        the face: the distance to the face (outside the mouth) or to the mouth's rim."""
        pts = np.asarray(pts, dtype=float).reshape(-1, 3)
        a, lat = self.entry_coords(pts)
        r = self.radius_mm
        tube = a >= 0
        inside = np.zeros(len(pts))        # only the points beyond the opening need the axis
        if tube.any():
            inside[tube] = r - np.linalg.norm(self.axis_offset(pts[tube]), axis=1)
        front = np.where(lat >= r, -a, np.hypot(a, r - lat))
        out = np.where(tube, inside, front)
        beside = (a < 0) & (lat > MOULD_HALF_MM)      # beside the mould: free space
        return np.where(beside, 1e3, out)

    def centerline_points(self, n: int, z_min: float = 0.0, z_max: float = TRAVEL_MM) -> np.ndarray:
        """``n`` points (n, 3) mm evenly spaced in arc length along the centreline between the
        planes z = z_min and z = z_max (default: the 130 mm path from the opening)."""
        if n < 2:
            raise ValueError(f"centerline_points: n must be >= 2, got {n}")
        sel = (self.points[:, 2] >= z_min) & (self.points[:, 2] <= z_max)
        if not sel.any():
            raise ValueError(f"centerline_points: no centreline between z={z_min} and z={z_max}")
        s = self.s[sel]
        q = np.linspace(s[0], s[-1], n)
        return np.stack([np.interp(q, self.s, self.points[:, k]) for k in range(3)], 1)

    def closest(self, p: np.ndarray) -> tuple[float, float]:
        """(s mm, distance mm) of the centreline point closest to ``p`` (3,) mm."""
        p = np.asarray(p, dtype=float)
        d2 = np.sum((self.points - p) ** 2, axis=1)
        i = int(np.argmin(d2))
        # refine on the neighbouring segment
        j = min(max(i, 1), len(self.points) - 2)
        best_s, best_d = self.s[i], float(np.sqrt(d2[i]))
        for a in (j - 1, j):
            seg = self.points[a + 1] - self.points[a]
            u = float(np.clip(np.dot(p - self.points[a], seg) / np.dot(seg, seg), 0.0, 1.0))
            d = float(np.linalg.norm(p - self.points[a] - u * seg))
            if d < best_d:
                best_s, best_d = self.s[a] + u * self.ds, d
        return float(best_s), best_d

    def frame_at(self, s: float) -> tuple[np.ndarray, np.ndarray]:
        """(point (3,), rotation (3,3) with columns N, B, T) of the centreline at arc length s;
        s < 0 extends the entry axis straight out in front of the opening."""
        i = int(np.clip(round(s / self.ds), 0, len(self.s) - 1))
        p = self.points[i].copy()
        if s < 0:
            p = self.points[0] + s * self.tangents[0]
        return p, np.stack([self.normals[i], self.binormals[i], self.tangents[i]], 1)

    def radius_at(self, s: np.ndarray | float) -> np.ndarray:
        """Wall radius (mm, folds included) at arc length(s) s."""
        return np.interp(s, self.s, self.radius_profile)


def _paper_yaw(name: str, s: np.ndarray) -> np.ndarray:
    """Heading (rad, positive towards +x) along arc length s for the paper's paths."""
    z = s - SLEEVE_MM  # z of a straight path; arcs start where z(s) = s - SLEEVE_MM holds
    r = ARC_RADIUS_MM
    if name == "A":
        return np.zeros_like(s)
    if name in ("B", "C"):
        phi = np.arcsin((TRAVEL_MM - 50.0) / r)
        yaw = np.clip((z - 50.0) / r, 0.0, phi)
        return -yaw if name == "B" else yaw
    if name == "D":
        phi = np.arcsin(50.0 / r)
        arc = r * phi
        u = z - 30.0
        yaw = np.where(u < arc, np.clip(u / r, 0.0, phi), np.clip(phi - (u - arc) / r, 0.0, phi))
        return -yaw
    raise ValueError(f"paper_phantom: name must be one of {PAPER_PATHS}, got {name!r}")


def paper_phantom(name: str, hue: float | None = None, seed: int = 0, **appearance) -> Phantom:
    """One of the paper's paths A (straight), B (left), C (right), D (S); ``hue`` in degrees
    (default: a training hue picked by ``seed``). Extra keywords go to ``make_appearance``."""
    name = str(name).upper()
    n = int(round((SLEEVE_MM + TRAVEL_MM * 1.15 + TAIL_MM) / DS_MM)) + 1
    s = np.arange(n) * DS_MM
    yaw = _paper_yaw(name, s)
    pts, tan = _integrate(yaw, np.zeros_like(s), DS_MM)
    app = make_appearance(seed=seed, hue=hue, **appearance)
    return Phantom(name=name, points=pts, tangents=tan, appearance=app, seed=seed)


def _smooth_curvature(rng: np.random.Generator, s: np.ndarray, kmax: float) -> np.ndarray:
    """A smooth random curvature profile (1/mm), ramped up over the first 20 mm, |k| <= kmax."""
    k = np.zeros_like(s)
    for _ in range(3):
        wl = rng.uniform(60.0, 200.0)
        k += rng.uniform(-1.0, 1.0) * np.sin(2 * np.pi * s / wl + rng.uniform(0, 2 * np.pi))
    k *= kmax / 3.0  # three unit sinusoids: |k| <= kmax
    ramp = np.clip((s - SLEEVE_MM) / 20.0, 0.0, 1.0)
    return k * ramp


def random_phantom(seed: int, hue: float | None = None, max_curvature: float = 1 / 150.0,
                   **appearance) -> Phantom:
    """A random smooth path (curving in both planes, |curvature| <= max_curvature 1/mm) with a
    random appearance, all from ``seed``."""
    rng = np.random.default_rng([seed, 7])
    n = int(round((SLEEVE_MM + TRAVEL_MM * 1.15 + TAIL_MM) / DS_MM)) + 1
    s = np.arange(n) * DS_MM
    yaw = np.cumsum(_smooth_curvature(rng, s, max_curvature)) * DS_MM
    pitch = np.cumsum(_smooth_curvature(rng, s, 0.6 * max_curvature)) * DS_MM
    pts, tan = _integrate(yaw, pitch, DS_MM)
    app = make_appearance(seed=seed, hue=hue, **appearance)
    return Phantom(name=f"R{seed}", points=pts, tangents=tan, appearance=app, seed=seed)
