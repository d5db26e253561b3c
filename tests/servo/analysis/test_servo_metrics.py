"""Metrics against analytic cases and the reference values of docs/servo.md."""

import numpy as np
import pytest

from servo.analysis.metrics import (
    distances_to_polyline,
    ldlj,
    number_of_peaks,
    path_length,
    sparc,
    step_response,
    tracking_errors,
)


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
    assert number_of_peaks(v, path_length=20.0) == pytest.approx(5 / 20)
    assert number_of_peaks(_bell(), 10.0) == pytest.approx(0.1)
    with pytest.raises(ValueError, match="path_length"):
        number_of_peaks(v, 0.0)


def test_centring_trial_that_never_saw_the_lumen_is_a_metrics_error_not_a_crash():
    import numpy as np

    from servo.analysis.trial_metrics import centering_metrics

    tel = {"state": ["CALIBRATE", "LOST", "LOST"], "t": [0.0, 0.1, 0.2],
           "rho": [np.nan, np.nan, np.nan], "rx": [np.nan] * 3, "ry": [np.nan] * 3}
    with pytest.raises(ValueError, match="no row with a detected centre"):
        centering_metrics(tel)  # run_trial records it as metrics_error and keeps the row
