"""The control law: potential well -> feature velocity -> resolved rates for the motors.

Two potential wells (``ControlConfig.potential``):

* ``huber`` (ours, the default): U = rho^2/2 inside delta, delta rho - delta^2/2 outside; the
  feature velocity is v = -gain grad U directly (proportional inside, bounded outside, continuous
  gradient). This is not the paper's equation: it is a first-order (velocity) law.
* ``paper`` (the paper's equations, literally): U = 1/2 psi1 |r|^2 inside delta with
  psi1 = min(1, rho/delta) (so U = rho^3 / (2 delta)), U = psi2 |r| + kappa outside with
  psi2 = delta psi1 = delta and kappa = -delta^2/2 (continuity of U at rho = delta); its gradient
  is (3 rho / (2 delta)) r inside and delta r/rho outside (it jumps from 1.5 delta to delta at the
  border). The paper sets grad U = m dv/dt (m = 1) and obtains v by integrating: we integrate
  dv/dt = -gain grad U / m - b v each control step (the sign makes the well attractive). With
  b = 0 this is an undamped mass in a well: the feature velocity keeps its energy, so the response
  oscillates about the centre (marginally stable) and any delay makes it grow; the paper does not
  say how it damps it. ``paper_damping_per_s`` (b, ours) adds viscous damping; b = 0 is the
  literal equation.

Units: image errors r in px (camera frame, x right, y down), feature velocities v in px/s, joint
velocities qdot in [rev/s, rev/s, mm/s] (bending motor 1, bending motor 2, insertion stage).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from deploy.plumbing.settings import bounded, check_fields, settings_from_dict

#: The paper's thresholds are for a 640 px wide camera; other widths scale linearly.
REFERENCE_WIDTH_PX = 640.0


def scaled_px(value_px_at_640: float, width_px: int) -> float:
    """Scale a pixel threshold given for a 640 px wide image to an image ``width_px`` wide."""
    return float(value_px_at_640) * float(width_px) / REFERENCE_WIDTH_PX


def potential_well_velocity(r: np.ndarray, delta: float, gain: float | Sequence[float] = 1.0
                            ) -> np.ndarray:
    """Feature velocity v = -gain grad U for the Huber potential well (px/s).

    U = rho^2/2 for rho < delta and delta rho - delta^2/2 outside, so v = -gain r inside
    (proportional) and -gain delta r/rho outside (bounded by gain delta); continuous at rho = delta.
    ``r`` is p - c in px with shape (2,) or (N, 2); ``gain`` is a scalar or per-axis (gx, gy)
    (the anisotropic well; 1/s).
    """
    r = np.asarray(r, dtype=float)
    if r.shape[-1] != 2:
        raise ValueError(f"potential_well_velocity: r must have a last axis of 2 (x, y), got {r.shape}")
    if not delta > 0:
        raise ValueError(f"potential_well_velocity: delta must be > 0 px, got {delta}")
    g = np.asarray(gain, dtype=float)
    rho = np.linalg.norm(r, axis=-1, keepdims=True)
    scale = np.where(rho < delta, 1.0, delta / np.maximum(rho, 1e-300))
    return -g * scale * r


def huber_potential(r: np.ndarray, delta: float) -> np.ndarray:
    """Ours: U = rho^2/2 (rho < delta), delta rho - delta^2/2 outside (px^2)."""
    rho = np.linalg.norm(np.asarray(r, dtype=float), axis=-1)
    return np.where(rho < delta, 0.5 * rho ** 2, delta * rho - 0.5 * delta ** 2)


def paper_potential(r: np.ndarray, delta: float) -> np.ndarray:
    """The paper's U: 1/2 psi1 rho^2 with psi1 = min(1, rho/delta) inside delta, psi2 rho + kappa
    outside with psi2 = delta psi1 = delta and kappa = -delta^2/2 (continuity), px^2 / px."""
    rho = np.linalg.norm(np.asarray(r, dtype=float), axis=-1)
    psi1 = np.minimum(1.0, rho / delta)
    kappa = -0.5 * delta ** 2
    return np.where(rho < delta, 0.5 * psi1 * rho ** 2, delta * psi1 * rho + kappa)


def paper_potential_gradient(r: np.ndarray, delta: float) -> np.ndarray:
    """grad U of the paper's well (px): (3 rho / (2 delta)) r inside delta, delta r/rho outside."""
    r = np.asarray(r, dtype=float)
    if not delta > 0:
        raise ValueError(f"paper_potential_gradient: delta must be > 0 px, got {delta}")
    rho = np.linalg.norm(r, axis=-1, keepdims=True)
    return np.where(rho < delta, 1.5 * rho / delta, delta / np.maximum(rho, 1e-300)) * r


def damped_pinv(J: np.ndarray, sigma_min: float = 1.0, damping: float = 1.0) -> np.ndarray:
    """Damped pseudo-inverse of J (SVD); damping grows as the smallest singular value falls.

    lambda^2 = damping^2 (1 - (s_min / sigma_min)^2) when s_min < sigma_min, else 0
    (Maciejewski/Nakamura): exact pinv for a well-conditioned J, bounded gains near a singularity.
    """
    J = np.asarray(J, dtype=float)
    U, s, Vt = np.linalg.svd(J, full_matrices=False)
    s_low = float(s.min()) if s.size else 0.0
    lam2 = 0.0
    if sigma_min > 0 and s_low < sigma_min:
        lam2 = damping**2 * (1.0 - (s_low / sigma_min) ** 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = np.where(s**2 + lam2 > 0, s / (s**2 + lam2), 0.0)
    return (Vt.T * inv) @ U.T


def scale_to_limits(qdot: np.ndarray, limits: Sequence[float]) -> np.ndarray:
    """Scale the whole vector so that |qdot_i| <= limits_i for every i (direction preserved)."""
    qdot = np.asarray(qdot, dtype=float)
    lim = np.asarray(limits, dtype=float)
    if not np.all(np.isfinite(qdot)):
        return np.zeros_like(qdot)
    ratio = np.max(np.abs(qdot) / np.maximum(lim, 1e-300))
    return qdot / ratio if ratio > 1.0 else qdot


@dataclass
class ControlConfig:
    """Controller constants. Pixel values are for a 640 px wide image (scaled at run time)."""

    potential: str = bounded("huber", choices=("huber", "paper"))               # huber (ours, v = -gain grad U) | paper (dv/dt = -grad U)
    paper_damping_per_s: float = bounded(2.0, 0.0)       # potential=paper: viscous damping b (ours; 0 = literal)
    gain: float = bounded(1.0, 0.0, lo_open=True)                      # 1/s (huber: v = -gain r inside); paper: 1/s^2
    gain_xy: tuple[float, float] | None = bounded(None, 0.0, lo_open=True)  # anisotropic well (gx, gy) 1/s; None = isotropic
    delta_px: float = bounded(25.0, 0.0, lo_open=True)                 # well border at 640 px width
    delta_c_ratio: float = bounded(0.6, 0.0, 1.0, lo_open=True)             # insertion allowed while rho < delta_c = ratio * delta
    qdot_step: float = bounded(2.0, 0.0)                 # mm/s insertion speed
    qdot_max: tuple[float, float, float] = bounded((0.5, 0.5, 5.0), 0.0, lo_open=True)  # rev/s, rev/s, mm/s (30 RPM motors)
    smoothing_tau_s: float = bounded(0.0, 0.0)           # first-order smoothing of v (paper's grad U = m dv/dt); 0 off
    continuity_tau_s: float = bounded(0.0, 0.0)          # continuity term decay when servoing (re)starts; 0 off
    pinv_sigma_min: float = bounded(5.0, 0.0)            # px/rev: below this the pseudo-inverse is damped
    pinv_damping: float = bounded(5.0, 0.0)              # px/rev
    blend: bool = False                    # allow bending during insertion (not the paper's rule)
    min_area: float = bounded(0.0005, 0.0, 1.0)               # fraction of image: detections smaller are not confident
    max_area: float = bounded(0.5, 0.0, 1.0, lo_open=True)                  # fraction of image: a larger mask is no lumen but a
                                           # wall seen close up (a network failure): a miss

    @classmethod
    def from_dict(cls, d: dict | None) -> ControlConfig:
        return settings_from_dict(cls, d, "controller")

    def __post_init__(self) -> None:
        check_fields(self, "controller")
        if self.gain_xy is not None and len(self.gain_xy) != 2:
            raise ValueError(f"controller.gain_xy={list(self.gain_xy)!r}: expected 2 values (gx, gy) 1/s")
        if len(self.qdot_max) != 3:
            raise ValueError(f"controller.qdot_max={list(self.qdot_max)!r}: expected 3 values "
                             "[rev/s, rev/s, mm/s]")
        if self.min_area >= self.max_area:
            raise ValueError(f"controller.min_area={self.min_area} must be below "
                             f"controller.max_area={self.max_area}")


class Controller:
    """Resolved-rates bending controller with the insertion gate (one call per control step)."""

    def __init__(self, cfg: ControlConfig, J_hat: np.ndarray, frame_wh: tuple[int, int], dt: float):
        self.cfg = cfg
        w, h = int(frame_wh[0]), int(frame_wh[1])
        self.center = np.array([(w - 1) / 2.0, (h - 1) / 2.0])
        self.delta = scaled_px(cfg.delta_px, w)
        self.delta_c = cfg.delta_c_ratio * self.delta
        self.dt = float(dt)
        self.J = np.asarray(J_hat, dtype=float).reshape(2, 2)
        self.v_filt = np.zeros(2)
        self.v_int = np.zeros(2)         # potential=paper: the integrated feature velocity
        self.v_prev = np.zeros(2)        # last commanded feature velocity (0 when stopped)
        self._cont_v0: np.ndarray | None = None
        self._cont_t = 0.0

    def error(self, center_px: Sequence[float]) -> np.ndarray:
        """r = p - c (px)."""
        return np.asarray(center_px, dtype=float) - self.center

    def restart(self) -> None:
        """Call when servoing (re)starts: resets the smoother and arms the continuity term."""
        self.v_filt = np.zeros(2)
        self.v_int = np.zeros(2)
        self._cont_v0 = None
        self._cont_t = 0.0
        self.v_prev = np.zeros(2)

    def feature_velocity(self, r: np.ndarray) -> np.ndarray:
        """v (px/s) from the well, with the optional smoothing and continuity term."""
        c = self.cfg
        gain = np.asarray(c.gain_xy if c.gain_xy is not None else c.gain, dtype=float)
        if c.potential == "paper":
            # grad U = m dv/dt, m = 1, integrated (semi-implicit Euler) with damping b
            acc = -gain * paper_potential_gradient(r, self.delta) - c.paper_damping_per_s * self.v_int
            self.v_int = self.v_int + acc * self.dt
            v = self.v_int.copy()
        else:
            v = potential_well_velocity(r, self.delta, gain)
        if c.continuity_tau_s > 0:
            if self._cont_v0 is None:
                self._cont_v0 = v - self.v_prev   # the jump the switch would cause
                self._cont_t = 0.0
            v = v - self._cont_v0 * np.exp(-self._cont_t / c.continuity_tau_s)
            self._cont_t += self.dt
        if c.smoothing_tau_s > 0:
            a = 1.0 - np.exp(-self.dt / c.smoothing_tau_s)  # exact for a held input: rate-independent
            self.v_filt = self.v_filt + a * (v - self.v_filt)
            v = self.v_filt
        return v

    def bending_rates(self, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(qdot (3,) with zero insertion, v (2,)); velocity limits applied to the whole vector."""
        v = self.feature_velocity(r)
        qb = damped_pinv(self.J, self.cfg.pinv_sigma_min, self.cfg.pinv_damping) @ v
        qdot = scale_to_limits(np.array([qb[0], qb[1], 0.0]), self.cfg.qdot_max)
        self.v_prev = self.J @ qdot[:2]
        return qdot, v

    def insertion_allowed(self, rho: float, fresh: bool, confident: bool) -> bool:
        """The paper's gate: advance only while rho < delta_c with a fresh confident detection."""
        return bool(fresh and confident and np.isfinite(rho) and rho < self.delta_c)

    def insertion_rates(self, r: np.ndarray | None = None) -> np.ndarray:
        """qdot = [0, 0, qdot_step] (or bending + insertion in the blended mode)."""
        q = np.array([0.0, 0.0, self.cfg.qdot_step])
        if self.cfg.blend and r is not None:
            qb, _ = self.bending_rates(r)
            q[:2] = qb[:2]
        else:
            self.v_prev = np.zeros(2)
        return scale_to_limits(q, self.cfg.qdot_max)


def split_controller(ctrl: Mapping) -> tuple[ControlConfig, dict]:
    """(ControlConfig, jacobian_update dict) from the ``controller`` config group (the YAML group
    holds ``jacobian_update``, which the loop's LoopConfig takes)."""
    c = dict(ctrl)
    ju = dict(c.pop("jacobian_update", None) or {})
    return ControlConfig.from_dict(c), ju
