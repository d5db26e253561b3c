"""The tendon-driven soft robot: constant-curvature kinematics and actuator dynamics.

Kinematics (Webster and Jones 2010): a steerable segment of length L (70 mm) bends with constant
curvature when free. Two antagonistic tendon pairs at 0 deg (x) and 90 deg (y) give bending angles
theta_x, theta_y; the total bending is theta = |(theta_x, theta_y)| in the plane at angle
phi = atan2(theta_y, theta_x). In the segment base frame the tip is at
    p = L * [cos(phi) (1 - cos theta) / theta, sin(phi) (1 - cos theta) / theta, sin(theta) / theta]
with orientation Rz(phi) Ry(theta) Rz(-phi). The straight limit uses series expansions.
The 58 mm rigid body sits behind the segment on the linear stage (q3, mm, along +z).

Under wall contact the segment is not one arc: the wall's forces act along it, so its curvature
varies (a Cosserat rod; Rucker and Webster 2011). The segment is then ``segment_pieces`` (4)
constant-curvature pieces of equal length (piecewise constant curvature): the tendons' uniform
moment gives every piece theta / n, and the contact (servo.world.contact, solved by the world)
deflects each piece by its own ``contact_bend`` row (rad, (n, 2)). Free, the pieces make the single
arc exactly. The camera looks along the tip frame of the last piece.

World frame: the phantom opening is at z = 0; at q = 0 the straight robot's tip is at the opening
looking along +z, and the segment base is at z = q3 - L. The stage runs from ``stage_min_mm``
(< 0: the tip retracted in front of the opening, the segment in free space) to the stroke.
Positive q1 bends the tip towards +x (image right), positive q2 towards +y (down). Gravity sags
the tip by an extra bending ``sag_rad`` towards +y (shared out over the pieces like the tendons').

Actuators: q1, q2 are motor revolutions; cable travel = 2 pi r_pulley q_cable and
theta = travel / tendon_offset, where q_cable follows the motor through a backlash (play).
Each motor: a PID position loop on the integrated velocity command feeds a first-order motor
(time constant tau) with a dead zone; speed saturates at max_speed (0.5 rev/s = 30 RPM).
The stage (ours, docs/world.md "The linear stage"): the paper's proportional loop on the
integrated reference (gain stage_kp; ``stage_feedforward`` of the velocity command added, 0: the
paper's P loop alone) gives a speed demand, saturated at stage_max_speed; the carriage follows it
through a second-order drive (natural frequency ``stage_bandwidth_hz``, damping
``stage_damping``) whose acceleration is limited to ``stage_max_accel_mm_s2``: the insertion
speed is continuous and its derivative bounded, so it cannot step within one sample and the jerk
of a start does not grow as the sample rate rises.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
import yaml

from deploy.plumbing.config import CONFIG_DIR
from deploy.plumbing.settings import bounded, check_fields, settings_from_dict

#: configs/robot/default.yaml: the defaults of RobotParams (one place).
_DEFAULTS = yaml.safe_load((CONFIG_DIR / "robot" / "default.yaml").read_text())


@dataclass
class RobotParams:
    """Robot and actuator parameters; their defaults are configs/robot/default.yaml's (the one
    place, read once at import; its comments say what each is). Units in the names. The bounds
    are the fields' (``bounded``); the one relation, the stage's bandwidth below the integration
    step's rate, is checked after them."""

    segment_length_mm: float = bounded(_DEFAULTS["segment_length_mm"], 0.0, lo_open=True)
    body_length_mm: float = bounded(_DEFAULTS["body_length_mm"], 0.0)
    robot_radius_mm: float = bounded(_DEFAULTS["robot_radius_mm"], 0.0, lo_open=True)
    pulley_radius_mm: float = bounded(_DEFAULTS["pulley_radius_mm"], 0.0, lo_open=True)
    tendon_offset_mm: float = bounded(_DEFAULTS["tendon_offset_mm"], 0.0, lo_open=True)
    max_bend_rad: float = bounded(_DEFAULTS["max_bend_rad"], 0.0, lo_open=True)
    max_speed_rev_s: float = bounded(_DEFAULTS["max_speed_rev_s"], 0.0, lo_open=True)
    motor_tau_s: float = bounded(_DEFAULTS["motor_tau_s"], 0.0, lo_open=True)
    kp: float = bounded(_DEFAULTS["kp"], 0.0)
    ki: float = bounded(_DEFAULTS["ki"], 0.0)
    kd: float = bounded(_DEFAULTS["kd"], 0.0)
    dead_zone_rev_s: float = bounded(_DEFAULTS["dead_zone_rev_s"], 0.0)
    backlash_rev: float = bounded(_DEFAULTS["backlash_rev"], 0.0)
    stage_stroke_mm: float = bounded(_DEFAULTS["stage_stroke_mm"], 0.0, lo_open=True)
    stage_max_speed_mm_s: float = bounded(_DEFAULTS["stage_max_speed_mm_s"], 0.0, lo_open=True)
    stage_kp: float = bounded(_DEFAULTS["stage_kp"], 0.0, lo_open=True)
    stage_feedforward: float = bounded(_DEFAULTS["stage_feedforward"], 0.0, 1.0)
    stage_bandwidth_hz: float = bounded(_DEFAULTS["stage_bandwidth_hz"], 0.0, lo_open=True)
    stage_damping: float = bounded(_DEFAULTS["stage_damping"], 0.0, lo_open=True)
    stage_max_accel_mm_s2: float = bounded(_DEFAULTS["stage_max_accel_mm_s2"], 0.0, lo_open=True)
    sag_rad: float = bounded(_DEFAULTS["sag_rad"])
    velocity_noise: float = bounded(_DEFAULTS["velocity_noise"], 0.0)
    substep_s: float = bounded(_DEFAULTS["substep_s"], 0.0, lo_open=True)
    bending_stiffness_nmm2: float = bounded(_DEFAULTS["bending_stiffness_nmm2"], 0.0, lo_open=True)
    stall_force_n: float = bounded(_DEFAULTS["stall_force_n"], 0.0, lo_open=True)
    stage_min_mm: float = bounded(_DEFAULTS["stage_min_mm"])
    segment_pieces: int = bounded(_DEFAULTS["segment_pieces"], 1, integer=True)

    @classmethod
    def from_dict(cls, d: dict | None, section: str = "robot") -> RobotParams:
        """Build from a mapping (``section`` names its keys in errors: robot, rig.robot); an
        unknown key or a value out of its bounds is a ValueError naming it."""
        return settings_from_dict(cls, d, section)

    def __post_init__(self) -> None:
        check_fields(self, "robot")
        if not 2.0 * math.pi * self.stage_bandwidth_hz * self.substep_s < 1.0:
            raise ValueError(f"robot.stage_bandwidth_hz={self.stage_bandwidth_hz}: expected a value below "
                             f"1 / (2 pi substep_s) = {1.0 / (2.0 * math.pi * self.substep_s):.4g} Hz "
                             "(the integration step)")

    def to_dict(self) -> dict:
        return asdict(self)

    @property
    def pieces(self) -> int:
        """Number of constant-curvature pieces of the segment (``segment_pieces``)."""
        return int(self.segment_pieces)

    @property
    def rad_per_rev(self) -> float:
        """Bending angle (rad) per cable revolution."""
        return 2.0 * math.pi * self.pulley_radius_mm / self.tendon_offset_mm

    @property
    def q_limits(self) -> np.ndarray:
        """(3, 2) joint limits [rev, rev, mm]."""
        qb = self.max_bend_rad / self.rad_per_rev
        return np.array([[-qb, qb], [-qb, qb], [min(self.stage_min_mm, 0.0), self.stage_stroke_mm]])


def cc_tip(theta_x: float, theta_y: float, length: float) -> tuple[np.ndarray, np.ndarray]:
    """Tip position (3,) and rotation (3,3) of a constant-curvature segment in its base frame."""
    th = math.hypot(theta_x, theta_y)
    if th < 1e-4:
        a = th / 2.0 - th ** 3 / 24.0          # (1 - cos th) / th
        b = 1.0 - th ** 2 / 6.0 + th ** 4 / 120.0  # sin th / th
    else:
        a = (1.0 - math.cos(th)) / th
        b = math.sin(th) / th
    if th > 0:
        cp, sp = theta_x / th, theta_y / th
    else:
        cp, sp = 1.0, 0.0
    p = length * np.array([cp * a, sp * a, b])
    c, s = math.cos(th), math.sin(th)
    rz = np.array([[cp, -sp, 0.0], [sp, cp, 0.0], [0.0, 0.0, 1.0]])
    ry = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    return p, rz @ ry @ rz.T


def cc_batch(theta_x: np.ndarray, theta_y: np.ndarray, length: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray]:
    """``cc_tip`` vectorised: tip positions (..., 3) and rotations (..., 3, 3) of constant-
    curvature arcs with bends theta_x, theta_y (rad) and lengths ``length`` (broadcast)."""
    tx, ty, ln = np.broadcast_arrays(np.asarray(theta_x, float), np.asarray(theta_y, float),
                                     np.asarray(length, float))
    return _cc_arcs(tx, ty, ln)


def _cc_arcs(tx: np.ndarray, ty: np.ndarray, ln) -> tuple[np.ndarray, np.ndarray]:
    """``cc_batch`` on bends tx, ty of one shape and lengths ``ln`` broadcastable to it (no
    broadcasting of its own; the same operations, so the same numbers, as the closed form)."""
    th = np.hypot(tx, ty)
    small = th < 1e-4
    c, s = np.cos(th), np.sin(th)
    if small.any():
        ths = np.where(small, 1.0, th)
        a = np.where(small, th / 2.0 - th ** 3 / 24.0, (1.0 - c) / ths)
        b = np.where(small, 1.0 - th ** 2 / 6.0 + th ** 4 / 120.0, s / ths)
        cp = np.where(small, 1.0, tx / ths)
        sp = np.where(small, 0.0, ty / ths)
    else:                     # every arc bent: the general branch alone (np.where's result)
        a, b = (1.0 - c) / th, s / th
        cp, sp = tx / th, ty / th
    p = np.empty(th.shape + (3,))
    p[..., 0] = ln * cp * a
    p[..., 1] = ln * sp * a
    p[..., 2] = ln * b
    r = np.empty(th.shape + (3, 3))
    r[..., 0, 0] = cp * cp * c + sp * sp
    r[..., 0, 1] = r[..., 1, 0] = cp * sp * (c - 1.0)
    r[..., 0, 2] = cp * s
    r[..., 1, 1] = sp * sp * c + cp * cp
    r[..., 1, 2] = sp * s
    r[..., 2, 0] = -s * cp
    r[..., 2, 1] = -s * sp
    r[..., 2, 2] = c
    return p, r


def pcc_shape(bends: np.ndarray, length: float, fractions=(1.0,)
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A segment of ``length`` mm made of n constant-curvature pieces of equal length with bends
    ``bends`` (..., n, 2) rad (piece by piece from the base; each piece's bend plane is in its
    own base frame, so n pieces of the same bend theta / n make the single arc of bend theta).
    Returns the backbone points (..., n * len(fractions), 3) at the given fractions of each
    piece, the tip position (..., 3) and the tip rotation (..., 3, 3), all in the base frame.

    Every arc (each sample of each piece, and each piece's end: fraction 1, the last sample's
    when the fractions end with 1) is evaluated in one call; then the pieces are chained."""
    bends = np.asarray(bends, dtype=float)
    n = bends.shape[-2]
    lp = float(length) / n
    f = np.asarray(fractions, dtype=float).reshape(-1)
    m = len(f)
    fe = f if m and f[-1] == 1.0 else np.append(f, 1.0)      # the piece end is the last column
    lead = bends.shape[:-2]
    ps, rs = _cc_arcs(bends[..., 0, None] * fe, bends[..., 1, None] * fe, lp * fe)  # (..., n, M)
    pe, re = ps[..., -1, :], rs[..., -1, :, :]                                   # (..., n, 3(,3))
    pos = np.zeros(lead + (3,))
    rot = np.broadcast_to(np.eye(3), lead + (3, 3)).copy()
    pts = np.empty(lead + (n, m, 3))
    for j in range(n):
        pts[..., j, :, :] = pos[..., None, :] + np.einsum("...ij,...mj->...mi", rot,
                                                          ps[..., j, :m, :])
        pos = pos + np.einsum("...ij,...j->...i", rot, pe[..., j, :])
        rot = rot @ re[..., j, :, :]
    return pts.reshape(lead + (n * m, 3)), pos, rot


class Robot:
    """Simulated robot with actuator dynamics. q = [q1 rev, q2 rev, q3 mm] (motor positions)."""

    def __init__(self, params: RobotParams | dict | None = None, seed: int = 0) -> None:
        self.params = params if isinstance(params, RobotParams) else RobotParams.from_dict(params)
        self.seed = seed
        self.reset()

    def reset(self, q0: np.ndarray | None = None) -> None:
        """Put the robot at rest at ``q0`` (default zeros: straight, stage retracted)."""
        q0 = np.zeros(3) if q0 is None else np.asarray(q0, dtype=float).copy()
        if q0.shape != (3,):
            raise ValueError(f"Robot.reset: q0 must have shape (3,), got {q0.shape}")
        lim = self.params.q_limits
        self.q = np.clip(q0, lim[:, 0], lim[:, 1])
        self.qdot = np.zeros(3)
        self.stage_accel = 0.0       # stage carriage acceleration (mm/s^2)
        self.q_ref = self.q.copy()
        self.cable = self.q[:2].copy()
        self._integral = np.zeros(2)
        self._prev_err = np.zeros(2)
        self.limit_flags = np.zeros(3, dtype=bool)
        self.contact_bend = np.zeros((self.params.pieces, 2))
        self.t = 0.0
        self._rng = np.random.default_rng([self.seed, 3])

    def step(self, qdot_cmd: np.ndarray, dt: float) -> None:
        """Advance by ``dt`` s with velocity command [rev/s, rev/s, mm/s] (held constant)."""
        p = self.params
        cmd = np.asarray(qdot_cmd, dtype=float)
        if cmd.shape != (3,) or not np.all(np.isfinite(cmd)):
            raise ValueError(f"Robot.step: qdot_cmd must be 3 finite numbers, got {qdot_cmd!r}")
        if not dt > 0:
            raise ValueError(f"Robot.step: dt must be > 0 s, got {dt}")
        vmax = np.array([p.max_speed_rev_s, p.max_speed_rev_s, p.stage_max_speed_mm_s])
        cmd = np.clip(cmd, -vmax, vmax)
        lim = self.params.q_limits
        lo, hi = lim[:, 0].tolist(), lim[:, 1].tolist()
        n = max(1, int(math.ceil(dt / p.substep_s - 1e-9)))
        h = dt / n
        noise = (p.velocity_noise * p.max_speed_rev_s) * self._rng.standard_normal((n, 2))
        c = cmd.tolist()
        ref, q, qd = self.q_ref.tolist(), self.q.tolist(), self.qdot.tolist()
        cab, integ, prev = self.cable.tolist(), self._integral.tolist(), self._prev_err.tolist()
        flags = [False, False, False]
        vm, half, gain = p.max_speed_rev_s, 0.5 * p.backlash_rev, h / max(p.motor_tau_s, h)
        wn = 2.0 * math.pi * p.stage_bandwidth_hz
        wn2, zw2, amax, vs = wn * wn, 2.0 * p.stage_damping * wn, p.stage_max_accel_mm_s2, \
            p.stage_max_speed_mm_s
        acc = float(self.stage_accel)
        for k in range(n):
            for i in range(3):
                r = ref[i] + c[i] * h
                if r <= lo[i] or r >= hi[i]:
                    flags[i] = True
                    r = min(max(r, lo[i]), hi[i])
                ref[i] = r
            for i in range(2):
                # motor: PID on position, first-order response, dead zone, saturation
                ff = 0.0 if flags[i] else c[i]
                err = ref[i] - q[i]
                integ[i] = min(max(integ[i] + err * h, -0.05), 0.05)
                u = ff + p.kp * err + p.ki * integ[i] + p.kd * (err - prev[i]) / h
                prev[i] = err
                u = min(max(u, -vm), vm)
                if abs(u) < p.dead_zone_rev_s:
                    u = 0.0
                w = qd[i] + (u - qd[i]) * gain
                if w != 0.0:
                    w += noise[k, i]
                w = min(max(w, -vm), vm)
                qm = min(max(q[i] + w * h, lo[i]), hi[i])
                qd[i] = (qm - q[i]) / h
                q[i] = qm
                # backlash: the cable follows the motor only once the play is taken up
                cab[i] = min(max(cab[i], qm - half), qm + half)
            # stage: P loop on the reference -> speed demand; second-order, acceleration-
            # limited drive (semi-implicit Euler)
            ff = 0.0 if flags[2] else p.stage_feedforward * c[2]
            u = min(max(ff + p.stage_kp * (ref[2] - q[2]), -vs), vs)
            acc = min(max(acc + h * (wn2 * (u - qd[2]) - zw2 * acc), -amax), amax)
            v = min(max(qd[2] + h * acc, -vs), vs)
            q3 = min(max(q[2] + v * h, lo[2]), hi[2])
            if q3 != q[2] + v * h:          # at an end of the stroke: the carriage stops
                acc = 0.0
            qd[2] = (q3 - q[2]) / h
            q[2] = q3
        self.t += dt
        self.stage_accel = acc
        self.q_ref, self.q, self.qdot = np.array(ref), np.array(q), np.array(qd)
        self.cable, self._integral, self._prev_err = np.array(cab), np.array(integ), np.array(prev)
        self.limit_flags = (np.array(flags) | (self.q <= lim[:, 0] + 1e-12)
                            | (self.q >= lim[:, 1] - 1e-12))

    def bending_angles(self) -> tuple[float, float]:
        """Tendon bending angles (theta_x, theta_y) rad from the cable positions (no sag)."""
        k = self.params.rad_per_rev
        return float(self.cable[0] * k), float(self.cable[1] * k)

    def commanded_bend(self) -> np.ndarray:
        """Bend (theta_x, theta_y) rad the tendons and gravity give without contact."""
        tx, ty = self.bending_angles()
        return np.array([tx, ty + self.params.sag_rad])


    def piece_bends(self) -> np.ndarray:
        """Bend (n, 2) rad of each of the segment's n pieces: the commanded bend shared out
        evenly (the tendons' uniform moment) plus the contact deflection of each piece."""
        n = self.params.pieces
        return np.tile(self.commanded_bend() / n, (n, 1)) + self.contact_bend

    def effective_bend(self) -> np.ndarray:
        """Total bend (2,) rad of the segment's backbone: commanded plus contact deflection."""
        return self.piece_bends().sum(axis=0)

    def base_position(self) -> np.ndarray:
        """Segment base (3,) mm in the world frame (on the stage axis)."""
        p = self.params
        return np.array([0.0, 0.0, self.q[2] - p.segment_length_mm])

    def tip_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Tip (camera) position (3,) mm and rotation (3,3) in the world frame; columns of R are
        camera x (image right), camera y (image down) and the viewing direction."""
        b = self.effective_bend()
        if not np.any(self.contact_bend != 0):       # one arc: the closed form
            p_loc, r = cc_tip(float(b[0]), float(b[1]), self.params.segment_length_mm)
        else:
            _, p_loc, r = pcc_shape(self.piece_bends(), self.params.segment_length_mm)
        return self.base_position() + p_loc, r
