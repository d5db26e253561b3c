"""Path D (the S) at its goal: one constant-curvature arc on the straight stage cannot reach it
inside the lumen; the segment that conforms under wall contact (piecewise constant curvature)
can, with the insertion still free to slide (docs/results/bench.md)."""

import numpy as np
import pytest

from servo.world.phantom import paper_phantom
from servo.world.render import Renderer
from servo.world.robot import Robot, RobotParams, cc_batch
from servo.world.world import ImpossiblePose, SimWorld

R, RR, DMAX, L, BODY = 7.5, 5.0, 1.5, 70.0, 58.0


def single_arc_best_mm(ph, tip_z: float) -> float:
    """Smallest, over the in-plane bends of one 70 mm arc whose base is on the stage axis (the
    tip at ``tip_z``), of the largest distance of the backbone or the rigid body from the
    centreline (mm): above R - r + d_max = 4 mm the robot cannot be there."""
    u = np.linspace(0.0, 1.0, 15)
    best = np.inf
    for th in np.linspace(-1.0, 1.0, 101):
        pts, _ = cc_batch(th * u, 0.0 * u, L * u)                    # (15, 3), base frame
        base_z = tip_z - pts[-1, 2]
        body = np.stack([0 * u[:8], 0 * u[:8], base_z - np.linspace(0.0, BODY, 8)], 1)
        allp = np.concatenate([pts + [0.0, 0.0, base_z], body])
        allp = allp[allp[:, 2] >= 0]                                   # in the tube
        best = min(best, float(np.linalg.norm(ph.axis_offset(allp), axis=1).max()))
    return best


def test_one_arc_on_the_straight_stage_cannot_reach_the_goal_of_path_d():
    lim = R - RR + DMAX
    assert single_arc_best_mm(paper_phantom("D"), 130.0) > lim + 1.0      # 5.8 mm
    assert single_arc_best_mm(paper_phantom("D"), 100.0) < R - RR          # the first curve: fine
    for name in "BC":                                                      # one curve: an arc fits
        assert single_arc_best_mm(paper_phantom(name), 130.0) < R - RR


def _world(pieces: int):
    ph = paper_phantom("D")
    return SimWorld(ph, Robot(RobotParams(segment_pieces=pieces), seed=0), Renderer(ph, 8, 8))


def test_conforming_segment_holds_the_tip_at_the_goal_of_path_d_and_can_slide():
    w = _world(4)
    w.reset(np.array([0.05, 0.0, 132.0]))          # stage at 132 mm, tendons bent slightly right
    assert w.progress_mm >= 130.0                  # the goal plane
    assert w.tip_error_mm() < 1.0                  # near the centreline, past the S
    assert w.wall_bound_mm() <= 0.05               # inside the indented lumen
    assert w.contact_state.residual_mm <= 0.05     # nothing inside the mould
    assert w.in_contact                            # the wall shapes the segment ...
    bends = w.robot.piece_bends()[:, 0]
    assert bends[0] < 0 < bends[-1]                # ... into an S: left at the base, right at the tip
    # the wall friction stays below the insertion's thrust: the stage is not stalled there
    assert w.contact_model.params.friction * w.contact_force_n < w.robot.params.stall_force_n
    with pytest.raises(ImpossiblePose):            # one arc (the earlier model's shape) cannot
        _world(1).reset(np.array([0.05, 0.0, 132.0]))


def test_segment_pieces_must_be_a_whole_number():
    with pytest.raises(ValueError, match="segment_pieces"):
        RobotParams.from_dict({"segment_pieces": 2.5})
    assert RobotParams.from_dict({"segment_pieces": 1}).pieces == 1
