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


_EF = _E.reshape(10, 16)  # J = (theta @ _EF).reshape(4, 4)


def _chol(theta):
    try:
        return np.linalg.cholesky((theta @ _EF).reshape(4, 4))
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
    barrier = lambda th, c, mu: 0.5 * (th - p) @ pm @ (th - p) - 2 * mu * np.log(np.diag(c)).sum()  # noqa: E731
    c = _chol(x)
    mu = 0.1  # chi-square units: the barrier first allows moves of about a third of a standard deviation
    for _ in range(2):  # mu = 0.1, then 1e-4: the last moves the answer by ~1e-2 standard deviations
        f0 = barrier(x, c, mu)
        for _ in range(30):
            ci = np.linalg.inv(c)
            jinv = ci.T @ ci
            # gradient and Hessian of -log det J: -tr(J^-1 E_k) and tr(J^-1 E_k J^-1 E_l)
            g = pm @ (x - p) - mu * (_EF @ jinv.reshape(-1))
            h = pm + mu * (_EF @ (jinv[:, None, :, None] * jinv[None, :, None, :]).reshape(16, 16) @ _EF.T)
            step = -np.linalg.solve(h, g)
            dec = -g @ step
            if dec < max(1e-8, 1e-3 * mu):  # Newton decrement: near enough this mu's centre, exact at the last
                break
            s = 1.0
            while s > 1e-10:
                y = x + s * step
                cn = _chol(y)
                if cn is not None:
                    fy = barrier(y, cn, mu)
                    if fy <= f0 - 0.25 * s * dec:
                        break
                s *= 0.5
            else:
                break
            x, c, f0 = y, cn, fy
        mu *= 1e-3
    d = x - p
    return x, float(np.sqrt(max(d @ pm @ d, 0.0)))
