"""Metrics against analytic cases and the reference values of docs/servo.md."""

import numpy as np
import pytest

from servo.analysis.metrics import (
    distances_to_polyline,
    ldlj,
    ldlj_paper,
    navigation_metrics,
    number_of_peaks,
    path_length,
    peak_count,
    sparc,
    step_response,
    tracking_errors,
)
from servo.analysis.tables import write_figures
from servo.analysis.trial_metrics import centering_metrics


def _bell():
    t = np.arange(-1, 1, 0.01)
    return np.exp(-5 * t**2)


def test_sparc_reference_value():
    assert sparc(_bell(), 100) == pytest.approx(-1.41403, abs=1e-5)


def test_ldlj_reference_value():
    assert ldlj(_bell(), 100) == pytest.approx(-5.81636, abs=1e-5)


def test_smoother_profile_scores_higher():
    t = np.arange(0, 2, 0.01)
    jerky = _bell() + 0.2 * np.sin(2 * np.pi * 4 * t) ** 2
    assert sparc(jerky, 100) < sparc(_bell(), 100)
    assert ldlj(jerky, 100) < ldlj(_bell(), 100)


@pytest.mark.parametrize("tau", [0.3, 1.0, 2.5])
def test_first_order_response(tau):
    t = np.linspace(0, 12 * tau, 40001)
    rho = 150.0 * np.exp(-t / tau)
    m = step_response(t, 0.6 * rho, -0.8 * rho, rho)
    assert m["rt"] == pytest.approx(tau * np.log(4), rel=1e-4)
    assert m["st"] == pytest.approx(tau * np.log(10), rel=1e-4)
    assert m["os_x"] == 0.0 and m["os_y"] == 0.0
    assert m["sse"] < 0.01


@pytest.mark.parametrize("zeta", [0.2, 0.5])
def test_underdamped_overshoot(zeta):
    wn = 3.0
    wd = wn * np.sqrt(1 - zeta**2)
    t = np.linspace(0, 15, 60001)
    y = 1 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta / np.sqrt(1 - zeta**2) * np.sin(wd * t))
    x = 200.0 * (1 - y)            # p_x decays towards the centre, overshooting it
    m = step_response(t, x, 0.5 * x, np.abs(x))
    expected = 100 * np.exp(-zeta * np.pi / np.sqrt(1 - zeta**2))
    assert m["os_x"] == pytest.approx(expected, rel=1e-3)
    assert m["os_y"] == pytest.approx(expected, rel=1e-3)


def test_not_settled_and_zero_start():
    t = np.linspace(0, 1, 11)
    m = step_response(t, np.zeros(11), np.linspace(100, 50, 11), np.linspace(100, 50, 11))
    assert np.isnan(m["st"]) and np.isnan(m["rt"]) and np.isnan(m["os_x"])
    assert m["sse"] == pytest.approx(50.0)


def test_straight_path_on_centerline_has_zero_error():
    line = np.stack([np.zeros(50), np.zeros(50), np.linspace(0, 130, 50)], axis=1)
    tip = np.stack([np.zeros(200), np.zeros(200), np.linspace(0, 130, 200)], axis=1)
    e = tracking_errors(tip, line)
    assert e["mae"] == pytest.approx(0.0, abs=1e-12) and e["maxae"] == pytest.approx(0.0, abs=1e-12)
    off = tip + np.array([1.5, 0.0, 0.0])
    e = tracking_errors(off, line)
    assert e["mae"] == pytest.approx(1.5) and e["maxae"] == pytest.approx(1.5)
    assert path_length(tip) == pytest.approx(130.0)


def test_distance_to_polyline_corner():
    line = np.array([[0, 0, 0], [0, 0, 10], [10, 0, 10.0]])
    d = distances_to_polyline([[5, 0, 5], [0, 3, 12]], line)
    assert d == pytest.approx([5.0, np.sqrt(9 + 4)])


def test_number_of_peaks():
    t = np.linspace(0, 10, 1001)
    v = 1.0 + 0.5 * np.sin(2 * np.pi * 0.5 * t)   # 5 maxima
    assert number_of_peaks(v, path_length_mm=20.0) == pytest.approx(5 / 0.020)   # per metre
    assert number_of_peaks(_bell(), 10.0) == pytest.approx(100.0)
    with pytest.raises(ValueError, match="path_length"):
        number_of_peaks(v, 0.0)


def _minimum_jerk(T=2.0, D=100.0, fs=1000.0):
    t = np.arange(0.0, T + 1e-12, 1.0 / fs)
    tau = t / T
    return D / T * (30 * tau**2 - 60 * tau**3 + 30 * tau**4)


def test_ldlj_of_a_minimum_jerk_profile_is_analytic():
    """Minimum jerk x = D (10 tau^3 - 15 tau^4 + 6 tau^5): v_p = 1.875 D / T and
    int (d2v/dt2)^2 dt = 720 D^2 / T^5, so T^3 / v_p^2 * int = 720 / 1.875^2 = 204.8 for every
    T and D; the paper's printed form (T to the first power) is that + 2 ln T."""
    for T, D in ((2.0, 100.0), (5.0, 30.0)):
        v = _minimum_jerk(T, D)
        assert ldlj(v, 1000.0) == pytest.approx(-np.log(204.8), abs=0.01)
        assert ldlj_paper(v, 1000.0) == pytest.approx(-np.log(204.8) + 2 * np.log(T), abs=0.01)
        assert ldlj_paper(v, 1000.0) - ldlj(v, 1000.0) == pytest.approx(
            2 * np.log(v.size / 1000.0), abs=1e-9)
        assert peak_count(v) == 1


def _trapezoid_from_positions(fs=40.0, flat=400):
    """A ramp up, a flat run at 2 mm/s and a ramp down, as speeds recomputed from positions on
    a slanted line (so the flat part carries float wiggles with exactly tied maxima)."""
    speed = np.concatenate([np.linspace(0, 2, 20), np.full(flat, 2.0), np.linspace(2, 0, 20)])
    pos = np.cumsum(speed) / fs
    p = pos[:, None] * np.array([1.0, 1.0, 1.0]) / np.sqrt(3) * 3.7 + np.array([1.1, 2.2, -3.3])
    return np.linalg.norm(np.diff(p, axis=0), axis=1) * fs, p


def test_flat_profile_has_one_peak_despite_tied_float_maxima():
    from scipy.signal import find_peaks

    lo = np.nextafter(2.0, 0.0)                   # 2 - 1 ulp: the float wiggle of a flat run
    flat = np.where(np.arange(400) % 2 == 0, 2.0, lo)
    v = np.concatenate([np.linspace(0, 2, 20)[:-1], flat, np.linspace(2, 0, 20)[1:]])
    assert len(find_peaks(v, prominence=0.05 * v.max())[0]) == 200  # scipy counts every tie
    assert peak_count(v) == 1
    assert peak_count(_trapezoid_from_positions()[0]) == 1
    assert peak_count(np.round(v, 6)) == 1                           # a real plateau: one peak
    w = np.concatenate([[0.0], np.full(50, 2.0), [0.0], np.full(50, 2.0), [0.0]])
    assert peak_count(w) == 2                                        # two separate plateaus


def test_peak_count_prominence_is_relative_to_the_peak_speed():
    t = np.arange(0, 10.001, 0.01)
    v = 10.0 - 0.3 * np.cos(2 * np.pi * t)        # 10 wiggles of prominence 0.6 = 0.058 x 10.3
    assert peak_count(v) == 10
    assert peak_count(v, prominence=0.06) == 0


def test_navigation_metrics_give_both_readings():
    v, p = _trapezoid_from_positions()
    t = np.arange(len(p)) / 40.0
    m = navigation_metrics(t, p, p)
    T = (len(p) - 1) / 40.0
    assert m["ldlj_paper"] - m["ldlj"] == pytest.approx(2 * np.log(T), abs=1e-9)
    assert m["np_count"] == 1
    assert m["np_per_m"] == pytest.approx(1 / (m["path_mm"] / 1000.0))
    assert "np" not in m                          # per mm: gone (impossible with the paper's numbers)


def test_centring_trial_that_never_saw_the_lumen_is_a_metrics_error_not_a_crash():
    import numpy as np

    tel = {"state": ["CALIBRATE", "LOST", "LOST"], "t": [0.0, 0.1, 0.2],
           "rho": [np.nan, np.nan, np.nan], "rx": [np.nan] * 3, "ry": [np.nan] * 3}
    with pytest.raises(ValueError, match="no row with a detected centre"):
        centering_metrics(tel)  # run_trial records it as metrics_error and keeps the row


def test_response_figure_skips_a_trial_that_never_steered(tmp_path):
    """A centring table whose first trial lost the lumen at once (no steered sample) still gets
    its response.png from the next trial; none at all gives no figure (it used to raise)."""
    tel = tmp_path / "telemetry"
    tel.mkdir()
    head = "t,state,rx,ry,rho\n"
    (tel / "a.csv").write_text(head + "0,CENTER,,,\n0.1,ABORT,,,\n")
    (tel / "b.csv").write_text(head + "".join(f"{0.1 * k},CENTER,{50 - 5 * k},0,{50 - 5 * k}\n"
                                              for k in range(10)))
    rows = [{"trial": "a", "telemetry": "a.csv"}, {"trial": "b", "telemetry": "b.csv", "rt": 0.4, "st": 0.6}]
    assert write_figures({"task": "centering", "trials": rows}, tmp_path, {}) == [tmp_path / "response.png"]
    assert (tmp_path / "response.png").stat().st_size > 0
    assert write_figures({"task": "centering", "trials": rows[:1]}, tmp_path, {}) == []
