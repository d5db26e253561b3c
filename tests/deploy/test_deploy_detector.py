import json
import math

import numpy as np
import pytest

from deploy import Detection, LumenDetector
from deploy.manifest import ManifestError, load_model_manifest, sha256_file
from servo.loop.detection import make_detector


def _finite(det: Detection) -> bool:
    vals = [det.area, det.latency_s]
    for c in (det.center, det.raw_center):
        if c is not None:
            vals += list(c)
    return all(math.isfinite(v) for v in vals)


def test_known_centroid_in_camera_pixels(red_folder, disk_frame):
    det = LumenDetector(red_folder)
    frame = disk_frame(320, 240, 200, 90, 40)
    d = det.update(frame)
    assert d.found and d.mask.shape == (240, 320) and d.mask.dtype == np.uint8
    assert d.raw_center == pytest.approx((200.0, 90.0), abs=1.0)
    assert d.center == d.raw_center  # first detection: the average of one point
    assert d.area == pytest.approx(math.pi * 40**2 / (320 * 240), rel=0.1)
    assert _finite(d)


def test_moving_average_over_four_frames(red_folder, disk_frame):
    det = LumenDetector(red_folder)
    xs = [80, 120, 160, 200, 240]
    ds = [det.update(disk_frame(320, 240, x, 120, 30)) for x in xs]
    assert ds[4].raw_center[0] == pytest.approx(240, abs=1.0)
    assert ds[4].center[0] == pytest.approx(np.mean(xs[1:]), abs=1.0)
    det.reset()
    assert det.update(disk_frame(320, 240, 80, 120, 30)).center[0] == pytest.approx(80, abs=1.0)


def test_empty_mask_is_not_found_and_keeps_history(red_folder, disk_frame):
    det = LumenDetector(red_folder)
    det.update(disk_frame(320, 240, 100, 100, 30))
    empty = np.full((240, 320, 3), 40, np.uint8)
    d = det.update(empty)
    assert not d.found and d.center is None and d.raw_center is None
    assert d.area == 0.0 and d.mask.sum() == 0 and _finite(d)
    d2 = det.update(disk_frame(320, 240, 200, 100, 30))
    assert d2.center[0] == pytest.approx(150, abs=1.0)  # mean of 100 and 200, empty frame skipped


def test_nonfinite_output_is_not_found(tmp_path, make_red, disk_frame):
    make_red(tmp_path / "nan", k=float("nan"))
    d = LumenDetector(tmp_path / "nan").update(disk_frame(64, 64, 30, 30, 10))
    assert not d.found and d.center is None and d.mask.sum() == 0 and _finite(d)


def test_bad_frames_are_rejected_or_resized(red_folder, disk_frame):
    det = LumenDetector(red_folder, threads=1)
    with pytest.raises(ValueError, match="uint8"):
        det.update(np.zeros((64, 64, 3), np.float32))
    with pytest.raises(ValueError, match="HxWx3"):
        det.update(np.zeros((64, 64), np.uint8))
    d = det.update(disk_frame(640, 480, 320, 240, 60))  # another size: resized
    assert d.mask.shape == (480, 640) and d.raw_center == pytest.approx((320, 240), abs=1.5)
    flipped = disk_frame(320, 240, 100, 80, 30)[:, ::-1]  # a non-contiguous view is fine
    assert not flipped.flags["C_CONTIGUOUS"]
    det.reset()
    assert det.update(flipped).raw_center == pytest.approx((219, 80), abs=1.0)


def _edit_manifest(folder, **changes):
    mp = folder / "manifest.json"
    m = json.loads(mp.read_text())
    m.update(changes)
    mp.write_text(json.dumps(m))


def _edited(**changes):
    """A damage: the manifest with ``changes``; the folder to open."""
    def damage(folder):
        _edit_manifest(folder, **changes)
        return folder
    return damage


def _no_manifest(folder):
    (folder / "manifest.json").unlink()
    return folder


def _flip_a_byte(folder):
    p = folder / "model.onnx"
    data = bytearray(p.read_bytes())
    data[len(data) // 2] ^= 0xFF
    p.write_bytes(bytes(data))
    return folder


def _truncated_with_matching_hash(folder):
    p = folder / "model.onnx"
    p.write_bytes(p.read_bytes()[:50])
    _edit_manifest(folder, sha256=sha256_file(p))
    return folder


# (what is wrong, damage(folder) -> the folder to open, the error names)
MANIFEST_REFUSALS = [
    ("missing manifest", _no_manifest, "no manifest.json"),
    ("no folder", lambda folder: folder.parent / "nowhere", "no ONNX model"),
    ("corrupted onnx", _flip_a_byte, "sha256"),
    ("unloadable onnx, matching hash", _truncated_with_matching_hash, "cannot load"),
    ("input shape", _edited(height=128), "input shape"),
    ("threshold", _edited(threshold=1.5), "threshold"),
    ("color_order", _edited(color_order="BGR"), "color_order"),
    ("model_kind", _edited(model_kind="unet3"), "model_kind"),
    ("metadata disagrees", _edited(commit="deadbeef"), "metadata 'commit'"),
]


@pytest.mark.parametrize(("damage", "fragment"), [r[1:] for r in MANIFEST_REFUSALS],
                         ids=[r[0] for r in MANIFEST_REFUSALS])
def test_bad_model_folder_refused(red_folder, damage, fragment):
    with pytest.raises(ManifestError, match=fragment):
        LumenDetector(damage(red_folder))


def test_manifest_round_trip(red_folder):
    onnx_path, m = load_model_manifest(red_folder / "model.onnx")
    assert onnx_path == red_folder / "model.onnx"
    assert m["sha256"] == sha256_file(onnx_path)
    assert (m["T"], m["height"], m["width"], m["input_layout"]) == (3, 64, 64, "NTCHW")
    import onnx

    props = {p.key: json.loads(p.value) for p in onnx.load(str(onnx_path)).metadata_props}
    assert {k[len("lumenseg."):]: v for k, v in props.items()} == {
        k: v for k, v in m.items() if k != "sha256"}


def test_empty_frame_is_a_value_error(red_folder):
    """A 0x0 frame is the documented ValueError, not a cv2.error (issue 14.8)."""
    with pytest.raises(ValueError, match="empty 0x0"):
        LumenDetector(red_folder).update(np.zeros((0, 0, 3), np.uint8))


def test_flip_tta_averages_flipped_back_views(red_folder, disk_frame):
    """tta=hflip/hvflip: each view's probabilities are flipped back before the average, so a
    per-pixel model (flip-equivariant) gives exactly the plain answer on an off-centre disk,
    and a session whose output ignores its input is averaged into the flips' mean."""
    frame = disk_frame(64, 64, 20, 40, 9)
    plain = LumenDetector(red_folder, fov=None)
    for tta in ("hflip", "hvflip"):
        det = LumenDetector(red_folder, fov=None, tta=tta)
        assert det.runtime_label.endswith(f"tta={tta}")
        for _ in range(3):
            a, b = plain.update(frame), det.update(frame)
        assert b.found and np.allclose(b.raw_center, a.raw_center, atol=1e-3)
        assert np.array_equal(b.mask, a.mask)

    class Fixed:  # a left-to-right ramp, whatever the input
        def run(self, x):
            return np.broadcast_to(np.linspace(0, 1, 8, dtype=np.float32), (1, 1, 4, 8)).copy()

    det = LumenDetector(red_folder, fov=None, tta="hflip")
    det.session = Fixed()
    got = det.predict(np.zeros((1, 3, 3, 4, 8), np.float32))
    assert np.allclose(got, 0.5)  # ramp + its mirror image
    det = LumenDetector(red_folder, fov=None, tta="none")
    det.session = Fixed()
    assert not np.allclose(det.predict(np.zeros((1, 3, 3, 4, 8), np.float32)), 0.5)
    with pytest.raises(ValueError, match="tta='d8'"):
        LumenDetector(red_folder, tta="d8")

    assert make_detector("onnx", str(red_folder), tta="hvflip").tta == "hvflip"
