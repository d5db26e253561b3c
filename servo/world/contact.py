"""Wall contact of the robot with the phantom: quasi-static, solved once per physics step.

The phantom is soft silicone held in a rigid mould; the robot is a steerable segment of radius
``robot_radius_mm`` on a rigid body that runs on the straight stage axis. Nothing passes through
the wall:

* Geometry: the segment is n constant-curvature pieces (piecewise constant curvature; free, they
  make the single arc of servo.world.robot). Its backbone is sampled at ``MIN_SAMPLES`` (8) points
  (evenly per piece, the tip last) and the rigid body every ``BODY_SPACING_MM``. A sample at
  signed clearance c from the phantom's solid (``Phantom.clearance``: tube wall or mould face)
  penetrates by pen = r_robot - c; the indentation reported is d = max(0, max_i pen_i).
* Wall: linear elastic up to ``max_indent_mm`` (the silicone's compressible thickness), normal
  force k_w pen per sample (the usual penalty model of soft-tissue contact; e.g. Duriez 2013);
  beyond it the rigid mould, a penalty of ``MOULD_N_MM`` (a few newtons press a few hundredths of
  a millimetre further). W(pen) is that law's energy (convex, C1).
* Segment: the tendons command the bend theta_c (2,) rad, a uniform moment M = EI theta_c / L
  (bending stiffness EI, ``bending_stiffness_nmm2``): every piece is a rotational spring
  K = EI / (L / n) about theta_c / n (the pseudo-rigid-body view of Howell 2001, piece by piece).
  Under contact the curvature varies along the segment (a Cosserat rod; Rucker and Webster 2011):
  the equilibrium piece bends minimise
      E(theta) = 1/2 K sum_j |theta_j - theta_c / n|^2 + sum_i W(pen_i(theta)),
  continued from the previous step's shape (the segment cannot jump through the wall). Newton
  iterations on a local model that keeps the wall's curvature (pen_i = r - R + |v_i + A_i x|,
  v_i the sample's offset from the local axis, A_i its Jacobian; samples at the mould face
  linearised), an exact line search on the model, then backtracking on the true E. The contact
  force is the sum of the samples' forces (the rigid body's included; it cannot deflect). A tip
  held by the wall still turns when the tendons pull: the distal piece bends, the proximal ones
  are held.
* Friction (Coulomb, coefficient mu_f): inserting against the wall costs the axial force
  mu_f F (F the total normal force); beyond the insertion's thrust ``stall_force_n`` the stage
  stalls (the tip sticks), below it the tip slides along the wall (it follows the constraint
  above). Friction against the bending motion is not modelled.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from deploy.plumbing.settings import bounded, check_fields, settings_from_dict
from servo.world.phantom import RADIUS_MM
from servo.world.robot import pcc_shape

#: Stiffness (N/mm) of the rigid 3-D printed mould behind the silicone: a penalty so stiff that
#: a few newtons press at most a few hundredths of a millimetre beyond ``max_indent_mm``.
MOULD_N_MM = 1000.0
#: Backbone samples on the segment, at least (evenly spaced per piece, the tip last).
MIN_SAMPLES = 8
#: Spacing (mm) of the samples along the rigid body behind the segment.
BODY_SPACING_MM = 8.0
EPS = float(np.finfo(float).eps)


@dataclass
class ContactParams:
    """Wall and friction parameters (configs/phantom/default.yaml ``wall``). Units in the names;
    the indentation stays within the lumen radius (``RADIUS_MM``) and below the robot's radius
    (checked by ContactModel)."""

    stiffness_n_mm: float = bounded(0.3, 0.0, lo_open=True)   # silicone wall: normal force per mm of indentation
    max_indent_mm: float = bounded(1.5, 0.0, RADIUS_MM)       # then the rigid mould: nothing indents further
    friction: float = bounded(0.4, 0.0)                       # Coulomb coefficient, robot on silicone

    @classmethod
    def from_dict(cls, d: dict | None, section: str = "phantom.wall") -> ContactParams:
        """Build from a mapping (``section`` names its keys in errors); an unknown key or a value
        out of its bounds is a ValueError naming it."""
        return settings_from_dict(cls, d, section)

    def __post_init__(self) -> None:
        check_fields(self, "phantom.wall")

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class ContactState:
    """Result of one contact solve: piece bends (rad), indentation (mm), force (N)."""

    bend: np.ndarray                  # (n, 2) bend of each piece (rad), sag included
    indent_mm: float = 0.0            # max penetration over the robot's samples, <= max_indent
    tip_indent_mm: float = 0.0        # penetration of the tip sample, >= 0
    force_n: float = 0.0              # total normal contact force (all samples)
    residual_mm: float = 0.0          # penetration beyond max_indent (the mould's give), >= 0

    @property
    def in_contact(self) -> bool:
        return self.indent_mm > 0.0


def _sample_fractions(pieces: int) -> np.ndarray:
    m = max(2, math.ceil(MIN_SAMPLES / pieces))
    return np.arange(1, m + 1) / m


class ContactModel:
    """Solves the robot's contact with ``phantom`` (see the module docstring): a segment of
    ``pieces`` constant-curvature pieces on a rigid body of ``body_length_mm``."""

    def __init__(self, phantom, params: ContactParams, robot_radius_mm: float,
                 bending_stiffness_nmm2: float, segment_length_mm: float, pieces: int = 1,
                 body_length_mm: float = 0.0) -> None:
        if not params.max_indent_mm < robot_radius_mm:
            raise ValueError(f"phantom.wall.max_indent_mm ({params.max_indent_mm}) must be below "
                             f"robot_radius_mm ({robot_radius_mm}), or the camera could leave the lumen")
        if int(pieces) < 1:
            raise ValueError(f"ContactModel: pieces must be >= 1, got {pieces}")
        self.phantom = phantom
        self.params = params
        self.r = float(robot_radius_mm)
        self.length = float(segment_length_mm)
        self.pieces = int(pieces)
        self.fractions = _sample_fractions(self.pieces)
        #: rotational stiffness of one piece, K = EI / (L / n) (N mm / rad)
        self.kp = float(bending_stiffness_nmm2) * self.pieces / self.length
        nb = max(2, math.ceil(float(body_length_mm) / BODY_SPACING_MM) + 1) if body_length_mm > 0 else 0
        self._body = np.linspace(0.0, float(body_length_mm), nb)[1:] if nb else np.zeros(0)

    # -- geometry -----------------------------------------------------------------------------
    def points(self, bend: np.ndarray, base: np.ndarray) -> np.ndarray:
        """Backbone samples (..., m, 3) mm of the segment with piece bends ``bend`` (..., n, 2)."""
        pts, _, _ = pcc_shape(np.asarray(bend, dtype=float), self.length, self.fractions)
        return np.asarray(base, dtype=float) + pts

    def body_points(self, base: np.ndarray) -> np.ndarray:
        """Samples (k, 3) of the rigid body behind the segment base (on the stage axis, -z)."""
        base = np.asarray(base, dtype=float)
        return base - self._body[:, None] * np.array([0.0, 0.0, 1.0])

    def penetration(self, bend: np.ndarray, base: np.ndarray) -> np.ndarray:
        """Penetration (mm, > 0 in contact) of each backbone sample at piece bends ``bend``
        (..., n, 2): shape (..., m)."""
        pts = self.points(bend, base)
        c = self.phantom.clearance(pts.reshape(-1, 3)).reshape(pts.shape[:-1])
        return self.r - c

    def _body_penetration(self, base: np.ndarray) -> np.ndarray:
        if not len(self._body):
            return np.zeros(0)
        return self.r - self.phantom.clearance(self.body_points(base))

    # -- wall law -----------------------------------------------------------------------------
    def _wall(self, d: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Energy, force and stiffness of the wall at penetrations ``d`` (silicone up to
        max_indent, then the mould)."""
        k, dm = self.params.stiffness_n_mm, self.params.max_indent_mm
        dp = np.maximum(d, 0.0)
        ds = np.minimum(dp, dm)
        dx = dp - ds
        energy = 0.5 * k * ds ** 2 + k * dm * dx + 0.5 * MOULD_N_MM * dx ** 2
        force = k * ds + MOULD_N_MM * dx
        stiff = np.where(d <= 0.0, 0.0, np.where(d <= dm, k, MOULD_N_MM))
        return energy, force, stiff

    def _energy_pen(self, th: np.ndarray, th0: np.ndarray, base: np.ndarray
                    ) -> tuple[float, np.ndarray]:
        """E(th) and the samples' penetrations at th (kept: the solve's last shape needs them)."""
        pen = self.penetration(th, base)
        e, _, _ = self._wall(pen)
        return float(0.5 * self.kp * np.sum((th - th0) ** 2) + e.sum()), pen

    def _state(self, th: np.ndarray, pen: np.ndarray, pen_body: np.ndarray) -> ContactState:
        allp = np.concatenate([pen, pen_body])
        _, f, _ = self._wall(allp)
        d = float(max(allp.max(), 0.0))
        dm = self.params.max_indent_mm
        return ContactState(bend=th, indent_mm=min(d, dm), tip_indent_mm=float(max(pen[-1], 0.0)),
                            force_n=float(f.sum()), residual_mm=max(0.0, d - dm))

    # -- equilibrium --------------------------------------------------------------------------
    def _model_step(self, dth: np.ndarray, lin: tuple, tube: tuple, iters: int = 30) -> np.ndarray:
        """Minimiser x of the local model of the energy, m(x) = 1/2 K |dth + x|^2 +
        sum_i W(d_i(x)), the wall law W exact (convex, piecewise quadratic, C1). Samples in
        the tube: d_i = r - R + |v_i + A_i x| (v_i the offset from the local axis, A_i its
        Jacobian: the wall's curvature kept, so sliding round the tube costs what it does);
        samples at the mould face: d_i linearised (``lin`` = (d0, jac, mask)). Newton steps, each
        followed by an exact line search (bisection on the directional derivative, monotone as
        the model is convex; its sign from a quick evaluation, six halvings per call, and from
        the gradient itself wherever rounding could flip it, so t is the plain bisection's)."""
        d0, jac, is_lin = lin
        v0, amat = tube
        nx = jac.shape[1]
        a = dth.ravel()
        off = self.r - self.phantom.radius_mm

        def grad(x):
            v = v0 + amat @ x                                    # (m, 3)
            nv = np.maximum(np.linalg.norm(v, axis=1), 1e-9)
            d = np.where(is_lin, d0 + jac @ x, off + nv)
            _, f, kk = self._wall(d)
            nrm = v / nv[:, None]
            dd = np.where(is_lin[:, None], jac, np.einsum("mk,mkx->mx", nrm, amat))   # (m, nx)
            return self.kp * (a + x) + dd.T @ f, (v, nv, f, kk, nrm, dd)

        def grad_hess(x):
            g, (v, nv, f, kk, nrm, dd) = grad(x)
            h = self.kp * np.eye(nx) + dd.T @ (kk[:, None] * dd)
            geo = np.where(is_lin, 0.0, f / nv)                   # geometric stiffness f / |v|
            if np.any(geo > 0):
                at = amat[geo > 0]
                pa = at - nrm[geo > 0][:, :, None] * dd[geo > 0][:, None, :]   # (I - n n^T) A
                h += np.einsum("m,mkx,mky->xy", geo[geo > 0], pa, pa)
            return g, h, kk

        in_tube = ~is_lin
        k, dm = self.params.stiffness_n_mm, self.params.max_indent_mm

        def force(d):                                    # the wall law's force and stiffness
            dp = np.maximum(d, 0.0)
            ds = np.minimum(dp, dm)
            return k * ds + MOULD_N_MM * (dp - ds), np.where(d <= 0.0, 0.0,
                                                              np.where(d <= dm, k, MOULD_N_MM))

        def slope_values(x, dx):
            """ts -> m'(x + t dx) . dx for each t of ts (the gradient at x + t dx dotted with
            dx) and the size of its rounding, quick, for all ts at once, from what is computed
            once per direction (in the tube v(t) = v_x + t w: |v|^2 = A + t (2 B + t C),
            v . w = B + t C); where |value| <= 64 eps size, grad decides (``positive``)."""
            vx, w = (v0 + amat @ x)[in_tube], (amat @ dx)[in_tube]
            qa, qb, qc = (np.einsum("mk,mk->m", vx, vx), np.einsum("mk,mk->m", vx, w),
                          np.einsum("mk,mk->m", w, w))
            dl, jl = (d0 + jac @ x)[is_lin], (jac @ dx)[is_lin]
            g0, gk = float(self.kp * (a + x) @ dx), float(self.kp * (dx @ dx))

            def values(ts):
                tc = ts[:, None]
                vw = qb + tc * qc
                nv = np.maximum(np.sqrt(np.maximum(qa + tc * (qb + vw), 0.0)), 1e-9)
                f, kk = force(off + nv)
                proj = vw / nv
                ft = f * proj
                # the size of the rounding (of this sum and of grad's): every term's, plus each
                # sample's stiffness times the rounding of its penetration
                out = g0 + ts * gk + ft.sum(axis=1)
                size = (abs(g0) + np.abs(ts * gk) + np.abs(ft).sum(axis=1)
                        + (kk * (nv + abs(off)) * np.abs(proj)).sum(axis=1))
                if len(jl):
                    f, kk = force(dl + tc * jl)
                    out = out + (f * jl).sum(axis=1)
                    size = size + (np.abs(f * jl) + kk * (np.abs(dl) + np.abs(tc * jl) + 1.0)
                                   * np.abs(jl)).sum(axis=1)
                return out, size
            return values

        def positive(t, out, size):
            """The sign of the slope at x + t dx from its quick value (out, size); grad decides
            where the quick value is too near zero to trust."""
            if abs(out) > 64 * EPS * size:
                return bool(out > 0.0)
            return float(grad(x + t * dx)[0] @ dx) > 0.0

        x = np.zeros(nx)
        for _ in range(iters):
            g, h, kk = grad_hess(x)
            dx = -np.linalg.solve(h, g)
            if float(np.max(np.abs(dx))) < 1e-9:
                break
            t = 1.0
            values = slope_values(x, dx)
            o1, s1 = values(np.ones(1))
            if positive(1.0, o1[0], s1[0]):    # the minimum along dx lies before t = 1
                # bisection on the slope's sign, 40 halvings of [0, 1]; the midpoints of the
                # next (up to) 6 halvings are the dyadic grid of the interval: one call each
                lo, hi, done = 0.0, 1.0, 0
                while done < 40:
                    levels = min(6, 40 - done)
                    n_grid = 1 << levels
                    out, size = values(lo + (hi - lo) * np.arange(1, n_grid) / n_grid)
                    base_lo, width = lo, hi - lo
                    for _ in range(levels):
                        t = 0.5 * (lo + hi)
                        j = round((t - base_lo) / width * n_grid) - 1
                        if positive(t, out[j], size[j]):
                            hi = t
                        else:
                            lo = t
                    done += levels
                t = lo
            x = x + t * dx
            if t == 1.0 and float(np.max(np.abs(dx))) < 1e-7:
                break
        return x

    def solve(self, bend_cmd: np.ndarray, base: np.ndarray, prev: np.ndarray | None = None,
              iters: int = 8, max_step_rad: float = 0.1, h: float = 1e-4) -> ContactState:
        """Equilibrium piece bends for the tendon (and sag) bend ``bend_cmd`` (2,) rad of the
        whole segment with its base at ``base``, continued from the previous equilibrium
        ``prev`` (n, 2) (the segment cannot jump through the wall: the commanded shape is
        taken only if the straight path to it from ``prev`` is free)."""
        n = self.pieces
        ph = self.phantom
        base = np.asarray(base, dtype=float)
        th0 = np.tile(np.asarray(bend_cmd, dtype=float) / n, (n, 1))
        pen_body = self._body_penetration(base)
        th = th0.copy() if prev is None else np.asarray(prev, dtype=float).reshape(n, 2).copy()
        pen0 = self.penetration(th0, base)
        if pen0.max() <= 0.0:
            # free if the straight path from the previous equilibrium is (short paths from a
            # free previous shape are: the tip moves < 0.5 mm per physics step)
            short = prev is not None and float(np.max(np.abs(th0 - th))) < 0.01 / n
            path_free = prev is None or short or all(
                self.penetration(th + f * (th0 - th), base).max() <= 0.0 for f in (0.25, 0.5, 0.75))
            if path_free:
                return self._state(th0, pen0, pen_body)
        # Newton on E(th) = 1/2 K |th - th0|^2 + sum_i W(d_i(th)) (W: the wall law) through the
        # local model above (finite-difference Jacobians), Armijo backtracking on the true E
        eye = np.eye(2 * n)
        energy, pen_th = self._energy_pen(th, th0, base)
        for _ in range(iters):
            pert = np.concatenate([th[None], th[None] + h * eye.reshape(2 * n, n, 2)])
            pts = self.points(pert, base)                                   # (2n+1, m, 3)
            m = pts.shape[1]
            pens = self.r - ph.clearance(pts.reshape(-1, 3)).reshape(2 * n + 1, m)
            pen, jac = pens[0], (pens[1:] - pens[0]).T / h                  # (m,), (m, 2n)
            p = pts[0]
            jp = np.transpose(pts[1:] - p, (1, 2, 0)) / h                   # (m, 3, 2n)
            ax, _ = ph.entry_coords(p)
            is_lin = ax < 0.0
            idx = np.zeros(m, dtype=np.intp)          # the face's samples: no axis (unused)
            if not is_lin.all():
                idx[~is_lin] = ph.nearest_index(p[~is_lin])
            t = ph.tangents[idx]
            v0 = ph.axis_offset(p, idx)
            amat = jp - t[:, :, None] * np.einsum("mk,mkx->mx", t, jp)[:, None, :]
            step = self._model_step(th - th0, (pen, jac, is_lin), (v0, amat))
            _, f, _ = self._wall(pen)
            grad = self.kp * (th - th0).ravel() + jac.T @ f
            big = float(np.max(np.abs(step)))
            if big > max_step_rad:
                step *= max_step_rad / big
            slope = min(float(grad @ step), 0.0)
            alpha = 1.0
            for _ in range(8):
                cand = th + alpha * step.reshape(n, 2)
                e_c, pen_c = self._energy_pen(cand, th0, base)
                if e_c <= energy + 1e-4 * alpha * slope:
                    break
                alpha *= 0.5
            else:
                break                                    # no descent: at the equilibrium
            th, energy, pen_th = cand, e_c, pen_c
            if alpha * big < 1e-5:
                break
        return self._state(th, pen_th, pen_body)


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
