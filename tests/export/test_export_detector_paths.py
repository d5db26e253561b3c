"""update()'s post-processing paths on the toy dataset's real frames: ``postprocess="camera"``
(the default) gives the original path's (benchmarks/legacy_detector.py) mask, decision and centre; ``"network"``
decides at network resolution, its centre is within 0.3 network pixels of the legacy one and its
lazily computed mask is the legacy mask. Two unsure models: a trained toy ensemble (slow: it
trains and exports) and a hand-built one as unsure on these frames (tests.conftest.toy_onnx, in
the quick suite). onnxruntime only (OpenVINO's members-in-parallel mode is checked in
runtimes_cases.py, in its own process)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from benchmarks.legacy_detector import make_detector
from deploy.sources import read_image
from lumenseg.data.format import load_dataset
from lumenseg.export.export import export_model
from tests.helpers.data import make_toy_dataset
from tests.helpers.models import toy_onnx


@pytest.fixture(scope="module")
def trained(toy_runs, tmp_path_factory):
    """(model folder, dataset): the toy ensemble (12 training steps per member), exported."""
    out = tmp_path_factory.mktemp("paths") / "ens"
    export_model(toy_runs["ensemble"], out, {})
    return out, toy_runs["root"]


@pytest.fixture(scope="module")
def handmade(tmp_path_factory):
    """(model folder, dataset): prob = sigmoid(2.5 (0.3 - grey level)) on toy_runs' dataset (the
    same call): the dark lumen is the mask, and as unsure as the trained model (every frame
    "low_confidence" with the default rule, every mask accepted by the permissive one)."""
    base = tmp_path_factory.mktemp("paths")
    root = make_toy_dataset(base / "data", n_cases=4, n_frames=6, size=(48, 64), seed=1)
    toy_onnx(3, 32, 32, channel="grey", dark=True, threshold=0.3, k=2.5, folder=base / "hand")
    return base / "hand", root


def _videos(root, scale: float = 1.0):
    """Each toy case's frames (BGR uint8), optionally enlarged (a camera larger than the net)."""
    for case in load_dataset(root).cases:
        frames = [read_image(case.image_path(f)) for f in case.frames]
        if scale != 1.0:
            frames = [cv2.resize(f, None, fx=scale, fy=scale, interpolation=cv2.INTER_LINEAR)
                      for f in frames]
        yield frames


def _run_all(folder, videos, **kw):
    dets = {p: make_detector(folder, postprocess=p, **kw) for p in ("legacy", "camera", "network")}
    out = {p: [] for p in dets}
    for frames in videos:
        for d in dets.values():
            d.reset()
        for f in frames:
            for p, d in dets.items():
                out[p].append(d.update(f))
    return out


# both models are unsure: with the default rule every frame is "low_confidence"; the
# permissive rule accepts every non-empty mask, so the centres are compared
PERMISSIVE = {"min_confidence": 0.0, "min_margin": -1.0}


@pytest.mark.parametrize("scale", [1.0, 5.0])  # 64x48 and 320x240 camera, 32 px network
@pytest.mark.parametrize("fov", [None, "auto"])
@pytest.mark.parametrize("rule", ["default", "permissive"])
@pytest.mark.parametrize("model", ["handmade", pytest.param("trained", marks=pytest.mark.slow)])
def test_fast_paths_match_the_legacy_path(request, model, scale, fov, rule):
    folder, root = request.getfixturevalue(model)
    out = _run_all(folder, _videos(root, scale), fov=fov,
                   decision=PERMISSIVE if rule == "permissive" else None)
    leg, cam, net = out["legacy"], out["camera"], out["network"]
    if rule == "permissive":
        assert sum(d.found for d in leg) >= len(leg) // 2, "the toy model should find the lumen"
    else:
        assert {d.reason for d in leg} - {"ok"}, "some frames should be rejected"
    for a, b in zip(leg, cam, strict=True):
        assert np.array_equal(a.mask, b.mask) and b.mask.dtype == np.uint8
        assert (a.found, a.reason) == (b.found, b.reason)
        assert abs(a.area - b.area) < 1e-12
        if a.found:
            assert np.allclose(a.raw_center, b.raw_center, atol=1e-9)
            assert np.allclose(a.center, b.center, atol=1e-9)
    agree, errs = 0, []
    for a, b in zip(leg, net, strict=True):
        assert not b.mask_computed  # the camera-size mask is built only when asked for
        m = b.mask
        assert b.mask_computed and m.shape == a.mask.shape and m.dtype == np.uint8
        assert np.array_equal(m, a.mask)  # the lazy mask is the legacy mask, bit for bit
        agree += a.found == b.found
        if a.found and b.found:
            errs.append(np.hypot(*np.subtract(a.raw_center, b.raw_center)))
            assert abs(a.area - b.area) < 0.02
    assert agree >= 0.95 * len(leg), f"found agrees on {agree}/{len(leg)} frames"
    if errs:  # the network path quantises the boundary to network pixels: measured here up to
        # 0.26 of a network pixel (0.52 px at 2 camera px per network px), 0.1 on average
        px = max(leg[0].mask.shape[1] / 32, leg[0].mask.shape[0] / 32)  # camera px per net px
        assert max(errs) <= 0.3 * px and np.mean(errs) <= 0.15 * px, (max(errs), np.mean(errs))

