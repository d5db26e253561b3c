"""Moving the real (or HIL) robot between trials: joint moves on the rig's own clock, the
straighten-retract-bend return to a start, and the paper's detected centring start."""

from __future__ import annotations

import numpy as np

from servo.control.law import scaled_px
from servo.rigs.base import RigFault


def move_to(rig, q_target, tol=(0.004, 0.004, 0.3), gain: float = 3.0,
            vmax=(0.25, 0.25, 5.0), rate_hz: float = 20.0, timeout_s: float = 60.0) -> np.ndarray:
    """Drive the joints to ``q_target`` [rev, rev, mm] by velocity commands with encoder feedback
    (saturated P control on ``rig.clock``); stops the motors; RigFault when not reached in time."""
    qt = np.asarray(q_target, float)
    tol, vmax = np.asarray(tol, float), np.asarray(vmax, float)
    clock = rig.clock
    t0 = clock.now()
    k = 0
    try:
        while True:
            err = qt - np.asarray(rig.joints(), float)
            if np.all(np.abs(err) <= tol):
                return np.asarray(rig.joints(), float)
            if clock.now() - t0 > timeout_s:
                raise RigFault(f"could not reach the start {qt.tolist()} within {timeout_s} s "
                               f"(at {np.round(qt - err, 4).tolist()})")
            v = np.clip(gain * err, -vmax, vmax)
            v = np.where(np.abs(err) <= tol, 0.0, v)
            # at least the firmware's smallest effective speed, so a small error is still closed
            v = np.where(v != 0, np.sign(v) * np.maximum(np.abs(v), [0.02, 0.02, 0.3]), 0.0)
            rig.command(v)
            k += 1
            clock.sleep_until(t0 + k / rate_hz)
    finally:
        rig.stop()


def go_to_start(rig, q0, **kw) -> np.ndarray:
    """Straighten the bends, retract the stage to q0's stage position, then bend to q0."""
    q = np.asarray(rig.joints(), float)
    q0 = np.asarray(q0, float)
    if abs(q[0]) > 0.004 or abs(q[1]) > 0.004:
        move_to(rig, [0.0, 0.0, q[2]], **kw)
    move_to(rig, [0.0, 0.0, q0[2]], **kw)
    return move_to(rig, q0, **kw)


def detected_offset(rig, detector, settle_s: float = 0.5, n: int = 4) -> float | None:
    """rho (px) of the detected centre after ``settle_s``: the median over ``n`` fresh frames."""
    clock = rig.clock
    clock.sleep_until(clock.now() + settle_s)
    if hasattr(detector, "reset"):
        detector.reset()
    w, h = rig.frame_wh
    c = np.array([(w - 1) / 2.0, (h - 1) / 2.0])
    rhos, last, t0 = [], None, clock.now()
    while len(rhos) < n and clock.now() - t0 < 5.0:
        t, f = rig.read_frame()
        if t != last:
            last = t
            det = detector.update(f)
            if det.found and det.center is not None:
                rhos.append(float(np.linalg.norm(np.asarray(det.center) - c)))
        clock.sleep_until(clock.now() + 0.05)
    return float(np.median(rhos)) if rhos else None


def centering_start(rig, detector, seed: int, exp: dict, move_kw: dict) -> tuple[list, float]:
    """A random bend whose detected lumen centre is >= the start offset from the image centre."""
    rng = np.random.default_rng([seed, 17])
    thr = scaled_px(float(exp["start_offset_px"]), rig.frame_wh[0])
    lo, hi = exp["rig_start_bend_rev"]
    slo, shi = exp["rig_start_stage_mm"]
    best: tuple[list, float] = ([0.0, 0.0, 0.0], -1.0)
    for _ in range(int(exp["rig_start_tries"])):
        a, phi = rng.uniform(lo, hi), rng.uniform(0.0, 2 * np.pi)
        q = [float(a * np.cos(phi)), float(a * np.sin(phi)), float(rng.uniform(slo, shi))]
        go_to_start(rig, q, **move_kw)
        rho = detected_offset(rig, detector)
        if rho is None:
            continue
        if rho >= thr:
            return q, rho
        if rho > best[1]:
            best = (q, rho)
    if best[1] >= 0:
        go_to_start(rig, best[0], **move_kw)
    return best
