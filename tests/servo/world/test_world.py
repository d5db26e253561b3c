"""SimWorld: stepping, observing, wall contact and progress."""

import numpy as np

from servo.world.phantom import paper_phantom
from servo.world.render import Renderer
from servo.world.robot import Robot, cc_tip
from servo.world.world import SimWorld


def test_world_steps_observes_and_counts_contacts():
    ph = paper_phantom("A")
    w = SimWorld(ph, Robot(seed=0), Renderer(ph, 64, 48))
    assert not w.wall_contact() and w.contacts == 0
    assert abs(w.progress_mm) < 1.0
    obs = w.observe()
    assert obs.image_rgb.shape == (48, 64, 3) and obs.center_px is not None
    for _ in range(10):
        w.step(np.array([0.0, 0.0, 10.0]), 0.1)
    assert w.progress_mm > 8.0 and w.tip_error_mm() < 1.0 and w.contacts == 0
    for _ in range(10):  # bend hard to the right: the tip leaves the 2.5 mm margin
        w.step(np.array([0.5, 0.0, 0.0]), 0.1)
    assert w.wall_contact() and w.contacts == 1
    for _ in range(20):
        w.step(np.array([-0.5, 0.0, 0.0]), 0.1)
    assert w.contacts == 2  # back through the centre and into the opposite wall
    w.reset()
    assert w.contacts == 0 and w.frame == 0


def test_paper_paths_are_reachable_with_the_lumen_in_view():
    """Along A-D the tip can sit on the centreline (within the contact margin) with the lumen in
    view: a bending angle per stage position puts the 70 mm segment's tip on the path."""
    thetas = np.linspace(-1.5, 1.5, 3001)
    for name in "ABCD":
        ph = paper_phantom(name)
        rd = Renderer(ph, 64, 48)
        for zt in (20.0, 60.0, 100.0, 128.0):
            i = int(np.argmin(np.abs(ph.points[:, 2] - zt)))
            xc = ph.points[i, 0]
            with np.errstate(invalid="ignore", divide="ignore"):
                x = np.where(thetas == 0, 0.0, 70.0 * (1 - np.cos(thetas)) / thetas)
            th = float(thetas[np.argmin(np.abs(x - xc))])
            p_loc, r = cc_tip(th, 0.0, 70.0)
            p = p_loc + [0.0, 0.0, zt - p_loc[2]]
            assert ph.closest(p)[1] < 0.5, (name, zt)
            assert rd.render(p, r).mask.sum() > 0, (name, zt)
