"""Physically consistent payload parameters.

A rigid body's 10 parameters are physical iff its 4x4 pseudo-inertia J(theta), which is
linear in theta, is positive definite (Wensing et al. 2017). The nearest physical body in
the estimate's own metric, min (theta - p)^T P (theta - p) with P the information matrix,
is a small semidefinite program; a log-det barrier with Newton steps solves it in a few
milliseconds without a solver dependency.
"""

from __future__ import annotations

import numpy as np

from payloadid.dynamics.params import pseudo_inertia

_E = np.stack([pseudo_inertia(np.eye(10)[k]) for k in range(10)])  # (10, 4, 4): J = sum theta_k E_k


def _from_pseudo(j: np.ndarray) -> np.ndarray:
    sigma = j[:3, :3]
    i_o = np.trace(sigma) * np.eye(3) - sigma
    return np.array([j[3, 3], *j[:3, 3], i_o[0, 0], i_o[0, 1], i_o[1, 1], i_o[0, 2], i_o[1, 2], i_o[2, 2]])


def _chol(theta):
    try:
        return np.linalg.cholesky(np.einsum("k,kij->ij", theta, _E))
    except np.linalg.LinAlgError:
        return None


def nearest_physical(p: np.ndarray, information: np.ndarray, margin: float = 1e-9) -> tuple[np.ndarray, float]:
    """Physical parameters closest to p in the metric (x - p)^T information (x - p).
    Returns (parameters, Mahalanobis distance moved). p unchanged when already physical."""
    p = np.asarray(p, float)
    if np.linalg.eigvalsh(pseudo_inertia(p)).min() > margin:
        return p.copy(), 0.0
    pm = 0.5 * (information + information.T)
    pm = pm + np.eye(10) * (np.trace(pm) * 1e-12)
    # strictly feasible start: p's pseudo-inertia with its eigenvalues lifted
    w, v = np.linalg.eigh(pseudo_inertia(p))
    floor = max(abs(p[0]), 1e-6) * 1e-4
    x = _from_pseudo((v * np.maximum(w, floor)) @ v.T)
    f = lambda th, mu, c: 0.5 * (th - p) @ pm @ (th - p) - 2 * mu * np.log(np.diag(c)).sum()  # noqa: E731
    mu = 1.0  # chi-square units: the barrier first allows moves of about one standard deviation
    for _ in range(3):  # mu = 1, 1e-2, 1e-4: the last moves the answer by ~1e-2 standard deviations
        for _ in range(20):
            c = _chol(x)
            jinv = np.linalg.inv(c @ c.T)
            a = np.einsum("ij,kjl->kil", jinv, _E)  # J^-1 E_k
            g = pm @ (x - p) - mu * np.einsum("kii->k", a)
            h = pm + mu * np.einsum("kij,lji->kl", a, a)
            step = -np.linalg.solve(h, g)
            if -g @ step < 1e-9:
                break
            s, f0 = 1.0, f(x, mu, c)
            while s > 1e-10:
                cn = _chol(x + s * step)
                if cn is not None and f(x + s * step, mu, cn) <= f0 + 0.25 * s * (g @ step):
                    break
                s *= 0.5
            x = x + s * step
        mu *= 0.01
    d = x - p
    return x, float(np.sqrt(max(d @ pm @ d, 0.0)))
