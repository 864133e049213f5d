"""A recording's motion as a trajectory the twin can run: what the real arm did, replayed.

Real excitation runs are not clean Fourier series at the period their names give (the UR10e
logs shared with the project leave millirad residuals at any period, because the motion
is framed by moves to and from the start pose and by boundary polynomials), so the path is
fitted as a least-squares quintic B-spline over the whole run: smooth to the third
derivative, exact where the arm rests, with the fit error reported.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import BSpline, make_lsq_spline

from payloadid.errors import PayloadIDError
from payloadid.recording.record import Recording

DEGREE = 5


@dataclass(frozen=True)
class SplineTrajectory:
    knots: np.ndarray  # (m,) full knot vector, s from the run's start
    coef: np.ndarray  # (m - DEGREE - 1, n)
    duration: float  # s
    holds: tuple = ()  # (t0, t1, q) spans where the arm rested: held exactly (a spline only wiggles there)

    def __post_init__(self):
        if self.coef.ndim != 2 or self.knots.shape[0] != self.coef.shape[0] + DEGREE + 1:
            raise PayloadIDError("spline trajectory: knots and coefficients do not match.")

    @property
    def dof(self) -> int:
        return self.coef.shape[1]

    def evaluate(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q, qd, qdd at times t (s), each (len(t), n); held at the ends outside [0, duration]."""
        t = np.clip(np.asarray(t, float), 0.0, self.duration)
        s = BSpline(self.knots, self.coef, DEGREE, extrapolate=False)
        q, qd, qdd = s(t), s.derivative(1)(t), s.derivative(2)(t)
        for t0, t1, qh in self.holds:
            m = (t >= t0) & (t <= t1)
            q[m], qd[m], qdd[m] = qh, 0.0, 0.0
        return q, qd, qdd

    def to_dict(self) -> dict:
        return {"kind": "spline", "degree": DEGREE, "duration_s": self.duration, "knots": self.knots.tolist(),
                "coef": self.coef.tolist(), "holds": [[a, b, list(map(float, q))] for a, b, q in self.holds]}

    @classmethod
    def from_dict(cls, d: dict) -> "SplineTrajectory":
        holds = tuple((float(a), float(b), np.asarray(q, float)) for a, b, q in d.get("holds", []))
        return cls(np.asarray(d["knots"], float), np.asarray(d["coef"], float), float(d["duration_s"]), holds)


HOLD_SPEED, HOLD_MIN = 1e-3, 0.2  # rad/s, s: a logged rest this still and long is held exactly


def true_runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(start, stop) index ranges where a boolean array is True throughout."""
    m = np.concatenate([[False], np.asarray(mask, bool), [False]])
    edges = np.flatnonzero(np.diff(m.astype(np.int8)))
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2])]


def _holds(t, q, qd) -> tuple:
    """Spans where every joint's logged velocity stays below HOLD_SPEED for HOLD_MIN s (without
    a velocity signal: where the positions do not change by more than their last digit)."""
    still = (np.abs(qd).max(1) < HOLD_SPEED) if qd is not None else np.r_[True, np.abs(np.diff(q, axis=0)).max(1) < 2e-4]
    return tuple((float(t[k]), float(t[j - 1]), q[k:j].mean(0)) for k, j in true_runs(still)
                 if t[j - 1] - t[k] >= HOLD_MIN)


def trajectory_from(rec: Recording, spacing: float = 0.1) -> tuple[SplineTrajectory, dict]:
    """Fit the recording's positions (time from its first sample) with knots every `spacing`
    seconds; a knot interval without samples (a gap in the log) is merged with its neighbour.
    Returns the trajectory and a report: RMS and largest position error per joint, and the RMS
    difference between the fitted and the logged velocity where the log has one."""
    if "q" not in rec.signals:
        raise PayloadIDError("a trajectory from a recording needs its joint positions (signal q).")
    if not 0.01 <= spacing <= 5.0:
        raise PayloadIDError(f"spline knot spacing must lie in 0.01-5 s, got {spacing:g} s.")
    t = rec.t - rec.t[0]
    q = rec.signals["q"]
    dur = float(t[-1])
    if dur < 4 * spacing or t.shape[0] < 4 * (DEGREE + 1):
        raise PayloadIDError(f"the recording is too short ({dur:.2f} s, {t.shape[0]} samples) to fit a trajectory.")
    inner = np.arange(spacing, dur - spacing / 2, spacing)
    # keep a knot only where samples lie between it and the previous one (Schoenberg-Whitney)
    edges = np.concatenate([[0.0], inner, [dur]])
    count = np.histogram(t, edges)[0]
    keep = [k for k in range(inner.shape[0]) if count[k] >= 2]
    inner = inner[keep]
    knots = np.concatenate([np.zeros(DEGREE + 1), inner, np.full(DEGREE + 1, dur)])
    try:
        spline = make_lsq_spline(t, q, knots, k=DEGREE)
    except (ValueError, np.linalg.LinAlgError) as e:
        raise PayloadIDError(f"the recording's positions could not be fitted with a spline ({e}).") from None
    traj = SplineTrajectory(knots, np.asarray(spline.c), dur, _holds(t, q, rec.signals.get("qd")))
    qf, qdf, _ = traj.evaluate(t)
    err = qf - q
    report = {"samples": int(t.shape[0]), "duration_s": dur, "knot_spacing_s": spacing, "knots": int(inner.shape[0]),
              "position_rms_rad": np.sqrt(np.mean(err**2, 0)).tolist(),
              "position_max_rad": np.abs(err).max(0).tolist()}
    if "qd" in rec.signals:
        report["velocity_rms_rad_s"] = np.sqrt(np.mean((qdf - rec.signals["qd"]) ** 2, 0)).tolist()
    return traj, report
