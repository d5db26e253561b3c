import json
import math

import numpy as np
import pytest

from deploy import Detection, LumenDetector
from deploy.manifest import ManifestError, load_model_manifest, sha256_file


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


def test_missing_manifest_refused(tmp_path, red_folder):
    (red_folder / "manifest.json").unlink()
    with pytest.raises(ManifestError, match="no manifest.json"):
        LumenDetector(red_folder)
    with pytest.raises(ManifestError, match="no ONNX model"):
        LumenDetector(tmp_path / "nowhere")


def test_corrupted_onnx_refused(red_folder):
    p = red_folder / "model.onnx"
    data = bytearray(p.read_bytes())
    data[len(data) // 2] ^= 0xFF
    p.write_bytes(bytes(data))
    with pytest.raises(ManifestError, match="sha256"):
        LumenDetector(red_folder)


def _edit_manifest(folder, **changes):
    mp = folder / "manifest.json"
    m = json.loads(mp.read_text())
    m.update(changes)
    mp.write_text(json.dumps(m))


def test_manifest_shape_mismatch_refused(red_folder):
    _edit_manifest(red_folder, height=128)
    with pytest.raises(ManifestError, match="input shape"):
        LumenDetector(red_folder)


def test_manifest_bad_values_refused(red_folder):
    _edit_manifest(red_folder, threshold=1.5)
    with pytest.raises(ManifestError, match="threshold"):
        LumenDetector(red_folder)
    _edit_manifest(red_folder, threshold=0.5, color_order="BGR")
    with pytest.raises(ManifestError, match="color_order"):
        LumenDetector(red_folder)
    _edit_manifest(red_folder, color_order="RGB", model_kind="unet3")
    with pytest.raises(ManifestError, match="model_kind"):
        LumenDetector(red_folder)


def test_manifest_metadata_disagreement_refused(red_folder):
    _edit_manifest(red_folder, commit="deadbeef")
    with pytest.raises(ManifestError, match="metadata 'commit'"):
        LumenDetector(red_folder)


def test_manifest_round_trip(red_folder):
    onnx_path, m = load_model_manifest(red_folder / "model.onnx")
    assert onnx_path == red_folder / "model.onnx"
    assert m["sha256"] == sha256_file(onnx_path)
    assert (m["T"], m["height"], m["width"], m["input_layout"]) == (3, 64, 64, "NTCHW")
    import onnx

    props = {p.key: json.loads(p.value) for p in onnx.load(str(onnx_path)).metadata_props}
    assert {k[len("lumenseg."):]: v for k, v in props.items()} == {
        k: v for k, v in m.items() if k != "sha256"}


def test_unloadable_onnx_with_matching_hash_refused(red_folder):
    p = red_folder / "model.onnx"
    p.write_bytes(p.read_bytes()[:50])
    _edit_manifest(red_folder, sha256=sha256_file(p))
    with pytest.raises(ManifestError, match="cannot load"):
        LumenDetector(red_folder)



def test_empty_frame_is_a_value_error(red_folder):
    """A 0x0 frame is the documented ValueError, not a cv2.error (issue 14.8)."""
    with pytest.raises(ValueError, match="empty 0x0"):
        LumenDetector(red_folder).update(np.zeros((0, 0, 3), np.uint8))
