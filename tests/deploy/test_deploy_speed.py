"""The pieces of the faster update(): in-place preprocessing, the ring window, the lazy
Detection mask, the camera/network/legacy post-processing on the red model, decide_stats, and the
runtime in the servo telemetry."""

from __future__ import annotations

import numpy as np
import pytest

from benchmarks.legacy_detector import make_detector
from deploy import Detection, LumenDetector
from deploy.decision import DecisionRule, decide, decide_stats
from deploy.preprocess import preprocess_frame, preprocess_frame_into
from deploy.sessions import _InferThread
from deploy.window import FrameWindow
from servo.control.law import ControlConfig
from servo.loop.servo_loop import ServoLoop
from servo.loop.telemetry import COLUMNS, read_telemetry
from servo.loop.types import LoopConfig


@pytest.mark.parametrize("cam", [(480, 640), (64, 64), (30, 50), (200, 90)])
def test_preprocess_into_is_bit_identical(cam):
    rng = np.random.default_rng(1)
    f = rng.integers(0, 256, (*cam, 3), dtype=np.uint8)
    out = np.full((3, 64, 64), np.nan, np.float32)
    scratch = np.empty((64, 64, 3), np.uint8)
    assert np.array_equal(preprocess_frame_into(f, 64, out, scratch), preprocess_frame(f, 64))
    assert np.array_equal(preprocess_frame_into(f[:, ::-1], 64, out), preprocess_frame(
        np.ascontiguousarray(f[:, ::-1]), 64))


def _reference_windows(frames, T):
    """The window the old shifting buffer gave: the first frame fills every slot."""
    buf, out = None, []
    for f in frames:
        buf = np.stack([f] * T) if buf is None else np.concatenate([buf[1:], f[None]])
        out.append(buf[None].copy())
    return out


@pytest.mark.parametrize("T", [1, 2, 3, 5])
def test_ring_window_matches_shifting_window(T):
    rng = np.random.default_rng(T)
    frames = [rng.random((3, 4, 5), dtype=np.float32) for _ in range(11)]
    w = FrameWindow(T, (3, 4, 5))
    ref = _reference_windows(frames[:7], T) + _reference_windows(frames[7:], T)
    got = []
    for i, f in enumerate(frames):
        if i == 7:
            w.reset()
        x = w.push(f) if i % 2 else w.push_with(lambda out, f=f: np.copyto(out, f))
        assert x.shape == (1, T, 3, 4, 5) and x.flags["C_CONTIGUOUS"]
        got.append(x.copy())
    for a, b in zip(got, ref, strict=True):
        assert np.array_equal(a, b)
    with pytest.raises(ValueError, match="expected"):
        w.push(np.zeros((3, 4, 4), np.float32))


def test_detection_mask_is_lazy_and_read_only():
    calls = []

    def make():
        calls.append(1)
        return np.ones((2, 3), np.uint8)

    d = Detection(True, (1.0, 1.0), (1.0, 1.0), make, 0.5, 0.001)
    assert not d.mask_computed and not calls and "lazy" in repr(d)
    assert d.mask.shape == (2, 3) and d.mask.sum() == 6 and len(calls) == 1  # computed once
    assert d.mask_computed and d.reason == "ok"
    with pytest.raises(AttributeError, match="read-only"):
        d.found = False
    plain = Detection(False, None, None, None, 0.0, 0.0, "empty")  # positional, as servo/collect
    assert plain.mask is None and plain.reason == "empty"
    import copy
    import pickle

    lazy = Detection(True, (1.0, 2.0), (1.0, 2.0), lambda: np.eye(3, dtype=np.uint8), 0.3, 0.01)
    back = pickle.loads(pickle.dumps(lazy))
    assert back == lazy and back.mask_computed and np.array_equal(back.mask, np.eye(3))
    assert copy.copy(plain) == plain and plain != lazy


def test_decide_stats_is_decide():
    rng = np.random.default_rng(0)
    rule = DecisionRule()
    for _ in range(50):
        prob = rng.random((20, 30), dtype=np.float32) ** rng.uniform(0.2, 3)
        mask = (prob >= 0.5).astype(np.uint8)
        n = int(mask.sum())
        ins = float(prob[mask > 0].mean()) if n else 0.0
        out = float(prob[mask == 0].mean()) if n < mask.size else 0.0
        assert decide_stats(n, mask.size, ins, out, rule) == decide(mask, prob, rule)
    m = np.zeros((4, 4), np.uint8)
    m[:3] = 1
    assert decide_stats(12, 16, None, 0.0).reason == decide(m).reason == "too_large"


@pytest.mark.parametrize("post", ["camera", "network", "legacy"])
def test_each_path_finds_the_red_disk_in_camera_pixels(red_folder, disk_frame, post):
    f = disk_frame(640, 480, 410, 170, 60)  # 64 px network: 10 camera px per network px
    d = make_detector(red_folder, postprocess=post, fov=None).update(f)
    assert d.found and np.hypot(d.raw_center[0] - 410, d.raw_center[1] - 170) < 1.0, d
    assert d.mask.shape == (480, 640) and abs(d.mask.sum() - np.pi * 60 ** 2) < 0.05 * 3.2e4
    dark = np.full((48, 64, 3), 40, np.uint8)
    dark[::2, ::2] = 60  # texture, so the network is asked (a uniform frame stops at rule 0)
    empty = make_detector(red_folder, postprocess=post).update(dark)
    assert not empty.found and empty.reason == "empty" and empty.mask.sum() == 0


def test_bad_postprocess_or_members_is_a_clear_error(red_folder):
    with pytest.raises(ValueError, match="postprocess='fast'.*camera, network$"):
        LumenDetector(red_folder, postprocess="fast")
    with pytest.raises(ValueError, match="members='both'.*auto, parallel, graph"):
        LumenDetector(red_folder, members="both")


def test_runtime_label_in_telemetry(red_folder, tmp_path):
    from tests.helpers.rigs import LinearRig

    det = LumenDetector(red_folder, backend="onnxruntime")
    assert det.runtime_label == "onnxruntime/fp32 threads=1 members=graph post=camera"
    assert "runtime" in COLUMNS
    rig = LinearRig(np.array([[120.0, 10.0], [-15.0, 100.0]]), s0=(80, 60))
    ServoLoop(rig, det, ControlConfig(), LoopConfig(max_time_s=1.0),
              telemetry_path=tmp_path / "t.csv").run()
    tel = read_telemetry(tmp_path / "t.csv")
    assert len(tel["runtime"]) >= 2 and set(tel["runtime"]) == {det.runtime_label}


def test_member_thread_runs_hands_back_errors_and_stops():
    """deploy.sessions._InferThread (members="parallel"): runs the request off the calling
    thread, re-raises its error in wait(), and its thread ends on close()."""
    import threading

    import numpy as np
    import pytest

    class Req:
        def __init__(self):
            self.seen, self.fail = [], False

        def infer(self, inputs, share_inputs=False):
            self.seen.append((threading.current_thread().name, float(inputs[0][0])))
            if self.fail:
                raise RuntimeError("boom")

    r = Req()
    t = _InferThread(r)
    t.start(np.array([1.0]))
    t.wait()
    assert r.seen == [("openvino-member", 1.0)]
    r.fail = True
    t.start(np.array([2.0]))
    with pytest.raises(RuntimeError, match="boom"):
        t.wait()
    r.fail = False
    t.start(np.array([3.0]))
    t.wait()  # the error was handed over once, not kept
    assert [v for _, v in r.seen] == [1.0, 2.0, 3.0]
    t.close()
    t.thread.join(timeout=5.0)
    assert not t.thread.is_alive()
