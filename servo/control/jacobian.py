"""Model-less image Jacobian J_hat (px/rev): central-difference calibration and online updates.

Calibration (the paper's, made robust): each bending motor alone is moved -h and +h about its
start position (approaching both points from the same side, after a backlash take-up move, so
the play does not shorten the measured step), the tip settles, several detections are averaged,
a step whose image motion is below the detector noise is retried with a doubled step, and the
conditioning of J_hat is checked. It runs step-wise inside the loop's fixed-rate tick.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from deploy.plumbing.settings import bounded, check_fields, settings_from_dict


@dataclass
class CalibrationConfig:
    step_rev: float = bounded(0.03, 0.0, lo_open=True)           # h, half the central-difference span (rev); > backlash_rev
    backlash_rev: float = bounded(0.01, 0.0)       # take-up move before the first measuring point (rev)
    speed_rev_s: float = bounded(0.25, 0.0, lo_open=True)        # motor speed during calibration moves (rev/s)
    move_gain_per_s: float = bounded(7.0, 0.0, lo_open=True)     # calibration moves: qdot = gain x position error (1/s), clipped to speed_rev_s
    settle_s: float = bounded(0.4, 0.0)            # wait after each move (s)
    n_avg: int = bounded(5, 1, integer=True)                   # detections averaged per point
    noise_k: float = bounded(4.0, 0.0)             # reject |ds| < noise_k x standard error of the difference
    min_motion_px: float = bounded(2.0, 0.0)       # and anything below this (px)
    retries: int = bounded(2, 0, integer=True)                 # doublings of h after a rejected step
    max_cond: float = bounded(25.0, 1.0)           # cond(J_hat) above this fails calibration
    move_tol_rev: float = bounded(0.004, 0.0, lo_open=True)      # a move is done within this of its target (rev)
    move_timeout_s: float = bounded(5.0, 0.0, lo_open=True)      # a move that takes longer: motor stalled
    max_missing: int = bounded(20, 1, integer=True)            # consecutive frames without a lumen: calibration fails

    @classmethod
    def from_dict(cls, d: dict | None) -> CalibrationConfig:
        return settings_from_dict(cls, d, "calibration")

    def __post_init__(self) -> None:
        check_fields(self, "calibration")
        if self.step_rev <= self.backlash_rev:
            raise ValueError(f"calibration.step_rev ({self.step_rev} rev) must exceed "
                             f"calibration.backlash_rev ({self.backlash_rev} rev)")


@dataclass
class CalibrationResult:
    J: np.ndarray | None
    ok: bool
    reason: str
    cond: float = float("nan")
    noise_px: float = float("nan")
    columns: list = field(default_factory=list)   # per motor: h, dq, ds, se, accepted

    def to_dict(self) -> dict:
        d = asdict(self)
        d["J"] = None if self.J is None else np.asarray(self.J).tolist()
        return d


class JacobianCalibrator:
    """Step-wise calibration; call ``step`` once per control tick until ``done``. Its settings
    are per second (speeds, gain, waits), so the tick's rate does not change the moves."""

    def __init__(self, cfg: CalibrationConfig, q0: np.ndarray, n_motors: int = 2):
        self.cfg = cfg
        self.q_ref = np.asarray(q0, dtype=float).copy()
        self.n = n_motors
        self.motor, self.h, self.tries = 0, cfg.step_rev, 0
        self.cols: list[np.ndarray] = []
        self.info: list[dict] = []
        self.samples_sd: list[float] = []
        self.result: CalibrationResult | None = None
        self._phases: list[tuple] = []
        self._plan_motor()
        self._t_phase: float | None = None
        self._acc: list[np.ndarray] = []
        self._meas: dict[str, tuple[np.ndarray, float]] = {}
        self._missing = 0

    @property
    def done(self) -> bool:
        return self.result is not None

    def _plan_motor(self) -> None:
        base, h, b = self.q_ref[self.motor], self.h, self.cfg.backlash_rev
        self._phases = [("move", base - h - b), ("move", base - h), ("settle",), ("measure", "minus"),
                        ("move", base + h), ("settle",), ("measure", "plus"),
                        ("move", base), ("settle",), ("column",)]

    def _fail(self, reason: str) -> np.ndarray:
        self.result = CalibrationResult(None, False, reason, columns=self.info)
        return np.zeros(3)

    def step(self, t: float, q: np.ndarray, det, fresh: bool) -> np.ndarray:
        """One tick: returns the joint velocity command (3,); sets ``result`` at the end."""
        if self.done:
            return np.zeros(3)
        if self._t_phase is None:
            self._t_phase = t
        kind = self._phases[0]
        qdot = np.zeros(3)
        i = self.motor
        if kind[0] == "move":
            err = kind[1] - q[i]
            if abs(err) <= self.cfg.move_tol_rev:
                return self._next(t)
            if t - self._t_phase > self.cfg.move_timeout_s:
                return self._fail(f"motor {i + 1} did not reach {kind[1]:.3f} rev within "
                                  f"{self.cfg.move_timeout_s} s (stalled?)")
            qdot[i] = float(np.clip(self.cfg.move_gain_per_s * err, -self.cfg.speed_rev_s,
                                    self.cfg.speed_rev_s))
            return qdot
        if kind[0] == "settle":
            return self._next(t) if t - self._t_phase >= self.cfg.settle_s else qdot
        if kind[0] == "measure":
            if fresh:
                if det is not None and det.found and det.raw_center is not None:
                    self._acc.append(np.asarray(det.raw_center, dtype=float))
                    self._missing = 0
                else:
                    self._missing += 1
                    if self._missing > self.cfg.max_missing:
                        return self._fail("lumen not found while calibrating the Jacobian")
            if len(self._acc) >= self.cfg.n_avg:
                a = np.asarray(self._acc)
                self._meas[kind[1]] = (a.mean(axis=0), float(q[i]))
                self.samples_sd.append(float(np.mean(a.std(axis=0, ddof=1))))
                self._acc = []
                return self._next(t)
            return qdot
        return self._column(t)

    def _next(self, t: float) -> np.ndarray:
        self._phases.pop(0)
        self._t_phase = t
        return np.zeros(3)

    def _column(self, t: float) -> np.ndarray:
        (s_m, q_m), (s_p, q_p) = self._meas["minus"], self._meas["plus"]
        dq, ds = q_p - q_m, s_p - s_m
        sd = float(np.mean(self.samples_sd[-2:]))
        se = np.sqrt(2.0) * sd / np.sqrt(self.cfg.n_avg)
        threshold = max(self.cfg.min_motion_px, self.cfg.noise_k * se)
        accepted = bool(np.linalg.norm(ds) >= threshold and abs(dq) > 1e-9)
        self.info.append({"motor": self.motor + 1, "h_rev": self.h, "dq_rev": dq,
                          "ds_px": ds.tolist(), "threshold_px": threshold, "accepted": accepted})
        if not accepted:
            if self.tries >= self.cfg.retries:
                return self._fail(f"motor {self.motor + 1}: image motion {np.linalg.norm(ds):.2f} px "
                                  f"below the detector noise threshold {threshold:.2f} px")
            self.tries += 1
            self.h *= 2.0
        else:
            self.cols.append(ds / dq)
            self.motor += 1
            self.h, self.tries = self.cfg.step_rev, 0
            if self.motor == self.n:
                return self._finish()
        self._plan_motor()
        self._t_phase = t
        return np.zeros(3)

    def _finish(self) -> np.ndarray:
        J = np.stack(self.cols, axis=1)
        s = np.linalg.svd(J, compute_uv=False)
        cond = float(s[0] / s[-1]) if s[-1] > 0 else float("inf")
        noise = float(np.mean(self.samples_sd)) if self.samples_sd else float("nan")
        ok = bool(np.all(np.isfinite(J)) and cond <= self.cfg.max_cond)
        reason = "ok" if ok else f"J_hat ill-conditioned: cond {cond:.1f} > {self.cfg.max_cond}"
        self.result = CalibrationResult(J, ok, reason, cond, noise, self.info)
        return np.zeros(3)


class OnlineJacobian:
    """Secant updates of J_hat from (dq, ds) pairs: Broyden, or RLS with forgetting.

    Gated by excitation (|dq| >= min_dq_rev) and a conditioning guard; the loop freezes it while
    inserting and only feeds it confident, fresh detections.
    """

    def __init__(self, J: np.ndarray, method: str = "broyden", alpha: float = 0.3,
                 forgetting: float = 0.98, min_dq_rev: float = 0.01, max_cond: float = 25.0,
                 p0: float = 1000.0):
        if method not in ("broyden", "rls"):
            raise ValueError(f"jacobian_update.method: expected broyden or rls, got {method!r}")
        self.J = np.asarray(J, dtype=float).copy()
        self.method, self.alpha, self.lam = method, float(alpha), float(forgetting)
        self.min_dq, self.max_cond = float(min_dq_rev), float(max_cond)
        self.P = np.eye(2) * float(p0)   # RLS covariance (1/rev^2)
        self.updates = 0

    def update(self, dq: np.ndarray, ds: np.ndarray) -> bool:
        """Apply one update; returns True when J changed."""
        dq, ds = np.asarray(dq, dtype=float), np.asarray(ds, dtype=float)
        if not (np.all(np.isfinite(dq)) and np.all(np.isfinite(ds))) or np.linalg.norm(dq) < self.min_dq:
            return False
        if self.method == "broyden":
            J_new = self.J + self.alpha * np.outer(ds - self.J @ dq, dq) / float(dq @ dq)
        else:
            Pd = self.P @ dq
            K = Pd / (self.lam + float(dq @ Pd))
            J_new = self.J + np.outer(ds - self.J @ dq, K)
            self.P = (self.P - np.outer(K, Pd)) / self.lam
        s = np.linalg.svd(J_new, compute_uv=False)
        if s[-1] <= 0 or s[0] / s[-1] > self.max_cond:
            return False
        self.J = J_new
        self.updates += 1
        return True
