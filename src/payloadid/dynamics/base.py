"""Base (identifiable) parameters by QR decomposition with column pivoting.

For a regressor W (rows: samples x joints, columns: standard parameters) of rank r,
W P = Q [R1 R2], and W pi = W[:, independent] beta with beta = K pi, K = [I, R1^-1 R2] P^T.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from payloadid.dynamics.model import Dynamics, stack


@dataclass(frozen=True)
class BaseParameters:
    independent: np.ndarray  # column indices kept, (r,)
    K: np.ndarray  # (r, p): beta = K @ pi
    n_params: int

    @property
    def rank(self) -> int:
        return len(self.independent)

    def reduce(self, w: np.ndarray) -> np.ndarray:
        """Regressor columns of the base parameters (works on (..., p) arrays)."""
        return w[..., self.independent]

    def from_standard(self, pi: np.ndarray) -> np.ndarray:
        return self.K @ pi

    @classmethod
    def from_regressor(cls, w: np.ndarray, tol: float | None = None) -> "BaseParameters":
        w = np.asarray(w, float)
        _, r, perm = scipy.linalg.qr(w, mode="economic", pivoting=True)
        d = np.abs(np.diag(r))
        tol = tol if tol is not None else d[0] * max(w.shape) * np.finfo(float).eps * 1e3
        rank = int((d > tol).sum())
        r1, r2 = r[:rank, :rank], r[:rank, rank:]
        k_perm = np.hstack([np.eye(rank), scipy.linalg.solve_triangular(r1, r2)])
        k = np.zeros((rank, w.shape[1]))
        k[:, perm] = k_perm
        return cls(independent=perm[:rank].copy(), K=k, n_params=w.shape[1])


def random_states(dyn: Dynamics, n: int, seed: int = 0):
    """Random joint states inside position limits, for rank studies."""
    rng = np.random.default_rng(seed)
    lim = dyn.spec.limits()
    lo, hi = np.maximum(lim["lower"], -np.pi), np.minimum(lim["upper"], np.pi)
    q = rng.uniform(lo, hi, size=(n, dyn.nv))
    qd = rng.uniform(-1, 1, size=(n, dyn.nv)) * lim["velocity"]
    qdd = rng.uniform(-1, 1, size=(n, dyn.nv)) * lim["acceleration"]
    return q, qd, qdd


def base_parameters(dyn: Dynamics, n_samples: int = 300, seed: int = 0, with_armature: bool = True,
                    with_friction: bool = False) -> BaseParameters:
    """Base parameters of the link (+ armature, + friction) model from random states."""
    q, qd, qdd = random_states(dyn, n_samples, seed)
    return BaseParameters.from_regressor(stack(full_regressor(dyn, q, qd, qdd, with_armature, with_friction)))


def full_regressor(dyn: Dynamics, q, qd, qdd, with_armature: bool = True, with_friction: bool = False) -> np.ndarray:
    """[links | armature | friction] regressor, (N, nv, p)."""
    parts = [dyn.regressor(q, qd, qdd)]
    if with_armature:
        parts.append(dyn.armature_regressor(qdd))
    if with_friction:
        parts.append(dyn.friction_regressor(qd))
    return np.concatenate(parts, axis=-1)
