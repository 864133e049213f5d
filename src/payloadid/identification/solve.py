"""The least-squares core shared by the estimators.

Columns are [payload (10) | nuisance (friction, offsets)]. The payload block is either
full (mass, first moments, inertia) or mass and first moments only, chosen from the
conditioning of the column-equilibrated regressor: when the excitation cannot separate
the inertia from the rest, the inertia columns are dropped and reported as unidentified.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np
from threadpoolctl import ThreadpoolController

from payloadid.dynamics.params import NAMES
from payloadid.identification.physical import nearest_physical

MASS_COM = [0, 1, 2, 3]
FULL = list(range(10))

@functools.cache
def _blas_pools() -> ThreadpoolController:
    """The BLAS libraries, found at the first fit (numpy's and scipy's are loaded by then)."""
    return ThreadpoolController()


def one_blas_thread(fit):
    """Run fit with BLAS on one thread. An identification's matrices are small (a few
    thousand rows, tens of columns): more threads only wait on each other, and on a busy
    machine much longer (benchmarks/bench_identify.py: no change quiet, 1.6-5.4x faster
    beside a BLAS job)."""

    @functools.wraps(fit)
    def wrapped(*args, **kwargs):
        with _blas_pools().limit(limits=1, user_api="blas"):
            return fit(*args, **kwargs)

    return wrapped


@dataclass
class Fit:
    params: np.ndarray  # (10,) payload parameters, NaN where not identified
    cov: np.ndarray  # (10, 10), NaN rows/columns where not identified
    identified: list[int]  # indices of params that were estimated
    cond_full: float  # condition number of the equilibrated full regressor
    nuisance: np.ndarray  # friction / offset estimates
    residual_std: np.ndarray  # per joint, N.m
    n_rows: int
    physical_shift: float = 0.0  # Mahalanobis distance moved to reach a physical body
    warnings: list[str] = field(default_factory=list)
    residual: np.ndarray | None = None  # (N, nv) N.m where the estimator regresses a torque difference

    @property
    def full(self) -> bool:
        return len(self.identified) == 10


def equilibrated_cond(a: np.ndarray) -> float:
    """Condition number of a with its columns scaled to unit norm (unit-free); columns that
    are identically zero (e.g. friction of a joint that never moves) are left out."""
    return gram_cond(a.T @ a)


def gram_cond(g: np.ndarray) -> float:
    """equilibrated_cond of a regressor given its Gram matrix A^T W A."""
    d = np.sqrt(np.diag(g))
    live = d > 1e-12 * d.max()
    g, d = g[np.ix_(live, live)], d[live]
    ev = np.linalg.eigvalsh(g / np.outer(d, d))
    return float(np.sqrt(ev[-1] / ev[0])) if ev[0] > 0 else float("inf")


def solve_normal(g, r):
    """x = G^-1 r and G^-1 for a symmetric positive semi-definite G, column-equilibrated
    (Cholesky; the pseudo-inverse where G is singular, e.g. a joint that never moves)."""
    d = np.sqrt(np.clip(np.diag(g), 0, None))
    d[d == 0] = 1.0
    gs = g / np.outer(d, d)
    try:
        c = np.linalg.cholesky(gs)
        ci = np.linalg.inv(c)
        inv_s = ci.T @ ci
        if not np.all(np.isfinite(inv_s)) or np.max(np.abs(inv_s)) > 1e12:
            raise np.linalg.LinAlgError
    except np.linalg.LinAlgError:
        inv_s = np.linalg.pinv(gs, hermitian=True)
    inv = inv_s / np.outer(d, d)
    return inv @ r, inv


def _lstsq(a, b, w):
    """Weighted least squares by the column-scaled normal equations; returns x,
    (A^T W A)^-1, residuals."""
    aw = a * w[:, None]
    x, inv = solve_normal(aw.T @ a, aw.T @ b)
    return x, inv, b - a @ x


N_BLOCKS = 10  # contiguous time blocks for cross-validation and the jackknife


def time_blocks(n: int, nv: int, n_blocks: int = N_BLOCKS) -> np.ndarray:
    """(n nv,) block index of each sample-major row: n samples cut into contiguous blocks
    (at least 10 samples each, at least 2 blocks)."""
    k = max(2, min(n_blocks, n // 10))
    return np.repeat(np.minimum(np.arange(n) * k // n, k - 1), nv)


PROJECT_LIMIT = 2.0  # Mahalanobis distance up to which a fit is projected onto a physical body
WALD_99 = 16.81  # chi-square, 6 degrees of freedom, 99 %


def choose_columns(cond_full: float, inertia: str, cond_limit: float, warnings: list[str]) -> list[int]:
    """'auto': the inertia only when the equilibrated full regressor is well conditioned."""
    if inertia == "full":
        return FULL
    if inertia == "mass_com":
        return MASS_COM
    if cond_full > cond_limit:
        warnings.append(f"the excitation does not separate the payload inertia (condition number {cond_full:.0f} "
                        f"> {cond_limit:g}); only mass and centre of mass are identified.")
        return MASS_COM
    return FULL


def inertia_resolved(theta: np.ndarray, cov: np.ndarray, warnings: list[str]) -> bool:
    """Wald test: is the 6-vector of inertia parameters distinguishable from zero at 99 %?
    When not, the data cannot resolve the inertia even though the regressor could, and
    fitting it only adds noise to the mass and centre of mass."""
    ti, ci = theta[4:10], cov[4:10, 4:10]
    stat = float(ti @ np.linalg.pinv(ci) @ ti)
    if stat < WALD_99:
        warnings.append(f"the inertia is below what this data resolves (Wald statistic {stat:.1f} < {WALD_99} at "
                        "99 %); only mass and centre of mass are reported.")
        return False
    return True


def choose_and_solve(solve, cond_full: float, inertia: str, cond_limit: float, warnings: list[str]):
    """Columns from the conditioning, then solve(cols); back to mass and COM when the Wald
    test cannot resolve the inertia. solve returns (x, cov, ...) with the payload first."""
    cols = choose_columns(cond_full, inertia, cond_limit, warnings)
    out = solve(cols)
    if inertia == "auto" and cols is FULL and not inertia_resolved(out[0], out[1], warnings):
        cols = MASS_COM
        out = solve(cols)
    return cols, out


def add_known_errors(cov, inv, at_w, terms):
    """Independent right-hand-side errors d of known variance (calibrated gain scales)
    moved through the solve x = inv @ at_w @ b and added to its covariance."""
    for d, var in terms:
        dx = inv @ (at_w @ d)
        cov = cov + var * np.outer(dx, dx)
    return cov


def finish(theta, cov_t, cols, physical: bool, warnings: list[str], metric=None):
    """Physical projection (full payload only) and the 10-wide arrays with NaN where unknown.
    metric: the covariance whose inverse measures the projection (default cov_t): the data's
    own, without shared gain errors, which would let the projection move the mass freely."""
    shift = 0.0
    if physical and len(cols) == 10 and theta[0] > 0:
        proj, shift = nearest_physical(theta, np.linalg.pinv(cov_t if metric is None else metric))
        if shift <= PROJECT_LIMIT:  # nearly consistent: the projection is within the noise
            theta = proj
        else:  # a projection this far would move the mass and COM by several sigma: report the fit as it is
            warnings.append(f"the least-squares payload is not a physical rigid body and the nearest physical one "
                            f"is {shift:.1f} standard deviations away; it is reported unprojected, and its inertia "
                            "is unreliable.")
    params = np.full(10, np.nan)
    params[cols] = theta
    full_cov = np.full((10, 10), np.nan)
    full_cov[np.ix_(cols, cols)] = cov_t
    return params, full_cov, shift


__all__ = ["FULL", "Fit", "MASS_COM", "NAMES", "add_known_errors", "choose_and_solve", "choose_columns",
           "N_BLOCKS", "equilibrated_cond", "finish", "gram_cond", "solve_normal", "time_blocks", "inertia_resolved"]
