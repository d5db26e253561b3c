"""The detector's "no lumen" decision (deploy/decision.py) and its use in LumenDetector, the oracle,
the servo loop's check and python -m deploy."""

import cv2
import numpy as np
import pytest

from deploy import LumenDetector
from deploy.__main__ import main
from deploy.decision import DecisionRule, accepted, decide, is_uniform
from deploy.manifest import ManifestError
from servo.loop.detection import OracleDetector, make_detector


def _disk(h=48, w=64, r=8):
    m = np.zeros((h, w), np.uint8)
    cv2.circle(m, (w // 2, h // 2), r, 1, -1)
    return m


# ---- the rule itself (hand-computed cases) ------------------------------------------------------
def test_rule_table():
    m = _disk()
    a = m.mean()
    sure = np.where(m > 0, 0.95, 0.02).astype(np.float32)
    cases = [  # (mask, prob, found, reason)
        (np.zeros_like(m), None, False, "empty"),
        (np.ones_like(m), None, False, "too_large"),
        (m, None, True, "ok"),
        (m, sure, True, "ok"),
        (m, np.where(m > 0, 0.55, 0.4).astype(np.float32), False, "low_confidence"),  # inside
        (m, np.where(m > 0, 0.8, 0.6).astype(np.float32), False, "low_confidence"),  # margin
        (m, np.full(m.shape, np.nan, np.float32), False, "non_finite"),
    ]
    for mask, prob, found, reason in cases:
        d = decide(mask, prob)
        assert (d.found, d.reason) == (found, reason), (reason, d)
    d = decide(m, sure)
    assert d.area == pytest.approx(a) and d.confidence == pytest.approx(0.95)
    assert d.margin == pytest.approx(0.93, abs=1e-6)


def test_rule_area_boundary_and_config():
    m = np.zeros((10, 10), np.uint8)
    m[:5] = 1  # exactly half
    assert decide(m, rule=DecisionRule(max_area=0.5)).found
    assert decide(m, rule=DecisionRule(max_area=0.49)).reason == "too_large"
    assert DecisionRule.from_dict({"max_area": 0.3}).max_area == 0.3
    with pytest.raises(ValueError, match="max_area"):
        DecisionRule(max_area=0.0)


def test_accepted_repeats_the_area_rule_for_any_detection():
    class D:
        def __init__(self, found, center, area):
            self.found, self.center, self.area = found, center, area

    assert accepted(D(True, (1.0, 2.0), 0.1), 0.5)
    assert not accepted(D(True, (1.0, 2.0), 0.9), 0.5)
    assert not accepted(D(True, None, 0.1), 0.5)
    assert not accepted(D(False, (1.0, 2.0), 0.1), 0.5)
    assert not accepted(None, 0.5)


# ---- the detector --------------------------------------------------------------------------------
def test_detector_no_lumen_frames(red_folder, disk_frame):
    det = LumenDetector(red_folder)
    d = det.update(disk_frame(320, 240, 160, 120, 40))
    assert d.found and d.reason == "ok"
    rng = np.random.default_rng(0)
    noise = rng.integers(-12, 13, (240, 320, 3))  # texture: not a uniform frame (rule 0)
    dark = np.clip(40 + noise, 0, 255).astype(np.uint8)
    d = det.update(dark)
    assert (d.found, d.reason, d.center, d.raw_center) == (False, "empty", None, None)
    red = np.clip(noise + (0, 0, 240), 0, 255).astype(np.uint8)
    d = det.update(red)  # the whole frame "lumen": a wall close up, never a zero-error detection
    assert (d.found, d.reason) == (False, "too_large") and d.raw_center is None
    assert d.area > 0.99 and d.mask.sum() > 0  # the rejected mask is kept for drawing
    flat = np.zeros((240, 320, 3), np.uint8)
    flat[..., 2] = 255
    d = det.update(flat)  # uniform: rule 0, before the network
    assert (d.found, d.reason, d.area) == (False, "uniform", 0.0) and d.mask.shape == (240, 320)
    faint = np.clip(128 + rng.normal(0, 1.5, (240, 320, 3)), 0, 255).astype(np.uint8)
    assert det.update(faint).reason == "uniform"  # sensor noise alone is no contrast
    assert det.update(disk_frame(320, 240, 160, 120, 40)).found  # and it recovers at once


def test_uniform_wall_frames_never_report_a_lumen(red_folder):
    det = LumenDetector(red_folder)
    for b in (0, 90, 200):
        for g in (0, 128, 255):
            for r in (0, 60, 120, 127, 128, 129, 140, 200, 255):
                det.reset()
                for _ in range(3):  # fill the MF window with the same frame
                    d = det.update(np.full((120, 160, 3), (b, g, r), np.uint8))
                assert not d.found, ((b, g, r), d.reason, d.area)
                assert d.reason == "uniform"


def test_min_contrast_is_checked_and_can_be_lowered(red_folder):
    with pytest.raises(ValueError, match="min_contrast"):
        DecisionRule(min_contrast=-1)
    assert is_uniform([3.9, 1.0, 0.0]) and not is_uniform([4.0, 0.0, 0.0])
    det = LumenDetector(red_folder, decision={"min_contrast": 0.0})  # rule 0 off
    red = np.zeros((120, 160, 3), np.uint8)
    red[..., 2] = 255
    assert det.update(red).reason == "too_large"  # the network's own answer, rejected by area


def test_synthetic_wall_texture_frames_are_no_lumen(red_folder):
    rng = np.random.default_rng(0)
    det = LumenDetector(red_folder)
    misses = 0
    for _ in range(20):  # noisy pinkish wall texture, no red lumen anywhere
        f = np.clip(rng.normal((90, 90, 110), 20, (96, 128, 3)), 0, 255).astype(np.uint8)
        misses += not det.update(f).found
    assert misses == 20


def test_detector_low_confidence(tmp_path, make_red, disk_frame):
    make_red(tmp_path / "soft", k=1.0)  # prob 0.62 on red, 0.41 elsewhere: unsure everywhere
    det = LumenDetector(tmp_path / "soft")
    d = det.update(disk_frame(128, 96, 64, 48, 20))
    assert (d.found, d.reason) == (False, "low_confidence")
    lax = LumenDetector(tmp_path / "soft", decision={"min_confidence": 0.6, "min_margin": 0.1})
    assert lax.update(disk_frame(128, 96, 64, 48, 20)).found


def test_oracle_uses_the_same_rule():
    mask = {"m": np.ones((48, 64), np.uint8)}
    o = OracleDetector(lambda: mask["m"], max_area=0.5)
    d = o.update(None)
    assert (d.found, d.reason) == (False, "too_large")
    mask["m"] = _disk()
    assert o.update(None).found
    mask["m"] = np.zeros((48, 64), np.uint8)
    assert o.update(None).reason == "empty"


def test_model_reference_has_a_clear_error_when_missing(monkeypatch, tmp_path):
    import deploy.reference as ref

    monkeypatch.setattr(ref, "REFERENCE_DIR", tmp_path / "models" / "reference")
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ManifestError, match="model_path=reference.*no model.onnx"):
        LumenDetector("reference")
    assert ref.resolve_model_path("some/folder").as_posix() == "some/folder"


def test_model_reference_resolves(monkeypatch, tmp_path, make_red, disk_frame):
    import deploy.reference as ref

    make_red(tmp_path / "models" / "reference")
    monkeypatch.setattr(ref, "REFERENCE_DIR", tmp_path / "models" / "reference")
    monkeypatch.chdir(tmp_path / "models")  # no ./reference here
    assert LumenDetector("reference").update(disk_frame(64, 64, 30, 30, 10)).found


def test_cli_reports_reasons(red_folder, disk_frame, tmp_path, capsys):
    video = tmp_path / "clip.mp4"
    w = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"mp4v"), 10, (160, 120))
    red = np.zeros((120, 160, 3), np.uint8)
    red[..., 2] = 255
    red[::2, ::2, 2] = 180  # a red texture: the network's "all lumen" (too large)
    flat = np.zeros((120, 160, 3), np.uint8)
    for k in range(8):
        w.write(disk_frame(160, 120, 80, 60, 20) if k < 4 else red if k < 6 else flat)
    w.release()
    assert main([str(red_folder), str(video), "--out", str(tmp_path / "a.mp4")]) == 0
    out = capsys.readouterr().out
    assert "lumen found in 50%" in out and "too_large 2" in out and "uniform 2" in out


def test_servo_model_reference_missing_is_a_clear_error(monkeypatch, tmp_path):
    import deploy.reference as ref

    monkeypatch.setattr(ref, "REFERENCE_DIR", tmp_path / "models" / "reference")
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ValueError, match="model_path=reference.*pass model_path=PATH"):
        make_detector("onnx", "reference")
