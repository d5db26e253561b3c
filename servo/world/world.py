"""The simulated world: a robot in front of and inside a phantom, seen by the tip camera.

Wall contact (servo.world.contact): the tip and the steerable segment (radius ``robot_radius_mm``)
meet the tube wall and the mould face; the silicone indents elastically up to
``max_indent_mm``, the segment deflects under the contact force (quasi-static equilibrium solved
after every physics step) and, inserting against the wall, the tip slides or the stage stalls
(friction). Nothing passes through the wall: the tip's distance to the centreline stays
<= radius - robot_radius + indentation. ``contacts`` counts contact events (a new contact after at
least one step free of contact), ``contact_time_s`` the time in contact. ``progress_mm`` is the
tip's z from the opening (z = 0).
"""

from __future__ import annotations

import numpy as np

from servo.world.contact import ContactModel, ContactParams, ContactState
from servo.world.phantom import Phantom
from servo.world.render import Renderer, RenderResult
from servo.world.robot import Robot

#: Penetration (mm) beyond the maximum indentation that makes a pose impossible.
POSE_TOL_MM = 0.05


class ImpossiblePose(ValueError):
    """A robot pose that cannot exist: part of the robot inside the wall beyond what it can indent."""


class SimWorld:
    """Robot + phantom + renderer stepped together; time ``t`` in s, frame counter ``frame``.
    ``contact``: wall parameters (servo.world.contact.ContactParams or its dict; default values)."""

    def __init__(self, phantom: Phantom, robot: Robot, renderer: Renderer | None = None,
                 seed: int = 0, contact: ContactParams | dict | None = None) -> None:
        self.phantom = phantom
        self.robot = robot
        self.renderer = renderer if renderer is not None else Renderer(phantom)
        if self.renderer.phantom is not phantom:
            raise ValueError("SimWorld: the renderer must render the same phantom")
        cp = contact if isinstance(contact, ContactParams) else ContactParams.from_dict(contact)
        rp = robot.params
        self.contact_model = ContactModel(phantom, cp, rp.robot_radius_mm,
                                          rp.bending_stiffness_nmm2, rp.segment_length_mm,
                                          pieces=rp.pieces, body_length_mm=rp.body_length_mm)
        self.seed = seed
        self.reset()

    def reset(self, q0: np.ndarray | None = None) -> None:
        """Reset the robot (to ``q0``), time, frame counter and contact statistics. A pose that
        cannot exist (the robot inside the wall beyond the maximum indentation) raises
        ImpossiblePose (a ValueError) naming q0."""
        self.robot.reset(q0)
        self.t = 0.0
        self.frame = 0
        self.contacts = 0
        self.contact_steps = 0
        self.contact_time_s = 0.0
        self.stall_steps = 0
        self.max_indent_mm = 0.0
        self.max_force_n = 0.0
        self.stalled = False
        self._solve(continued=False)
        st = self.contact_state
        if st.residual_mm > POSE_TOL_MM:
            raise ImpossiblePose(
                f"start pose q0={np.round(self.robot.q, 4).tolist()} is impossible: the robot would "
                f"be {st.residual_mm + self.contact_model.params.max_indent_mm:.2f} mm inside the "
                f"wall (max indentation {self.contact_model.params.max_indent_mm} mm)")
        self._in_contact = st.in_contact
        self._note(st, 0.0)

    def _solve(self, continued: bool = True) -> ContactState:
        r = self.robot
        prev = r.piece_bends() if continued else None
        st = self.contact_model.solve(r.commanded_bend(), r.base_position(), prev,
                                      iters=8 if continued else 60)
        r.contact_bend = st.bend - r.commanded_bend() / r.params.pieces
        self.contact_state = st
        return st

    def _note(self, st: ContactState, dt: float) -> None:
        self.max_indent_mm = max(self.max_indent_mm, st.indent_mm)
        self.max_force_n = max(self.max_force_n, st.force_n)
        if st.in_contact:
            self.contact_time_s += dt

    def step(self, qdot: np.ndarray, dt: float) -> None:
        """Apply the joint velocity command [rev/s, rev/s, mm/s] for ``dt`` s, then solve the
        contact (quasi-static); an insertion whose wall friction exceeds the stall force stalls."""
        r = self.robot
        q3_old = float(r.q[2])
        r.step(qdot, dt)
        self.t += dt
        st = self._solve()
        self.stalled = False
        if (st.in_contact and r.q[2] > q3_old
                and self.contact_model.params.friction * st.force_n > r.params.stall_force_n):
            r.q[2] = q3_old                   # the tip sticks: the insertion stalls
            r.qdot[2] = 0.0
            r.stage_accel = 0.0               # the carriage stops with it
            self.stalled = True
            self.stall_steps += 1
            st = self._solve()
        c = st.in_contact
        if c:
            self.contact_steps += 1
            if not self._in_contact:
                self.contacts += 1
        self._in_contact = c
        self._note(st, dt)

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
        """Distance (mm) from the tip to the phantom centreline (extended straight out of the
        opening for a tip in front of the face)."""
        return self.phantom.axis_error(self.robot.tip_pose()[0])

    def wall_contact(self) -> bool:
        """True when the robot indents the wall (or the mould face)."""
        return self.contact_state.in_contact

    @property
    def indent_mm(self) -> float:
        """Wall indentation (mm, >= 0) by the robot now."""
        return float(self.contact_state.indent_mm)

    @property
    def contact_force_n(self) -> float:
        """Normal contact force (N) now."""
        return float(self.contact_state.force_n)

    def wall_bound_mm(self) -> float:
        """How far (mm) the tip is beyond radius - robot_radius + indentation: <= 0 means the
        bound holds (checked for a tip in the tube, z >= 0; in front of the face it is the
        penetration of the face beyond the indentation)."""
        p = self.robot.tip_pose()[0]
        rr = self.robot.params.robot_radius_mm
        a, _ = self.phantom.entry_coords(p)
        if a >= 0:
            return self.tip_error_mm() - (self.phantom.radius_mm - rr + self.indent_mm)
        return float(rr - self.phantom.clearance(p[None])[0] - self.indent_mm)

    @property
    def progress_mm(self) -> float:
        """Tip z (mm) measured from the phantom opening (z = 0)."""
        return float(self.robot.tip_pose()[0][2])

    @property
    def in_contact(self) -> bool:
        return self._in_contact
