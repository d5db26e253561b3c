"""Wall contact (servo.world.contact via SimWorld): nothing passes through the wall, the wall
indents up to its limit, the segment deflects, the tip slides or the stage stalls; the opening."""

import numpy as np
import pytest

from servo.world.contact import ContactParams, feasible_position
from servo.world.phantom import paper_phantom
from servo.world.render import Renderer
from servo.world.robot import Robot, RobotParams, cc_batch, pcc_shape
from servo.world.trajectory import TrajectoryParams, camera_trajectory
from servo.world.world import ImpossiblePose, SimWorld

TOL = 0.05


def _world(path="A", wall=None, **robot):
    ph = paper_phantom(path)
    return SimWorld(ph, Robot(RobotParams.from_dict(robot), seed=0), Renderer(ph, 48, 36),
                    contact=wall)


def _bound_holds(w):
    rr = w.robot.params.robot_radius_mm
    assert w.indent_mm <= w.contact_model.params.max_indent_mm + 1e-9
    if w.progress_mm >= 0:
        assert w.tip_error_mm() <= w.phantom.radius_mm - rr + w.indent_mm + TOL
        assert w.tip_error_mm() < w.phantom.radius_mm   # the camera stays in the indented lumen
    assert w.wall_bound_mm() <= TOL


def test_pose_forced_into_the_wall_is_resolved_or_refused():
    w = _world()
    # a bend that would put the free tip 5.5 mm off the centreline, 40 mm inside the tube
    w.reset(np.array([0.05, 0.0, 40.0]))
    assert w.in_contact and w.indent_mm > 0 and w.contact_force_n > 0
    _bound_holds(w)
    assert w.robot.contact_bend.sum(axis=0)[0] < 0   # the wall bent the segment back
    obs = w.observe()
    assert obs.center_px is not None              # the lumen is still in view
    with pytest.raises(ValueError, match="wall.max_indent_mm"):
        SimWorld(w.phantom, Robot(seed=0), w.renderer, contact={"max_indent_mm": 6.0})


def test_bending_into_the_wall_never_passes_through_it():
    w = _world()
    w.reset(np.array([0.0, 0.0, 10.0]))
    for k in range(150):                           # bend hard right, then hard left
        w.step(np.array([0.5 if k < 50 else -0.5, 0.0, 0.0]), 0.02)
        _bound_holds(w)
    assert w.contacts == 2 and w.max_indent_mm == pytest.approx(1.5)


def test_insertion_against_the_wall_slides_or_stalls():
    w = _world()
    w.reset(np.array([0.06, 0.0, 10.0]))          # pressed against the wall
    z0 = w.progress_mm
    for _ in range(100):
        w.step(np.array([0.0, 0.0, 10.0]), 0.02)
        _bound_holds(w)
        assert w.in_contact
    assert w.progress_mm > z0 + 15.0 and w.stall_steps == 0   # the tip slid along the wall
    s = _world(wall={"friction": 5.0}, stall_force_n=0.5)
    s.reset(np.array([0.1, 0.0, 10.0]))
    z1 = s.progress_mm
    for _ in range(50):
        s.step(np.array([0.0, 0.0, 10.0]), 0.02)
        _bound_holds(s)
    assert s.stall_steps > 0 and s.progress_mm < z1 + 1.0    # friction stalled the insertion


@pytest.mark.parametrize("bad", [{"stiffness_n_mm": -1.0}, {"max_indent_mm": 8.0},
                                 {"friction": -0.1}, {"stifness_n_mm": 1.0}])
def test_contact_parameters_out_of_range_are_errors(bad):
    with pytest.raises(ValueError, match="phantom.wall"):
        ContactParams.from_dict(bad)


def test_robot_starts_in_front_of_the_opening_and_sees_the_face():
    w = _world()
    w.reset(np.array([0.0, 0.0, -20.0]))          # tip 20 mm before the mould face
    assert w.progress_mm == pytest.approx(-20.0, abs=0.05) and not w.in_contact
    rd = Renderer(w.phantom, 64, 48, artefacts=False)
    p, r = w.tip_pose()
    g = rd.cast(p, r)
    kinds = set(np.unique(g["kind"]).tolist())
    assert kinds >= {1, 2}                         # the tube through the mouth and the face
    out = rd.render(p, r)
    face = (g["kind"] == 2).reshape(48, 64)
    assert out.mask[face].sum() == 0 and out.mask.sum() > 0
    assert out.image_rgb[face].mean() > 5          # the face is lit and textured
    # the mouth: the lumen at the image centre; a camera looking away sees the room, no lumen
    away = rd.render(np.array([0.0, 0.0, -5.0]), np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]]))
    assert away.center_px is None


def test_feasible_position_keeps_free_camera_views_possible():
    ph = paper_phantom("B")
    p = feasible_position(ph, np.array([6.5, 0.0, 20.0]), 5.0, 1.5)
    assert ph.closest(p)[1] == pytest.approx(4.0, abs=0.01)
    q = feasible_position(ph, np.array([12.0, 0.0, -1.0]), 5.0, 1.5)   # against the face
    assert q[2] == pytest.approx(-3.5)


def test_impossible_start_pose_is_refused_with_a_clear_message(monkeypatch):
    w = _world()
    monkeypatch.setattr(w.contact_model, "solve",
                        lambda *a, **k: type("S", (), {"residual_mm": 3.0, "bend": np.zeros(2),
                                                       "indent_mm": 1.5, "force_n": 1.0,
                                                       "in_contact": True})())
    with pytest.raises(ImpossiblePose, match="impossible.*inside the\\s+wall"):
        w.reset(np.array([0.3, 0.0, 40.0]))


def test_synthetic_views_include_the_face_and_only_possible_positions():
    ph = paper_phantom("C", seed=2)
    prm = TrajectoryParams(start_mm=(-30.0, -25.0), advance_mm=(60.0, 70.0), wall_approach_prob=1.0,
                           wall_offset_mm=6.0)
    poses = camera_trajectory(ph, 30, np.random.default_rng(0), prm, 5.0, 1.5)
    assert poses[0][0][2] < -20.0                      # starts in front of the opening
    rd = Renderer(ph, 48, 36, artefacts=False)
    assert (rd.cast(*poses[0])["kind"] == 2).any()       # the mould face is in view
    for p, _ in poses:
        a, _ = ph.entry_coords(p)
        if a >= 0:
            assert ph.closest(p)[1] <= 7.5 - 5.0 + 1.5 + 1e-6   # never through the wall


def test_contact_solve_reproduces_the_reference_trajectory():
    """The vectorised kinematics and the cheaper line search (2026-12-13) changed no result:
    path D bent and inserted into the wall (80 of 100 steps in contact) gives the poses of the
    solve before the speed-up (tests/servo/world/data/path_d_contact_reference.json, written by the
    previous code) to 1e-7 (bit for bit on the machine that wrote it; another CPU rounds
    differently). A deliberate change of the physics regenerates that file."""
    import json
    from pathlib import Path

    ref = json.loads((Path(__file__).parent / "data" / "path_d_contact_reference.json").read_text())
    w = _world("D")
    got = {k: [] for k in ("tip_p", "bends", "q", "indent", "force")}
    for k in range(ref["steps"][-1] + 1):
        w.step(np.array([0.05, 0.02, 2.0]), 0.02)
        if k in ref["steps"]:
            got["tip_p"].append(w.tip_pose()[0])
            got["bends"].append(w.robot.piece_bends())
            got["q"].append(w.robot.q.copy())
            got["indent"].append(w.indent_mm)
            got["force"].append(w.contact_force_n)
    assert w.contact_steps == ref["contact_steps"]
    for key, v in got.items():
        np.testing.assert_allclose(np.asarray(v), np.asarray(ref[key]), rtol=0, atol=1e-7,
                                   err_msg=key)


def test_piecewise_shape_is_the_chain_of_its_pieces_arcs():
    """pcc_shape (all arcs in one call) == chaining cc_batch piece by piece, bit for bit."""
    rng = np.random.default_rng(5)
    for lead, n, fr in [((), 4, (0.5, 1.0)), ((9,), 4, (0.5, 1.0)), ((2, 3), 2, (0.3, 0.6)),
                        ((), 1, (1.0,))]:
        b = rng.normal(0.0, 0.3, lead + (n, 2))
        b[..., 0, :] = 0.0                                   # a straight piece (series branch)
        f = np.asarray(fr)
        pos, rot, pts = np.zeros(lead + (3,)), np.broadcast_to(np.eye(3), lead + (3, 3)), []
        for j in range(n):
            ps, _ = cc_batch(b[..., j, 0, None] * f, b[..., j, 1, None] * f, 17.5 * f)
            pts.append(pos[..., None, :] + np.einsum("...ij,...mj->...mi", rot, ps))
            pe, re = cc_batch(b[..., j, 0], b[..., j, 1], 17.5)
            pos, rot = pos + np.einsum("...ij,...j->...i", rot, pe), rot @ re
        got = pcc_shape(b, 17.5 * n, fr)
        assert np.array_equal(got[0], np.concatenate(pts, axis=-2))
        assert np.array_equal(got[1], pos) and np.array_equal(got[2], rot)
