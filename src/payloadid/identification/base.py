"""The estimator contract (scikit-learn's): settings in __init__, fit(...) returns self,
learned values end in '_'. Every payload identifier, classical or neural, derives from
PayloadEstimator so that one contract test covers them all.
"""

from __future__ import annotations

import inspect

import numpy as np

from payloadid.dynamics.params import from_vector, is_physical
from payloadid.errors import PayloadIDError
from payloadid.identification.solve import Fit


class NotFittedError(PayloadIDError):
    pass


def _summary(p: np.ndarray) -> np.ndarray:
    """10-vector -> [m, cx, cy, cz, Ixx, Iyy, Izz, Ixy, Ixz, Iyz] (inertia about the COM)."""
    m, c, i = from_vector(p)
    return np.array([m, *c, i[0, 0], i[1, 1], i[2, 2], i[0, 1], i[0, 2], i[1, 2]])


def _summary_cov(p: np.ndarray, cov: np.ndarray, identified: list[int]) -> np.ndarray:
    """Covariance of _summary by the delta method (central differences), NaN where unknown."""
    q = np.where(np.isnan(p), 0.0, p)
    jac = np.zeros((10, 10))
    for k in identified:
        h = 1e-6 * max(abs(q[k]), 1e-3)
        e = np.zeros(10)
        e[k] = h
        jac[:, k] = (_summary(q + e) - _summary(q - e)) / (2 * h)
    c = np.where(np.isnan(cov), 0.0, cov)
    out = jac @ c @ jac.T
    if len(identified) < 10:
        out[4:, :] = np.nan
        out[:, 4:] = np.nan
    return out


class PayloadEstimator:
    """Base class. Subclasses implement fit(loaded, unloaded=None) and call _store(...)."""

    method = "base"

    # ---- scikit-learn style parameters ------------------------------------------------
    @classmethod
    def _param_names(cls) -> list[str]:
        sig = inspect.signature(cls.__init__)
        return [p for p in sig.parameters if p != "self"]

    def get_params(self) -> dict:
        return {k: getattr(self, k) for k in self._param_names()}

    def set_params(self, **params) -> "PayloadEstimator":
        valid = self._param_names()
        for k, v in params.items():
            if k not in valid:
                raise PayloadIDError(f"{type(self).__name__} has no setting {k!r}; settings: {', '.join(valid)}.")
            setattr(self, k, v)
        return self

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.get_params().items() if not hasattr(v, "joints"))
        return f"{type(self).__name__}({args})"

    # ---- results ------------------------------------------------------------------------
    def _check_fitted(self):
        if not hasattr(self, "params_"):
            raise NotFittedError(f"{type(self).__name__} is not fitted yet; call fit(...) first.")

    def _store(self, fit: Fit, robot: str, warnings: list[str]) -> None:
        p = fit.params
        if not p[0] > 0:
            std = float(np.sqrt(fit.cov[0, 0]))
            raise PayloadIDError(
                f"the loaded run is not heavier than the unloaded one: identified mass {p[0]:.4g} kg "
                f"(standard error {std:.2g} kg); check that the files are not swapped.")
        self.fit_ = fit
        self.robot_ = robot
        self.params_ = p
        self.cov_ = fit.cov
        self.identified_ = fit.identified
        s = _summary(np.where(np.isnan(p), 0.0, p))
        sc = _summary_cov(p, fit.cov, fit.identified)
        sd = np.sqrt(np.clip(np.diag(sc), 0, None))
        self.mass_, self.mass_std_ = float(s[0]), float(sd[0])
        self.com_, self.com_std_ = s[1:4], sd[1:4]
        if fit.full:
            self.inertia_, self.inertia_std_ = s[4:], sd[4:]
            self.physical_ = bool(is_physical(p))
        else:
            self.inertia_, self.inertia_std_ = None, None
            self.physical_ = True
        self.warnings_ = list(fit.warnings) + list(warnings)
        if self.mass_std_ > 0.05 * self.mass_:
            self.warnings_.append(f"the mass is uncertain: standard error {self.mass_std_:.3g} kg is more than 5 % "
                                  f"of {self.mass_:.3g} kg.")

    def result(self) -> dict:
        """What `payloadid identify --json` prints."""
        self._check_fitted()
        f = lambda a: None if a is None else [float(x) for x in a]  # noqa: E731
        return {
            "robot": self.robot_, "method": self.method,
            "mass_kg": self.mass_, "mass_std_kg": self.mass_std_,
            "com_m": f(self.com_), "com_std_m": f(self.com_std_),
            "inertia_kgm2": f(self.inertia_), "inertia_std_kgm2": f(self.inertia_std_),
            "inertia_order": "Ixx, Iyy, Izz, Ixy, Ixz, Iyz about the centre of mass, flange axes",
            "frame": "flange (tool0 with a zero TCP)",
            "physically_consistent": bool(self.physical_),
            "condition_number": self.fit_.cond_full,
            "residual_std_nm": f(self.fit_.residual_std),
            "warnings": list(self.warnings_),
            **({"goodness_of_fit": self.goodness_} if hasattr(self, "goodness_") else {}),
        }
