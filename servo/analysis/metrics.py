"""Metrics of the paper's centring and navigation tasks (definitions: docs/servo.md, "The paper's experiments").

Centring: normalised responses x_n = (x(t0) - x(t)) / x(t0) of p_x, p_y, rho (px relative to the
image centre) give SSE, RT, ST, OS_x, OS_y. Navigation: e_z (tip to centreline, mm) gives MAE and
MaxAE; the tip speed profile (mm/s) gives SPARC, LDLJ and NP.

Every reading of the paper's smoothness definitions is computed side by side (docs/servo.md,
"Smoothness: the readings"):
- ``ldlj``: the log dimensionless jerk of the literature (Balasubramanian's reference code),
  -ln(T^3 / v_p^2 * int (d2v/dt2)^2 dt), dimensionless;
- ``ldlj_paper``: the paper's printed equation, -ln(T / v_p^2 * int (d2v/dt2)^2 dt), with the
  duration T to the first power (units s^-2 inside the log) = ``ldlj`` + 2 ln T;
- NP: speed peaks whose prominence is at least 0.05 x the peak speed (the 0.05 is the paper's;
  reading it as relative to the peak speed is OUR assumption: the paper says "a prominence of
  0.05 respect to its neighbors"), as the raw count (``peak_count``) and per metre of tip path
  (``number_of_peaks``: the paper says "divided by the traveled path length"; per mm cannot give
  its 105-169 on a 130 mm path). The count is tie-safe (``peak_prominences_tie_safe``).
"""

from __future__ import annotations

import numpy as np


def _as_1d(x, name: str) -> np.ndarray:
    a = np.asarray(x, dtype=float).reshape(-1)
    if a.size < 2:
        raise ValueError(f"{name}: need at least 2 samples, got {a.size}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: contains non-finite values")
    return a


def sparc_cutoff(fs: float, fc: float = 10.0) -> float:
    """The cut-off SPARC really uses (Hz): fc clipped to the Nyquist frequency fs / 2. Above it
    the FFT bins are the mirror image of the band below (the reference code does not guard this:
    at 10 Hz sampling a 10 Hz cut-off integrates the folded half of the spectrum)."""
    if not fs > 0:
        raise ValueError(f"sparc: fs must be > 0 Hz, got {fs}")
    return float(min(fc, fs / 2.0))


def sparc(speed, fs: float, padlevel: int = 4, fc: float = 10.0, amp_th: float = 0.05) -> float:
    """Spectral arc length (Balasubramanian 2012) of a speed profile sampled at fs Hz (<= 0).

    The band is [0, min(fc, fs/2)]: never past Nyquist (``sparc_cutoff``)."""
    v = _as_1d(speed, "sparc speed")
    if not np.any(v != 0):
        raise ValueError("sparc: the speed profile is identically zero")
    fc = sparc_cutoff(fs, fc)
    nfft = int(2 ** (np.ceil(np.log2(v.size)) + padlevel))
    f = np.arange(nfft) * (fs / nfft)
    mag = np.abs(np.fft.fft(v, nfft))
    mag = mag / mag.max()
    keep = f <= fc
    f_sel, m_sel = f[keep], mag[keep]
    idx = np.nonzero(m_sel >= amp_th)[0]
    f_sel, m_sel = f_sel[idx[0]: idx[-1] + 1], m_sel[idx[0]: idx[-1] + 1]
    band = f_sel[-1] - f_sel[0]
    if band <= 0:
        return 0.0
    return float(-np.sum(np.sqrt((np.diff(f_sel) / band) ** 2 + np.diff(m_sel) ** 2)))


def _jerk_integral(speed, fs: float, name: str) -> tuple[float, float, float]:
    """(T s, v_peak mm/s, int (d2v/dt2)^2 dt) of a speed profile sampled at fs Hz (the
    reference code's discretisation: T = N / fs, second differences, rectangle rule)."""
    v = _as_1d(speed, f"{name} speed")
    if v.size < 3:
        raise ValueError(f"{name}: need at least 3 samples")
    if not fs > 0:
        raise ValueError(f"{name}: fs must be > 0 Hz, got {fs}")
    dt = 1.0 / fs
    vpeak = float(np.max(np.abs(v)))
    if vpeak == 0:
        raise ValueError(f"{name}: the speed profile is identically zero")
    jerk = np.diff(v, 2) / dt**2
    return v.size * dt, vpeak, float(np.sum(jerk**2) * dt)


def ldlj(speed, fs: float) -> float:
    """Log dimensionless jerk (the literature's, dimensionless) of a speed profile sampled at
    fs Hz: -ln(T^3 / v_peak^2 * int (d2v/dt2)^2 dt)."""
    T, vp, j = _jerk_integral(speed, fs, "ldlj")
    return float(-np.log(T**3 / vp**2 * j))


def ldlj_paper(speed, fs: float) -> float:
    """The paper's printed LDJ (its equation, read literally): -ln(T / v_peak^2 * int
    (d2v/dt2)^2 dt), T the trial duration (s) to the first power; equals ldlj + 2 ln T."""
    T, vp, j = _jerk_integral(speed, fs, "ldlj_paper")
    return float(-np.log(T / vp**2 * j))


def peak_prominences_tie_safe(v) -> tuple[np.ndarray, np.ndarray]:
    """(indices, prominences) of the local maxima of ``v``, ties broken by order: of samples of
    equal value the earlier one counts as higher (a strict order, so the topographic prominence
    is well defined). scipy's find_peaks gives each of several exactly tied maxima (a flat
    profile's float wiggles: 2.0, 2.0 - 1 ulp, 2.0, ...) the full prominence; here only the first.
    A plateau is one peak (at its middle, as find_peaks places it)."""
    from scipy.signal import find_peaks

    v = np.asarray(v, dtype=float)
    idx, props = find_peaks(v, plateau_size=1)
    left_e, right_e = props["left_edges"], props["right_edges"]
    prom = np.empty(idx.size)
    for n, (i, le, re) in enumerate(zip(idx, left_e, right_e, strict=True)):
        h = v[i]
        left = v[:le][::-1]                   # leftwards from the plateau's left edge
        hi_l = np.nonzero(left >= h)[0]       # an earlier sample of equal value is higher
        base_l = float(np.min(left[: hi_l[0]])) if hi_l.size else (
            float(np.min(left)) if left.size else h)
        right = v[re + 1:]
        hi_r = np.nonzero(right > h)[0]
        base_r = float(np.min(right[: hi_r[0]])) if hi_r.size else (
            float(np.min(right)) if right.size else h)
        if hi_l.size and hi_l[0] == 0 or hi_r.size and hi_r[0] == 0:
            prom[n] = 0.0
        else:
            prom[n] = h - max(base_l, base_r)
    return idx, prom


#: The relative prominence of an NP peak: the paper's 0.05, read as a fraction of the trial's
#: peak speed (our assumption; the paper says "a prominence of 0.05 respect to its neighbors").
NP_PROMINENCE = 0.05


def peak_count(speed, prominence: float = NP_PROMINENCE) -> int:
    """The paper's NP as a raw count: speed peaks with prominence >= ``prominence`` x peak speed
    (tie-safe: ``peak_prominences_tie_safe``)."""
    v = _as_1d(speed, "number_of_peaks speed")
    _, prom = peak_prominences_tie_safe(v)
    thr = prominence * float(np.max(np.abs(v)))
    return int(np.sum(prom >= thr)) if thr > 0 else 0


def number_of_peaks(speed, path_length_mm: float, prominence: float = NP_PROMINENCE) -> float:
    """NP per metre of path travelled: ``peak_count`` / (path_length_mm / 1000)."""
    if not path_length_mm > 0:
        raise ValueError(f"number_of_peaks: path_length_mm must be > 0 mm, got {path_length_mm}")
    return float(peak_count(speed, prominence) / (path_length_mm / 1000.0))


def _first_crossing(t: np.ndarray, y: np.ndarray, level: float) -> float:
    """First time y reaches ``level`` (linear interpolation); nan if never."""
    idx = np.nonzero(y >= level)[0]
    if idx.size == 0:
        return float("nan")
    i = int(idx[0])
    if i == 0:
        return float(t[0])
    y0, y1 = y[i - 1], y[i]
    return float(t[i - 1] + (level - y0) / (y1 - y0) * (t[i] - t[i - 1]))


def _settling_time(t: np.ndarray, y: np.ndarray, band: float = 0.1) -> float:
    """Time from t0 after which |y - 1| <= band for good (interpolated); nan if never settles or
    the response is undefined (non-finite)."""
    if not np.all(np.isfinite(y)):
        return float("nan")
    out = np.abs(y - 1.0) > band
    if not out.any():
        return 0.0
    last = int(np.nonzero(out)[0][-1])
    if last == y.size - 1:
        return float("nan")
    y0, y1 = y[last], y[last + 1]
    level = 1.0 + band if y0 > 1.0 + band else 1.0 - band
    frac = (level - y0) / (y1 - y0) if y1 != y0 else 1.0
    return float(t[last] + frac * (t[last + 1] - t[last]) - t[0])


def normalised_response(x) -> np.ndarray:
    """x_n(t) = (x(t0) - x(t)) / x(t0); nan everywhere when x(t0) is ~0."""
    x = np.asarray(x, dtype=float)
    if abs(x[0]) < 1e-9:
        return np.full_like(x, np.nan)
    return (x[0] - x) / x[0]


#: A coordinate whose start offset is below this fraction of rho(t0) has no meaningful
#: normalised response (x_n divides by x(t0)): its overshoot is undefined (NaN), not 490 %.
MIN_AXIS_FRACTION = 0.1


def _overshoot(xn: np.ndarray) -> float:
    if not np.all(np.isfinite(xn)):
        return float("nan")
    m = float(np.max(xn))
    return (m - 1.0) * 100.0 if m > 1.0 else 0.0


def step_response(t, px, py, rho) -> dict:
    """Centring metrics from raw p_x, p_y, rho (px relative to the image centre) over time t (s).

    Returns sse (%), rt (s), st (s), os_x (%), os_y (%). RT: between rho_n first reaching 0.2 and
    0.8; ST: from t0 until rho_n stays within 1 +/- 0.1; SSE = |1 - rho_n| at the last sample.
    OS_x, OS_y as the paper normalises them: (max x_n - 1) in % of the coordinate's own start
    offset x(t0). Undefined values are NaN (never 0): everything when rho(t0) ~ 0 (degenerate),
    RT/ST when rho_n never crosses, OS of a coordinate that starts within MIN_AXIS_FRACTION of
    rho(t0) of the centre. Also os_x_rho, os_y_rho (ours): the overshoot past the centre in % of
    rho(t0), defined for every start.
    """
    t = _as_1d(t, "step_response t")
    arrays = [np.asarray(a, dtype=float).reshape(-1) for a in (px, py, rho)]
    for name, a in zip(("px", "py", "rho"), arrays, strict=True):
        if a.size != t.size:
            raise ValueError(f"step_response: {name} has {a.size} samples, t has {t.size}")
    px_n, py_n, rho_n = (normalised_response(a) for a in arrays)
    rho0 = abs(float(arrays[2][0]))
    out = {
        "sse": float(abs(1.0 - rho_n[-1]) * 100.0),
        "rt": _first_crossing(t, rho_n, 0.8) - _first_crossing(t, rho_n, 0.2),
        "st": _settling_time(t, rho_n),
        "os_x": _overshoot(px_n),
        "os_y": _overshoot(py_n),
    }
    for k, a in (("x", arrays[0]), ("y", arrays[1])):
        if rho0 < 1e-9 or abs(float(a[0])) < MIN_AXIS_FRACTION * rho0:
            out[f"os_{k}"] = float("nan")
        past = -np.sign(a[0]) * a if abs(float(a[0])) > 0 else np.abs(a)
        out[f"os_{k}_rho"] = float(max(0.0, float(np.max(past))) / rho0 * 100.0) if rho0 > 1e-9 \
            else float("nan")
    return out


def distances_to_polyline(points, polyline) -> np.ndarray:
    """Distance (mm) from each point (N, 3) to the polyline (M, 3) through the centreline samples."""
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    c = np.asarray(polyline, dtype=float).reshape(-1, 3)
    if c.shape[0] < 2:
        raise ValueError("distances_to_polyline: the centreline needs at least 2 points")
    a, b = c[:-1], c[1:]
    ab = b - a
    L2 = np.maximum(np.sum(ab * ab, axis=1), 1e-300)
    out = np.empty(p.shape[0])
    for i, x in enumerate(p):
        s = np.clip(np.sum((x - a) * ab, axis=1) / L2, 0.0, 1.0)
        d = a + s[:, None] * ab - x
        out[i] = np.sqrt(np.min(np.sum(d * d, axis=1)))
    return out


def tracking_errors(tip_xyz, centerline_xyz) -> dict:
    """MAE and MaxAE (mm) of the tip's distance e_z to the ground-truth centreline."""
    e = distances_to_polyline(tip_xyz, centerline_xyz)
    if e.size == 0:
        raise ValueError("tracking_errors: no tip positions")
    return {"mae": float(np.mean(e)), "maxae": float(np.max(e))}


def path_length(xyz) -> float:
    """Length (mm) of a path through the points (N, 3)."""
    p = np.asarray(xyz, dtype=float).reshape(-1, 3)
    return float(np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1)))


def navigation_metrics(t, tip_xyz, centerline_xyz, states=None, contact=None) -> dict:
    """CT, MAE, MaxAE, LDLJ (both readings), SPARC, NP (both) and wall contacts of one trial.

    Uses the samples after calibration (``states`` != CALIBRATE). Speed = |d tip / dt| of the
    tip positions given (the tracker record, low-passed: servo.analysis.tracker_record) in mm/s
    at their rate (``fs_hz``); ``ldlj`` (dimensionless) and ``ldlj_paper`` (the paper's printed
    form); NP as the paper's raw count (``np_count``) and per metre of tip path (``np_per_m``);
    ``sparc_fc_hz`` the cut-off SPARC used (clipped to Nyquist). CT (s) runs from the end of
    calibration to the last sample.
    """
    t = np.asarray(t, dtype=float)
    p = np.asarray(tip_xyz, dtype=float).reshape(-1, 3)
    keep = np.all(np.isfinite(p), axis=1) & np.isfinite(t)
    if states is not None:
        keep &= np.asarray([s != "CALIBRATE" for s in states])
    t, p = t[keep], p[keep]
    if t.size < 4:
        raise ValueError(f"navigation_metrics: only {t.size} tracked samples after calibration")
    dt = float(np.median(np.diff(t)))
    speed = np.linalg.norm(np.diff(p, axis=0), axis=1) / dt
    out = {"ct": float(t[-1] - t[0]), **tracking_errors(p, centerline_xyz),
           "path_mm": path_length(p), "fs_hz": 1.0 / dt}
    moving = bool(np.any(speed > 0))
    out["ldlj"] = ldlj(speed, 1.0 / dt) if moving else float("nan")
    out["ldlj_paper"] = ldlj_paper(speed, 1.0 / dt) if moving else float("nan")
    out["sparc"] = sparc(speed, 1.0 / dt) if moving else float("nan")
    out["np_count"] = peak_count(speed) if moving else float("nan")
    out["np_per_m"] = (number_of_peaks(speed, out["path_mm"]) if moving and out["path_mm"] > 0
                       else float("nan"))
    out["sparc_fc_hz"] = sparc_cutoff(1.0 / dt)
    if contact is not None:
        c = np.asarray(contact, dtype=float)[keep] > 0.5
        out["contacts"] = int(np.sum(c[1:] & ~c[:-1]) + (1 if c[0] else 0))
        out["contact_time_s"] = float(np.sum(c) * dt)
    return out
