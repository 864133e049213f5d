"""Finite Fourier series excitation (seed 1 Eq. 4-6, seed 2), with analytic derivatives.

q_i(t) = q0_i + sum_k a_ik sin(k w t) + b_ik cos(k w t)
qd_i(t) = sum_k k w (a_ik cos(k w t) - b_ik sin(k w t))
qdd_i(t) = -sum_k (k w)^2 (a_ik sin(k w t) + b_ik cos(k w t))
(Seed 1 prints +b in Eq. 5; the derivative of cos is -sin, as used here.)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from payloadid.errors import PayloadIDError


@dataclass(frozen=True)
class FourierTrajectory:
    q0: np.ndarray  # (n,) joint offsets
    a: np.ndarray  # (n, K) sine coefficients
    b: np.ndarray  # (n, K) cosine coefficients
    period: float  # s, fundamental period 2 pi / w
    duration: float  # s, a whole number of periods

    def __post_init__(self):
        if self.a.shape != self.b.shape or self.a.shape[0] != self.q0.shape[0]:
            raise PayloadIDError(f"Fourier coefficients must be (n, K) with n = {self.q0.shape[0]}.")
        if not (self.period > 0 and self.duration > 0):
            raise PayloadIDError("trajectory period and duration must be positive.")

    @property
    def omega(self) -> float:
        return 2 * np.pi / self.period

    @property
    def harmonics(self) -> int:
        return self.a.shape[1]

    @property
    def dof(self) -> int:
        return self.q0.shape[0]

    def evaluate(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q, qd, qdd at times t, each (N, n)."""
        t = np.atleast_1d(np.asarray(t, float))
        kw = self.omega * np.arange(1, self.harmonics + 1)  # (K,)
        s, c = np.sin(np.outer(t, kw)), np.cos(np.outer(t, kw))  # (N, K)
        q = self.q0 + s @ self.a.T + c @ self.b.T
        qd = (c * kw) @ self.a.T - (s * kw) @ self.b.T
        qdd = -(s * kw**2) @ self.a.T - (c * kw**2) @ self.b.T
        return q, qd, qdd

    def times(self, rate: float) -> np.ndarray:
        n = int(round(self.duration * rate))
        return np.arange(n) / rate

    def sample(self, rate: float):
        """(t, q, qd, qdd) on a uniform clock at rate Hz."""
        t = self.times(rate)
        return (t, *self.evaluate(t))

    def scaled(self, s: float) -> "FourierTrajectory":
        """Same shape with amplitudes scaled by s about q0 (velocity and acceleration scale too)."""
        return FourierTrajectory(self.q0.copy(), self.a * s, self.b * s, self.period, self.duration)

    def to_dict(self) -> dict:
        return {"q0": self.q0.tolist(), "a": self.a.tolist(), "b": self.b.tolist(), "period": self.period,
                "duration": self.duration}

    @classmethod
    def from_dict(cls, d: dict) -> "FourierTrajectory":
        try:
            return cls(np.asarray(d["q0"], float), np.asarray(d["a"], float), np.asarray(d["b"], float),
                       float(d["period"]), float(d["duration"]))
        except KeyError as e:
            raise PayloadIDError(f"trajectory description lacks the field {e.args[0]!r}.") from None
