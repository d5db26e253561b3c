"""One tracker record and one metric pipeline for sim, HIL and hardware (issue 27)."""

import numpy as np
import pytest

from deploy.plumbing.config import plain_config
from servo.analysis.rig_metrics import rig_trial_metrics
from servo.analysis.tracked_metrics import lowpass, tracked_navigation_metrics
from servo.analysis.trial_metrics import NAVIGATION_KEYS, trial_metrics
from servo.rigs.simulated import build_sim_rig
from servo.rigs.tracker_record import (
    TRACKER_COLUMNS,
    TRUTH_COLUMNS,
    is_sim_record,
    read_record,
    record_path,
    registered_rows,
    write_record,
)

SPEED_KEYS = ("ct", "mae", "maxae", "ldlj", "ldlj_paper", "sparc", "np_count", "np_per_m",
              "path_mm", "fs_hz", "lowpass_hz", "tracker_samples")


def _trial(seed=0, noise=0.28, fs=40.0, T=30.0):
    """A noisy tip path along a bent centreline (mm) at fs Hz, and the telemetry's last rows."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, T, 1.0 / fs)
    z = 130.0 * (t / T) ** 2 * (3 - 2 * t / T)                     # a smooth insertion
    truth = np.stack([3.0 * np.sin(z / 40.0), 0.5 * np.cos(z / 25.0), z], axis=1)
    meas = truth + noise * rng.standard_normal(truth.shape)
    zc = np.linspace(0, 130, 400)
    cl = np.stack([3.0 * np.sin(zc / 40.0), 0 * zc, zc], axis=1)
    tel = {"t": [0.0, T - 1.0 / fs], "state": ["RUN", "DONE"],
           "event": ["", "end: goal reached"], "tip_x": [0.0, 0.0], "tip_y": [0.0, 0.0],
           "tip_z": [0.0, 130.0], "e_mm": [0.0, 0.0], "contact": [0.0, 0.0]}
    return t, truth, meas, cl, tel


def test_sim_and_hil_give_the_same_metrics_from_the_same_record(tmp_path):
    """The sim's record (tracker frame = world frame, with its ground truth) and the HIL's
    (a hidden tracker frame, registered back) of the same measured tip: the same navigation
    metrics through trial_metrics (sim, task=report) and rig_trial_metrics (HIL, hardware)."""
    t, truth, meas, cl, tel = _trial()
    n = len(t)
    sim_rows = [(t[i], *meas[i], *meas[i], *truth[i], 0.0, 0.0, 0.0, False, -2.5)
                for i in range(n)]
    sim_f = write_record(record_path(tmp_path / "sim" / "x.csv"), sim_rows, truth=True) \
        if (tmp_path / "sim").mkdir() is None else None
    a = np.radians(30.0)
    R = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1.0]])
    off = np.array([120.0, -40.0, 7.0])
    trk = (meas - off) @ R                                # the tracker frame: m = R p + off
    entry = {"R": R.tolist(), "t": off.tolist()}
    hil_f = tmp_path / "hil.tracker.csv"
    write_record(hil_f, registered_rows([(10.0 + t[i], *trk[i]) for i in range(n)], 10.0, entry))
    assert is_sim_record(sim_f) and not is_sim_record(hil_f)
    sim_rec, hil_rec = read_record(sim_f), read_record(hil_f)
    np.testing.assert_allclose(np.stack([hil_rec[k] for k in "xyz"], 1), meas, atol=1e-9)
    sim = trial_metrics("navigation", tel, sim_rec, centerline=cl, radius_mm=7.5,
                        robot_radius_mm=5.0, lowpass_hz=2.0)
    hil = rig_trial_metrics("navigation", tel, hil_rec, cl, 2.0)
    assert sim["tip_source"] == "track" and sim["success"] and hil["success"]
    for k in SPEED_KEYS:
        assert sim[k] == pytest.approx(hil[k], abs=1e-6), k
    assert sim["lowpass_hz"] == 2.0 and sim["tracker_samples"] == n
    assert set(NAVIGATION_KEYS) - {"contacts", "contact_time_s", "max_indent_mm",
                                   "max_force_n"} <= set(sim)


def test_the_filter_is_what_makes_noisy_records_comparable():
    """Raw, the 0.28 mm EM noise dominates the speed profile (NP in the hundreds, LDLJ far
    below the clean path's); low-passed at 2 Hz, nearer the clean path (MAE within 0.1 mm; the
    jerk of the noise left below 2 Hz still dominates LDLJ: docs/servo.md)."""
    t, truth, meas, cl, _ = _trial()
    rec = lambda p: {"t": t, "x": p[:, 0], "y": p[:, 1], "z": p[:, 2]}  # noqa: E731
    clean = tracked_navigation_metrics(rec(truth), t[-1], cl, None)
    raw = tracked_navigation_metrics(rec(meas), t[-1], cl, None)
    filt = tracked_navigation_metrics(rec(meas), t[-1], cl, 2.0)
    assert raw["np_count"] > 50 and clean["np_count"] <= 2
    assert abs(filt["ldlj"] - clean["ldlj"]) < abs(raw["ldlj"] - clean["ldlj"])
    assert abs(filt["sparc"] - clean["sparc"]) < abs(raw["sparc"] - clean["sparc"])
    assert filt["np_count"] < raw["np_count"] / 3
    assert filt["mae"] == pytest.approx(clean["mae"], abs=0.1)


def test_sim_rig_records_em_noise_and_a_clean_run_has_none(tmp_path):
    from tests.conftest import compose

    for noise in (0.28, 0.0):
        cfg = compose("servo", "rig.camera.width=40", "rig.camera.height=30",
                      f"rig.tracker_noise_mm={noise}")

        rig = build_sim_rig(plain_config(cfg.rig), "A", seed=3)
        rig.command([0.0, 0.0, 2.0])
        rig.clock.sleep_until(rig.clock.t + 5.0)
        f = rig.write_track(tmp_path / f"n{noise}.tracker.csv") or tmp_path / f"n{noise}.tracker.csv"
        r = read_record(f)
        assert tuple(r) == TRACKER_COLUMNS + TRUTH_COLUMNS and r["t"][0] == 0.0
        err = np.stack([r[k] - r[f"tip_{k}"] for k in "xyz"], 1)
        if noise:
            assert np.std(err) == pytest.approx(0.28, rel=0.15)
            np.testing.assert_array_equal(r["x_trk"], r["x"])        # tracker frame = world
        else:
            assert not np.any(err)


def test_lowpass_at_or_above_nyquist_is_an_error():
    t = np.arange(100) / 40.0
    p = np.zeros((100, 3))
    for fc in (20.0, 25.0):
        with pytest.raises(ValueError, match="lowpass_hz"):
            lowpass(t, p, fc)
    assert lowpass(t, p, None) is p


def test_a_record_with_other_columns_is_refused(tmp_path):
    f = tmp_path / "x.tracker.csv"
    f.write_text("t,tip_x,tip_y,tip_z\n0,1,2,3\n")
    with pytest.raises(ValueError, match="not a tracker record"):
        read_record(f)
