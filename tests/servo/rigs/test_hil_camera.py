"""The HIL bench's emulated camera (servo.rigs.hil.SimCapture, servo.rigs.hil_render): frame j
shows the pose at its capture time and is delivered latency_s later; rendered in the camera thread
or in a child process, the frames are the same bytes; bad rig.camera_render* input is refused."""

import numpy as np
import pytest

from servo.rigs.hil import SimCapture, open_hil
from servo.rigs.hil_firmware import HilWorld
from servo.rigs.hil_render import FrameMaker, RenderProcess
from servo.world.phantom import paper_phantom
from servo.world.render import Renderer
from servo.world.robot import Robot, RobotParams
from servo.world.world import SimWorld
from tests.helpers.rigs import HandClock

SPEC = {"phantom_id": "A", "hue": None, "seed": 3, "world_seed": 3,
        "camera": {"width": 32, "height": 24}, "pixel_noise_std": 2.0}


def _hw() -> HilWorld:
    ph = paper_phantom("A", seed=3)
    world = SimWorld(ph, Robot(RobotParams(), seed=3), Renderer(ph, 32, 24), seed=3)
    hw = HilWorld(world, HandClock(), 0.02)
    hw.poses.clear()
    for k in range(1000):                         # a pose history: z = 1000 x bench time (mm)
        hw.poses.append((k * 0.001, np.array([0.0, 0.0, float(k)]), np.eye(3)))
    return hw


def _blank(*_):
    return np.zeros((24, 32, 3), np.uint8), np.zeros((24, 32), np.uint8)


def test_a_frame_shows_the_pose_at_capture_and_arrives_latency_later():
    hw = _hw()
    calls = []

    def make(idx, p, R):
        calls.append((idx, hw.clock(), float(p[2])))
        hw.clock.t += 0.008                       # the render takes 8 ms (bench)
        return _blank()

    cap = SimCapture(hw, make, fps=25.0, latency_s=0.05)
    for j in range(3):
        ok, _ = cap.read()
        assert ok and hw.clock() == pytest.approx(0.05 + j * 0.04)   # delivered on time
        idx, t_render, z = calls[-1]
        t_capture = j * 0.04 if j == 0 else 0.05 + (j - 1) * 0.04   # frame j's render starts
        assert idx == j and t_render == pytest.approx(t_capture)    # at its capture or after
        assert z == pytest.approx(round(1000 * j * 0.04))          # the pose at its capture
    assert cap.late == 0


def test_a_render_past_the_delivery_time_counts_the_frame_late():
    hw = _hw()

    def slow(idx, p, R):
        hw.clock.t += 0.08                        # longer than the 0.05 s latency
        return _blank()

    cap = SimCapture(hw, slow, fps=30.0, latency_s=0.05)
    assert cap.read()[0] and cap.late == 1 and hw.clock() == pytest.approx(0.08)


@pytest.mark.slow   # starts a Python process (about 2 s on a quiet machine)
def test_the_render_process_gives_the_camera_threads_frames():
    ph = paper_phantom("A", seed=3)
    local = FrameMaker(Renderer(ph, **SPEC["camera"]), 3, 2.0, 3)
    child = RenderProcess(SPEC, 32, 24, nice=0)
    try:
        p, R = np.array([0.0, 0.0, 5.0]), np.eye(3)
        for idx in range(3):                      # the noise: one generator, in frame order
            img_l, mask_l = local(idx, p + idx, R)
            img_c, mask_c = child(idx, p + idx, R)
            assert img_c.shape == (24, 32, 3) and mask_c.shape == (24, 32)
            assert np.array_equal(img_l, img_c) and np.array_equal(mask_l, mask_c)
        with pytest.raises(RuntimeError, match="ValueError"):   # a failed render: an error reply
            child(-1, p, R)                       # (a negative seed for the artefacts' generator)
        assert np.array_equal(child(3, p, R)[0], local(3, p, R)[0])   # and it goes on
    finally:
        child.close()
    assert child.proc.poll() is not None           # closed: the child has ended


@pytest.mark.parametrize("key,value,msg", [("camera_render", "gpu", "expected one of"),
                                           ("camera_render_nice", 25, r"expected an integer in \[0, 19\]")])
def test_bad_camera_render_settings_are_refused(tmp_path, key, value, msg):
    from omegaconf import OmegaConf

    from tests.helpers.config import compose

    plain = OmegaConf.to_container(compose("servo", f"runs_dir={tmp_path}", "rig=hil"),
                                   resolve=True)
    plain["rig"][key] = value
    with pytest.raises(ValueError, match=f"rig.{key}={value!r}: {msg}"):
        open_hil(plain["rig"])
