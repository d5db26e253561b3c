"""Camera trajectories through a phantom for synthetic datasets: insertion along the centreline
with stop-and-go speed, small lateral wobble, bending (tilt) and roll of the view direction, and
occasionally an approach to the wall (offset and tilt towards it, then back). A case may start in
front of the opening (s < 0: views of the mould face and through the mouth). Positions are kept
where the robot's tip can be (servo.world.contact.feasible_position: the wall indents at most
max_indent_mm, nothing passes through it)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from deploy.plumbing.settings import bounded, check_fields, settings_from_dict
from servo.world.phantom import Phantom
from servo.world.robot import cc_tip


@dataclass
class TrajectoryParams:
    start_mm: tuple[float, float] = bounded((-30.0, 20.0))  # [low, high] mm; < 0: in front of the opening
    advance_mm: tuple[float, float] = bounded((50.0, 110.0), 0.0)  # [low, high] mm
    wobble_mm: float = bounded(1.5, 0.0)
    tilt_deg: float = bounded(25.0, 0.0)
    roll_deg: float = bounded(25.0, 0.0)
    wall_approach_prob: float = bounded(0.4, 0.0, 1.0)
    wall_offset_mm: float = bounded(3.5, 0.0)
    wall_tilt_deg: float = bounded(60.0, 0.0)

    @classmethod
    def from_dict(cls, d: dict | None) -> TrajectoryParams:
        """Build from configs/synth.yaml ``trajectory`` (without ``mode``); an unknown key or a
        value out of its bounds is a ValueError naming it."""
        return settings_from_dict(cls, d, "trajectory")

    def __post_init__(self) -> None:
        check_fields(self, "trajectory")
        for k in ("start_mm", "advance_mm"):
            v = getattr(self, k)
            if len(v) != 2 or v[0] > v[1]:
                raise ValueError(f"trajectory.{k}={list(v)!r}: expected [low, high]")


def _smooth(rng: np.random.Generator, u: np.ndarray, n_waves: int = 3) -> np.ndarray:
    """A smooth random signal in about [-1, 1] over u in [0, 1]."""
    out = np.zeros_like(u)
    for _ in range(n_waves):
        out += rng.uniform(-1, 1) * np.sin(2 * np.pi * rng.uniform(0.3, 2.5) * u
                                           + rng.uniform(0, 2 * np.pi))
    return out / math.sqrt(n_waves)


def upright_frame(phantom: Phantom, s: float) -> tuple[np.ndarray, np.ndarray]:
    """Centreline point at arc length s and a camera rotation looking along the tangent with
    image x as close as possible to world +x (image y then points down, +y)."""
    c, f = phantom.frame_at(s)
    t = f[:, 2]
    x = np.array([1.0, 0.0, 0.0]) - t[0] * t
    if np.linalg.norm(x) < 1e-6:
        x = np.array([0.0, 0.0, 1.0]) - t[2] * t
    x /= np.linalg.norm(x)
    return c, np.stack([x, np.cross(t, x), t], 1)


def camera_trajectory(phantom: Phantom, n: int, rng: np.random.Generator,
                      params: TrajectoryParams | None = None, robot_radius_mm: float = 5.0,
                      max_indent_mm: float = 1.5) -> list[tuple[np.ndarray, np.ndarray]]:
    """``n`` camera poses (p (3,) mm, R (3,3)) of one case, from ``rng``; every position is one
    a tip of ``robot_radius_mm`` can have with the wall indenting at most ``max_indent_mm``."""
    from servo.world.contact import feasible_position

    prm = params or TrajectoryParams()
    u = np.linspace(0.0, 1.0, n)
    s_start = phantom.s_opening + rng.uniform(*prm.start_mm)
    advance = rng.uniform(*prm.advance_mm)
    speed = np.clip(1.0 + 0.8 * _smooth(rng, u), 0.1, None)        # stop-and-go
    prog = np.concatenate([[0.0], np.cumsum(speed[:-1])])
    prog = prog / max(prog[-1], 1e-9)
    s_max = phantom.length_mm - 60.0
    s = np.minimum(s_start + advance * prog, s_max)
    off_x, off_y = prm.wobble_mm * _smooth(rng, u), prm.wobble_mm * _smooth(rng, u)
    tilt = math.radians(prm.tilt_deg)
    tx, ty = tilt * _smooth(rng, u), tilt * _smooth(rng, u)
    roll = math.radians(prm.roll_deg) * _smooth(rng, u, 2)
    if rng.uniform() < prm.wall_approach_prob:
        center, width = rng.uniform(0.2, 0.8), rng.uniform(0.08, 0.2)
        bump = np.exp(-0.5 * ((u - center) / width) ** 2)
        ang = rng.uniform(0, 2 * np.pi)
        ca, sa = math.cos(ang), math.sin(ang)
        off_x = off_x * (1 - bump) + prm.wall_offset_mm * ca * bump
        off_y = off_y * (1 - bump) + prm.wall_offset_mm * sa * bump
        wt = math.radians(prm.wall_tilt_deg) * bump
        tx, ty = tx * (1 - bump) + wt * ca, ty * (1 - bump) + wt * sa
    poses = []
    for i in range(n):
        c, r0 = upright_frame(phantom, float(s[i]))
        cr, sr = math.cos(roll[i]), math.sin(roll[i])
        rz = np.array([[cr, -sr, 0.0], [sr, cr, 0.0], [0.0, 0.0, 1.0]])
        _, rb = cc_tip(float(tx[i]), float(ty[i]), 1.0)
        p = c + off_x[i] * r0[:, 0] + off_y[i] * r0[:, 1]
        p = feasible_position(phantom, p, robot_radius_mm, max_indent_mm)
        poses.append((p, r0 @ rb @ rz))
    return poses


@dataclass
class RobotTrajectoryParams:
    """Robot-driven views: the simulated robot inserts while a noisy ground-truth centring loop
    steers it (like the servo on the rig, with the robot's dynamics, backlash and sag)."""

    start_mm: tuple[float, float] = (-30.0, 60.0)  # initial stage position q3 (uniform range;
                                                    # < 0: the tip in front of the opening)
    speed_mm_s: tuple[float, float] = (4.0, 10.0)  # insertion speed when centred
    gain_rev_s: float = 0.6                         # bending speed per unit image offset
    noise_rev_s: float = 0.12                       # smooth random bending perturbation


def robot_views(world, n: int, dt: float, rng: np.random.Generator,
                params: RobotTrajectoryParams | None = None) -> list:
    """``n`` RenderResults of ``world`` (a servo.world.world.SimWorld) ``dt`` s apart."""
    prm = params or RobotTrajectoryParams()
    world.reset(np.array([0.0, 0.0, rng.uniform(*prm.start_mm)]))
    speed = rng.uniform(*prm.speed_mm_s)
    u = np.linspace(0.0, 1.0, n)
    nx, ny = prm.noise_rev_s * _smooth(rng, u), prm.noise_rev_s * _smooth(rng, u)
    w, h = world.renderer.width, world.renderer.height
    out = []
    obs = world.observe()
    for i in range(n):
        out.append(obs)
        if obs.center_px is None:  # lumen lost: stop inserting, straighten a little
            e = -0.5 * np.sign(world.robot.bending_angles())
            v = 0.0
        else:  # lumen right of centre -> bend right (+q1); below -> bend down (+q2)
            e = np.array([(obs.center_px[0] - (w - 1) / 2) / w,
                          (obs.center_px[1] - (h - 1) / 2) / h])
            v = speed if np.hypot(*e) < 0.12 else 0.25 * speed
        qd = np.array([prm.gain_rev_s * e[0] + nx[i], prm.gain_rev_s * e[1] + ny[i], v])
        world.step(qd, dt)
        obs = world.observe()
    return out
