"""The simulated rig: servo.world.world.SimWorld on a simulated clock (faster than real time).

Non-idealities on top of the world's robot (backlash, dead zone, sag, motor limits): camera
latency (the frame shows the pose ``latency_s`` ago), image intensity noise, and frame drops.
Ground truth (tip pose, centreline, lumen mask, wall contact) is available for metrics and the
oracle detector. Like the paper's EM tracker (NDI Aurora, 40 Hz), the rig records the tip pose at
``tracker_hz`` on the simulated clock, independently of the control rate, with the EM tracker's
noise (``tracker_noise_mm`` per axis, Gaussian, seeded; 0: a clean record): ``track``, written
by ``write_track`` as the one tracker record of every rig (servo.rigs.tracker_record:
``<trial>.tracker.csv``, the measured tip plus the sim's ground truth); the navigation metrics
are computed from it exactly as on the HIL bench and the hardware. Every telemetry row also carries the
world's running counters (WORLD_COUNTERS, counted at the physics step), so the last row holds a
trial's totals.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping

import numpy as np

from deploy.plumbing.config import check_keys
from servo.rigs.base import SimClock
from servo.rigs.tracker_record import TRACKER_COLUMNS, TRUTH_COLUMNS, write_record
from servo.world.phantom import paper_phantom
from servo.world.render import Renderer
from servo.world.robot import Robot, RobotParams
from servo.world.world import SimWorld

#: The world's running counters (servo.world.world.SimWorld, counted at every physics step) that
#: ``telemetry()`` adds to each row: contact events, time in contact, maximum indentation and
#: contact force so far, stalled insertion steps.
WORLD_COUNTERS = ("contacts", "contact_time_s", "max_indent_mm", "max_force_n", "stall_steps")


class SimRig:
    """Rig protocol over a SimWorld; ``read_frame`` renders on demand (one frame per call)."""

    def __init__(self, world, dt_phys_s: float = 0.02, latency_s: float = 0.0,
                 pixel_noise_std: float = 0.0, drop_prob: float = 0.0, goal_mm: float | None = 130.0,
                 seed: int = 0, tracker_hz: float = 40.0, tracker_noise_mm: float = 0.0):
        if not tracker_hz > 0:
            raise ValueError(f"rig.tracker_hz must be > 0 Hz, got {tracker_hz}")
        if not tracker_noise_mm >= 0:
            raise ValueError(f"rig.tracker_noise_mm must be >= 0 mm, got {tracker_noise_mm}")
        self.tracker_noise_mm = float(tracker_noise_mm)
        self._trk_rng = np.random.default_rng([seed, 41])
        self.world = world
        r = world.renderer
        self.frame_wh = (int(r.width), int(r.height))
        self.dt_phys = float(dt_phys_s)
        self.latency_s = float(latency_s)
        self.pixel_noise_std = float(pixel_noise_std)
        self.drop_prob = float(drop_prob)
        self.goal_mm = goal_mm
        self.rng = np.random.default_rng([seed, 11])
        self.qdot = np.zeros(3)
        self.clock = SimClock(self._advance)
        self.clock.t = float(world.t)
        self._poses: deque = deque(maxlen=256)
        self._record()
        self._last: tuple[float, np.ndarray] | None = None
        self._mask: np.ndarray | None = None
        self.gt_center: tuple[float, float] | None = None
        self.frames_dropped = 0
        self.tracker_hz = float(tracker_hz)
        self.track: list[tuple] = []
        self._k_track = 0
        self._sample_track()

    def _record(self) -> None:
        p, R = self.world.tip_pose()
        self._poses.append((float(self.world.t), p.copy(), R.copy()))

    def _sample_track(self) -> None:
        w = self.world
        p, _ = w.tip_pose()
        m = p + self.tracker_noise_mm * self._trk_rng.standard_normal(3) \
            if self.tracker_noise_mm > 0 else p
        mx, my, mz = float(m[0]), float(m[1]), float(m[2])
        self.track.append((float(w.t), mx, my, mz, mx, my, mz, float(p[0]), float(p[1]),
                           float(p[2]), w.tip_error_mm(), w.indent_mm, w.contact_force_n,
                           bool(w.in_contact), w.wall_bound_mm()))
        self._k_track += 1

    def _advance(self, t: float) -> None:
        while self.world.t < t - 1e-9:
            t_next = self.track_t0 + self._k_track / self.tracker_hz
            h = min(self.dt_phys, t - self.world.t, max(t_next - self.world.t, 1e-6))
            self.world.step(self.qdot, h)
            self._record()
            if self.world.t >= t_next - 1e-9:
                self._sample_track()

    @property
    def track_t0(self) -> float:
        return float(self.track[0][0]) if self.track else float(self.world.t)

    def reset_track(self) -> None:
        """Start a new tracker record at the current time."""
        self.track = []
        self._k_track = 0
        self._sample_track()

    def track_rows(self) -> list[tuple]:
        """The tracker record's rows (TRACKER_COLUMNS + TRUTH_COLUMNS), t from its start (s)."""
        t0 = self.track_t0
        return [(r[0] - t0, *r[1:]) for r in self.track]

    def track_arrays(self) -> dict[str, np.ndarray]:
        """The tracker record as arrays keyed by its columns (t from its start)."""
        cols = TRACKER_COLUMNS + TRUTH_COLUMNS
        a = np.asarray(self.track_rows(), dtype=float).reshape(-1, len(cols))
        return {k: a[:, i] for i, k in enumerate(cols)}

    def write_track(self, path) -> None:
        """Write the tracker record (servo.rigs.tracker_record, with the ground truth) atomically,
        every float at full precision (``read_record`` returns the very values)."""
        write_record(path, self.track_rows(), truth=True)

    def reset(self, q0) -> None:
        """Put the robot at rest at ``q0`` now (ImpossiblePose if it cannot exist); restarts the
        pose history and the tracker record."""
        self.world.reset(np.asarray(q0, dtype=float))
        self.world.t = self.clock.t
        self._poses.clear()
        self._record()
        self.reset_track()

    def _pose_at(self, t: float):
        for tp, p, R in reversed(self._poses):
            if tp <= t + 1e-9:
                return tp, p, R
        return self._poses[0]

    def read_frame(self) -> tuple[float, np.ndarray]:
        """Newest frame (BGR uint8) and its capture time (s): the pose ``latency_s`` ago."""
        if self._last is not None and self.drop_prob > 0 and self.rng.random() < self.drop_prob:
            self.frames_dropped += 1
            return self._last
        tc, p, R = self._pose_at(self.clock.t - self.latency_s)
        w = self.world
        out = w.renderer.render(p, R, seed=w.seed, t=w.frame)
        w.frame += 1
        img = out.image_rgb[:, :, ::-1]
        if self.pixel_noise_std > 0:
            noise = self.rng.normal(0.0, self.pixel_noise_std, img.shape)
            img = np.clip(img.astype(np.float32) + noise, 0, 255).astype(np.uint8)
        else:
            img = np.ascontiguousarray(img)
        self._mask = out.mask
        self.gt_center = out.center_px
        self._last = (tc, img)
        return self._last

    def ground_truth_mask(self) -> np.ndarray | None:
        """Rendered lumen mask of the frame last returned by read_frame."""
        return self._mask

    def command(self, qdot) -> None:
        q = np.asarray(qdot, dtype=float).reshape(3)
        if not np.all(np.isfinite(q)):
            raise ValueError(f"SimRig.command: non-finite qdot {q}")
        self.qdot = q.copy()

    def joints(self) -> np.ndarray:
        return np.asarray(self.world.robot.q, dtype=float).copy()

    def stop(self) -> None:
        self.qdot = np.zeros(3)

    def tip_pose(self):
        return self.world.tip_pose()

    def goal_reached(self) -> bool:
        return self.goal_mm is not None and self.world.progress_mm >= float(self.goal_mm)

    def telemetry(self) -> dict:
        gt = self.gt_center
        return {"e_mm": self.world.tip_error_mm(), "contact": bool(self.world.in_contact),
                "contacts": int(self.world.contacts), "progress_mm": self.world.progress_mm,
                "indent_mm": self.world.indent_mm, "contact_force_n": self.world.contact_force_n,
                "contact_time_s": float(self.world.contact_time_s),
                "max_indent_mm": float(self.world.max_indent_mm),
                "max_force_n": float(self.world.max_force_n),
                "stall_steps": int(self.world.stall_steps),
                "gt_x": None if gt is None else float(gt[0]),
                "gt_y": None if gt is None else float(gt[1])}

    def centerline(self, n: int = 400) -> np.ndarray:
        """Ground-truth centreline (n, 3) mm from the opening to the goal plane."""
        z_max = float(self.goal_mm) if self.goal_mm is not None else 130.0
        return self.world.phantom.centerline_points(n, 0.0, z_max)


def build_sim_rig(rig_cfg: Mapping, phantom_id: str = "A", hue: float | None = None, seed: int = 0,
                  q0=None) -> SimRig:
    """SimRig from the ``rig`` config (configs/rig/sim.yaml: robot, camera, phantom (its ``wall``
    contact parameters) and the rig keys, every one of which it needs)."""
    cfg = dict(rig_cfg)
    phantom = paper_phantom(str(phantom_id), hue=hue, seed=seed)
    robot = Robot(RobotParams.from_dict(dict(cfg.get("robot") or {}), "rig.robot"), seed=seed)
    renderer = Renderer(phantom, **dict(cfg.get("camera") or {}))
    wall = dict((cfg.get("phantom") or {}).get("wall") or {})
    world = SimWorld(phantom, robot, renderer, seed=seed, contact=wall)
    q_init = cfg.get("q0") if q0 is None else q0
    if q_init is not None:
        world.reset(np.asarray(q_init, dtype=float))
    known = {"kind", "robot", "camera", "q0", "dt_phys_s", "latency_s", "pixel_noise_std",
             "drop_prob", "goal_mm", "oracle_noise_px", "phantom", "tracker_hz",
             "tracker_noise_mm"}
    check_keys(cfg, known, "rig (sim)")
    return SimRig(world, float(cfg["dt_phys_s"]), float(cfg["latency_s"]),
                  float(cfg["pixel_noise_std"]), float(cfg["drop_prob"]),
                  cfg["goal_mm"], seed, float(cfg["tracker_hz"]), float(cfg["tracker_noise_mm"]))
