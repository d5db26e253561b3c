"""The simulated world: a robot inside a phantom, seen by the tip camera.

Wall contact: the tip is in contact when its distance to the centreline exceeds the lumen radius
minus the robot radius (7.5 - 5 = 2.5 mm by default). ``contacts`` counts contact events (a new
contact after at least one step free of contact). The world does not push the robot back; it
records. ``progress_mm`` is the tip's z from the opening (z = 0, where the tip starts).
"""

from __future__ import annotations

import numpy as np

from servo.sim.phantom import Phantom
from servo.sim.render import Renderer, RenderResult
from servo.sim.robot import Robot


class SimWorld:
    """Robot + phantom + renderer stepped together; time ``t`` in s, frame counter ``frame``."""

    def __init__(self, phantom: Phantom, robot: Robot, renderer: Renderer | None = None,
                 seed: int = 0) -> None:
        self.phantom = phantom
        self.robot = robot
        self.renderer = renderer if renderer is not None else Renderer(phantom)
        if self.renderer.phantom is not phantom:
            raise ValueError("SimWorld: the renderer must render the same phantom")
        self.seed = seed
        self.reset()

    def reset(self, q0: np.ndarray | None = None) -> None:
        """Reset the robot (to ``q0``), time, frame counter and contact statistics."""
        self.robot.reset(q0)
        self.t = 0.0
        self.frame = 0
        self.contacts = 0
        self.contact_steps = 0
        self._in_contact = self.wall_contact()

    def step(self, qdot: np.ndarray, dt: float) -> None:
        """Apply the joint velocity command [rev/s, rev/s, mm/s] for ``dt`` s."""
        self.robot.step(qdot, dt)
        self.t += dt
        c = self.wall_contact()
        if c:
            self.contact_steps += 1
            if not self._in_contact:
                self.contacts += 1
        self._in_contact = c

    def observe(self) -> RenderResult:
        """Render the tip camera's current view (artefacts seeded by world seed and frame)."""
        p, r = self.robot.tip_pose()
        out = self.renderer.render(p, r, seed=self.seed, t=self.frame)
        self.frame += 1
        return out

    def tip_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Tip position (3,) mm and camera rotation (3,3) in the world frame."""
        return self.robot.tip_pose()

    def tip_error_mm(self) -> float:
        """Distance (mm) from the tip to the phantom centreline."""
        return self.phantom.closest(self.robot.tip_pose()[0])[1]

    def wall_contact(self) -> bool:
        """True when the tip is closer to the wall than the robot radius."""
        margin = self.phantom.radius_mm - self.robot.params.robot_radius_mm
        return self.tip_error_mm() > margin

    @property
    def progress_mm(self) -> float:
        """Tip z (mm) measured from the phantom opening (z = 0, the tip's start)."""
        return float(self.robot.tip_pose()[0][2])

    @property
    def in_contact(self) -> bool:
        return self._in_contact
