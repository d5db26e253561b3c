"""Wall contact of the robot with the phantom: quasi-static, solved once per physics step.

The phantom is soft silicone held in a rigid mould; the robot is a steerable segment of radius
``robot_radius_mm`` on a rigid body. Nothing passes through the wall:

* Geometry: the segment's backbone is sampled at arc fractions ``SEGMENT_FRACTIONS`` (the tip
  last). A sample at signed clearance c from the phantom's solid (``Phantom.clearance``: tube wall
  or mould face) penetrates by pen = r_robot - c; the indentation is d = max(0, max_i pen_i).
* Wall: linear elastic up to ``max_indent_mm`` (the silicone's compressible thickness, then the
  rigid mould): normal force F = k_w d for d < d_max (Hertz-free linear spring, the usual
  penalty model of soft-tissue contact; e.g. Duriez 2013); at d = d_max the mould carries any
  further load (a unilateral constraint).
* Segment: the tendons command the constant-curvature bend theta_c (2,) rad, i.e. a uniform
  moment M = EI theta_c / L (bending stiffness EI, ``bending_stiffness_nmm2``). The contact force
  bends the segment back to the effective bend theta whose constant-curvature shape gives the
  backbone (a lumped rotational spring K_b = EI / L, the pseudo-rigid-body view of Howell 2001).
  Quasi-static equilibrium minimises E(theta) = 1/2 K_b |theta - theta_c|^2 + 1/2 k_w d(theta)^2
  subject to d(theta) <= d_max, continued from the previous step's theta. Each iteration moves
  along the level set of d (its osculating circle: the feasible set of bends is about a disc) and
  then solves the normal equation with d linearised, d ~ d0 + |g| x (g = dd/dtheta):
      K_b (x - a_n) + k_w |g| (d0 + |g| x) = 0,   x limited so that d <= d_max,
  where a_n is the normal component of theta_c - theta. The contact force is k_w d below d_max and
  K_b |theta_c - theta| / |g| (what the mould carries) at it.
* Tip pivot: a segment under the uniform tendon moment and a tip force F (Euler-Bernoulli,
  Timoshenko & Gere) has tip displacement theta_c L/2 - F L^3/(3 EI) and tip angle
  theta_c - F L^2/(2 EI); holding the displacement at that of theta gives the tip angle
  theta + TIP_PIVOT (theta_c - theta) with TIP_PIVOT = 1/4. The camera looks along that angle:
  a tip held by the wall still turns a little when the tendons pull.
* Friction (Coulomb, coefficient mu_f): inserting against the wall costs the axial force
  mu_f F; beyond the insertion's thrust ``stall_force_n`` the stage stalls (the tip sticks),
  below it the tip slides along the wall (it follows the constraint above). Friction against the
  bending motion is not modelled.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from servo.configcheck import checked_keys

#: Backbone samples (fractions of the segment length from its base) that meet the wall: the
#: distal half and the tip. The rigid body and the proximal half run on the straight stage axis,
#: which path D's S-curve leaves by up to 7.5 mm near the goal; there the real phantom (soft,
#: "easy to bend") gives way, which this model does not represent: they are not checked.
SEGMENT_FRACTIONS = (0.5, 0.75, 1.0)
#: Fraction of the blocked bend theta_c - theta by which the held tip still turns (beam theory).
TIP_PIVOT = 0.25


@dataclass
class ContactParams:
    """Wall and friction parameters (configs/phantom/default.yaml ``wall``). Units in the names."""

    stiffness_n_mm: float = 0.3       # silicone wall: normal force per mm of indentation
    max_indent_mm: float = 1.5        # then the rigid mould: nothing indents further
    friction: float = 0.4             # Coulomb coefficient, robot on silicone

    @classmethod
    def from_dict(cls, d: dict | None) -> ContactParams:
        """Build from a mapping; unknown keys or values out of range raise ValueError."""
        from servo.sim.phantom import RADIUS_MM

        d = checked_keys(cls, d, "phantom.wall")
        p = cls(**{k: float(v) for k, v in d.items()})
        if not (math.isfinite(p.stiffness_n_mm) and p.stiffness_n_mm > 0):
            raise ValueError(f"phantom.wall.stiffness_n_mm must be > 0 N/mm, got {p.stiffness_n_mm}")
        if not 0.0 <= p.max_indent_mm < RADIUS_MM:
            raise ValueError(f"phantom.wall.max_indent_mm must be in [0, {RADIUS_MM}) mm (the lumen "
                             f"radius), got {p.max_indent_mm}")
        if not (math.isfinite(p.friction) and p.friction >= 0):
            raise ValueError(f"phantom.wall.friction must be >= 0, got {p.friction}")
        return p

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class ContactState:
    """Result of one contact solve: effective bend (rad), indentation (mm), force (N)."""

    bend: np.ndarray                  # (2,) effective bend theta (rad), sag included
    indent_mm: float = 0.0            # max penetration over the backbone samples, >= 0
    tip_indent_mm: float = 0.0        # penetration of the tip sample, >= 0
    force_n: float = 0.0              # normal contact force
    residual_mm: float = 0.0          # penetration beyond max_indent the solve could not remove

    @property
    def in_contact(self) -> bool:
        return self.indent_mm > 0.0


def cc_points(theta_x: float, theta_y: float, length: float, fractions) -> np.ndarray:
    """Backbone points (n, 3) of a constant-curvature segment at arc fractions, base frame."""
    u = np.asarray(fractions, dtype=float)
    th = math.hypot(theta_x, theta_y) * u
    cp, sp = (theta_x / math.hypot(theta_x, theta_y), theta_y / math.hypot(theta_x, theta_y)) \
        if math.hypot(theta_x, theta_y) > 0 else (1.0, 0.0)
    small = th < 1e-4
    ths = np.where(small, 1.0, th)
    a = np.where(small, th / 2.0 - th ** 3 / 24.0, (1.0 - np.cos(ths)) / ths)
    b = np.where(small, 1.0 - th ** 2 / 6.0, np.sin(ths) / ths)
    s = length * u
    return np.stack([s * cp * a, s * sp * a, s * b], 1)


class ContactModel:
    """Solves the robot's contact with ``phantom`` (see the module docstring)."""

    def __init__(self, phantom, params: ContactParams, robot_radius_mm: float,
                 bending_stiffness_nmm2: float, segment_length_mm: float) -> None:
        if not params.max_indent_mm < robot_radius_mm:
            raise ValueError(f"phantom.wall.max_indent_mm ({params.max_indent_mm}) must be below "
                             f"robot_radius_mm ({robot_radius_mm}), or the camera could leave the lumen")
        self.phantom = phantom
        self.params = params
        self.r = float(robot_radius_mm)
        self.length = float(segment_length_mm)
        self.kb = float(bending_stiffness_nmm2) / self.length     # K_b, N mm / rad

    def points(self, bend: np.ndarray, base: np.ndarray) -> np.ndarray:
        """Backbone samples (n, 3) mm of the constant-curvature segment of ``bend``."""
        return base + cc_points(float(bend[0]), float(bend[1]), self.length, SEGMENT_FRACTIONS)

    def penetration(self, bend: np.ndarray, base: np.ndarray) -> np.ndarray:
        """Penetration (mm, > 0 in contact) of each backbone sample at effective ``bend``."""
        return self.r - self.phantom.clearance(self.points(bend, base))

    def _grad(self, th: np.ndarray, base: np.ndarray, i: int, p0: float | None = None,
              h: float = 1e-4) -> np.ndarray:
        """Gradient (mm/rad) of sample i's penetration with respect to the bend."""
        if p0 is None:
            p0 = float(self.penetration(th, base)[i])
        return np.array([(self.penetration(th + [h, 0.0], base)[i] - p0) / h,
                         (self.penetration(th + [0.0, h], base)[i] - p0) / h])

    def solve(self, bend_cmd: np.ndarray, base: np.ndarray, prev: np.ndarray | None = None,
              iters: int = 8, max_step_rad: float = 0.05) -> ContactState:
        """Equilibrium bend for the commanded bend ``bend_cmd`` (2,) with the base at ``base``,
        continued from the previous equilibrium ``prev`` (the segment cannot jump through the
        wall: the commanded bend is free only if the straight path to it from ``prev`` is)."""
        prm = self.params
        tc = np.asarray(bend_cmd, dtype=float)
        th = tc.copy() if prev is None else np.asarray(prev, dtype=float).copy()
        pen_c = self.penetration(tc, base)
        if pen_c.max() <= 0.0:
            # free if the straight path from the previous equilibrium is (short paths from a
            # free previous bend are: the tip moves < 0.5 mm per physics step)
            short = prev is not None and float(
                np.max(np.abs(tc - th))) < 0.01
            path_free = prev is None or short or all(
                self.penetration(th + f * (tc - th), base).max() <= 0.0 for f in (0.25, 0.5, 0.75))
            if path_free:
                return ContactState(bend=tc.copy())
        k, kb, dmax = prm.stiffness_n_mm, self.kb, prm.max_indent_mm
        pen = self.penetration(th, base)
        for _ in range(iters):
            i = int(np.argmax(pen))
            g = self._grad(th, base, i, pen[i])
            gn = float(np.linalg.norm(g))
            if gn < 1e-9:
                break
            n = g / gn
            t = np.array([-n[1], n[0]])
            # tangential move along the level set d = const, using its osculating circle (the
            # feasible set of bends is about a disc: the equilibrium lies towards theta_c)
            eps = 0.01
            a_t = float((tc - th) @ t)
            kappa = 0.0
            if abs(a_t) > 1e-4:       # only a real tangential move needs the level set's curvature
                ge = self._grad(th + eps * t, base, i)
                kappa = float((ge / max(np.linalg.norm(ge), 1e-12) - n) @ t) / eps
            if abs(a_t) <= 1e-4:
                th_t = th
            elif kappa > 1e-3:
                c = th - n / kappa
                u = tc - c
                th_t = c + u / (np.linalg.norm(u) * kappa) if np.linalg.norm(u) > 1e-12 else th
            else:
                th_t = th + np.clip(float((tc - th) @ t), -max_step_rad, max_step_rad) * t
            dt = th_t - th
            if np.linalg.norm(dt) > 2 * max_step_rad:
                th_t = th + dt * (2 * max_step_rad / np.linalg.norm(dt))
            pen_t = self.penetration(th_t, base)
            g = self._grad(th_t, base, i, pen_t[i])
            gn = float(np.linalg.norm(g))
            if gn < 1e-9:
                break
            n = g / gn
            # normal equilibrium: K_b (x - a_n) + k |g| (pen + |g| x) = 0, pen + |g| x <= d_max
            a_n = float((tc - th_t) @ n)
            if pen_t[i] + gn * a_n <= 0.0:
                x = a_n                           # free along the normal
            else:
                x = (kb * a_n - k * gn * pen_t[i]) / (kb + k * gn * gn)
            if pen_t[i] + gn * x > dmax:
                x = (dmax - pen_t[i]) / gn
            new = th_t + x * n
            step = float(np.max(np.abs(new - th)))
            th = new
            pen = self.penetration(th, base)
            if pen.max() < 0.0 and self.penetration(tc, base).max() <= 0.0:
                th = tc.copy()                   # contact lost: the segment springs back
                pen = self.penetration(th, base)
                break
            if step < 1e-4:
                break
        d = float(max(pen.max(), 0.0))
        # force: the spring below d_max, else what the mould must carry (K_b |theta_c - theta|
        # over the lever |g|, at least the spring's k d_max)
        if d <= 0.0:
            force = 0.0
        elif d < dmax - 1e-6:
            force = k * d
        else:
            gl = float(np.linalg.norm(self._grad(th, base, int(np.argmax(pen)), float(pen.max()))))
            force = max(k * dmax, kb * float(np.linalg.norm(tc - th)) / max(gl, 1e-9))
        return ContactState(bend=th, indent_mm=min(d, dmax),
                            tip_indent_mm=float(max(pen[-1], 0.0)), force_n=float(force),
                            residual_mm=max(0.0, d - dmax))


def feasible_position(phantom, p: np.ndarray, robot_radius_mm: float,
                      max_indent_mm: float) -> np.ndarray:
    """The nearest position to ``p`` (3,) mm where a tip of radius ``robot_radius_mm`` can be:
    in the tube at most radius - robot_radius + max_indent from the centreline, in front of the
    mould face (outside the mouth) at least robot_radius - max_indent before it. Used for free
    camera paths (lumenseg-synth), so that every view is one the robot can really have."""
    p = np.asarray(p, dtype=float).copy()
    r, dmax = float(robot_radius_mm), float(max_indent_mm)
    a, lat = phantom.entry_coords(p)
    if a >= 0:
        s, e = phantom.closest(p)
        lim = phantom.radius_mm - r + dmax
        if e > lim:
            c, _ = phantom.frame_at(s)
            p = c + (p - c) * (lim / e)
        return p
    if lat >= phantom.radius_mm - r + dmax and a > -(r - dmax):
        p = p - (a + (r - dmax)) * phantom.tangents[0]
    return p
