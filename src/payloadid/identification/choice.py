"""Nuisance terms chosen from the data, and an uncertainty that includes what the fit does
not model.

Every candidate nuisance model (see design.DifferenceDesign) is fitted on the same rows and
scored by K-fold cross-validation over contiguous time blocks: each block is predicted by
the fit to the others, so a term that only follows the noise or the payload's own torque
does not lower the score. The simplest candidate whose score is within one standard error
of the best is taken (the one-standard-error rule), and the choice is reported.

The stated covariance of the payload is the sum of
- the statistical part: the least-squares covariance, each parameter's variance raised to
  its delete-one-block jackknife variance where that is larger (residuals correlated in
  time, or a model error that changes along the trajectory, show up there);
- the model part: the spread of the payload over the admissible candidates (those whose
  score is within two standard errors of the best);
- the calibration part: the calibrated gain scales' errors moved through the solve;
- the friction-change part: torque-dependent friction (a share of each joint's torque, as
  harmonic drives lose) that changes from run to run as the joints warm, which no column
  of the fit can follow: each run's share is taken as unknown with standard deviation
  `friction_change` per joint, along the direction |tau| sign(qd) of that run's measured
  torque: the motor torque, friction included, which is what the drive's losses follow.
  The measured torque is only the direction of an error here, never a column, so its noise
  does not bias the estimate.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from payloadid.identification.solve import (
    FULL, MASS_COM, N_BLOCKS, Fit, choose_columns, finish, gram_cond, inertia_resolved, solve_normal, time_blocks,
)
from payloadid.signal.prepare import drive_error

# Candidates, simplest first: (offset, torque-dependent friction).
CANDIDATES = ((False, False), (False, True), (True, False), (True, True))
# Run-to-run change of torque-dependent friction, as a share of the joint's torque (1 sd per
# joint and run): chosen on the model-mismatch suite and the members drawn around a twin
# fitted to the real UR10e (benchmarks/bench_robust.py prints the coverage it gives).
FRICTION_CHANGE = 0.005

# With a calibration, the other offset setting replaces the calibration's only where it lowers
# the held-out error by more than two standard errors and by at least this share: a current
# offset that changed between runs does (83 % on ur5-offsets); on every other member of the
# mismatch suite it is at most 18 %, and where an offset only mimics a form (asymmetric
# friction, drive efficiency) it trades with the payload's gravity torque
# (benchmarks/bench_robust.py, its "offset" column).
OFFSET_SWITCH = 0.8

NUISANCE = {"auto": None, "none": ((False, False),), "load": ((False, True),), "offset": ((True, False),),
            "offset+load": ((True, True),)}


def candidate_name(offset: bool, load: bool) -> str:
    return "+".join(n for n, on in (("offset", offset), ("load", load)) if on) or "none"


@dataclass
class BlockFit:
    cols: list[int]  # payload columns
    x: np.ndarray  # [payload (len(cols)) | nuisance]
    cov: np.ndarray  # statistical covariance of x
    inv: np.ndarray  # (A^T W A)^-1
    residual: np.ndarray  # (R,)
    var_j: np.ndarray  # (nv,) residual variance per joint
    cv: np.ndarray  # (K,) weighted squared prediction error of each held-out block
    jack: np.ndarray  # (K, p) delete-one-block estimates
    a: np.ndarray  # (R, P) the regressor the columns were taken from
    idx: np.ndarray  # (p,) the columns of a this fit uses
    w: np.ndarray  # (R,) row weights

    def moved(self, d: np.ndarray) -> np.ndarray:
        """How x moves for a right-hand-side change d, (R,) or (R, k): (A^T W A)^-1 A^T W d."""
        wd = d * (self.w if d.ndim == 1 else self.w[:, None])
        return self.inv @ (self.a.T @ wd)[self.idx]


def block_grams(a, b, w, blk):
    """Per time block: (A_k^T W_k A_k, A_k^T W_k b_k) and the blocks' row slices."""
    k = int(blk.max()) + 1
    aw = a * w[:, None]
    edges = np.searchsorted(blk, np.arange(k + 1))  # blocks are contiguous runs of rows
    sl = [slice(edges[i], edges[i + 1]) for i in range(k)]
    return np.stack([aw[s].T @ a[s] for s in sl]), np.stack([aw[s].T @ b[s] for s in sl]), sl


def extend_grams(grams, a, new, b, w):
    """block_grams of [a | new] from those of a: only the new columns' products are formed."""
    gk, rk, sl = grams
    nw = new * w[:, None]
    k, p, q = len(sl), a.shape[1], new.shape[1]
    g = np.empty((k, p + q, p + q))
    g[:, :p, :p] = gk
    for i, s in enumerate(sl):
        cross = nw[s].T @ a[s]  # (q, p)
        g[i, p:, :p], g[i, :p, p:] = cross, cross.T
        g[i, p:, p:] = nw[s].T @ new[s]
    r = np.concatenate([rk, np.stack([nw[s].T @ b[s] for s in sl])], axis=1)
    return g, r, sl


def block_fit(a, b, w, w_cv, blk, joint, nv, cols, weighting, folds: bool = True, grams=None,
              idx=None) -> BlockFit:
    """Weighted least squares of b on a (rows weighted by w), with the held-out prediction
    error of each time block (weighted by w_cv, the same for every candidate) and the
    delete-one-block estimates. grams: block_grams of a (all its columns), to fit only the
    columns idx without recomputing them or copying a."""
    gk, rk, sl = block_grams(a, b, w, blk) if grams is None else grams
    idx = np.arange(a.shape[1]) if idx is None else np.asarray(idx)
    if len(idx) != a.shape[1]:
        gk, rk = gk[:, idx[:, None], idx[None, :]], rk[:, idx]
    k = len(sl)
    g, r = gk.sum(0), rk.sum(0)
    x, inv = solve_normal(g, r)
    full = np.zeros(a.shape[1])
    full[idx] = x
    res = b - a @ full
    dof = max(len(b) - len(idx), 1)
    var_j = joint_variance(res, nv, dof)
    if weighting == "wls":
        cov = inv * float(np.sum(res**2 * w) / dof)
    else:  # sandwich: the rows are weighted alike, their noise is not alike
        aw = a[:, idx] * w[:, None]
        cov = inv @ ((aw * var_j[joint][:, None]).T @ aw) @ inv
    cv, jack = np.zeros(k), np.zeros((k, len(idx)))
    if folds:
        jack = _solve_folds(g[None] - gk, r[None] - rk, np.sqrt(np.clip(np.diag(g), 0, None)))
        if w is w_cv:  # from the blocks' own sums: sum_k w (b - A x)^2 = b'Wb - 2 x'A'Wb + x'A'WA x
            bb = np.bincount(blk, weights=w * b * b, minlength=k)
            cv = bb - 2 * np.einsum("kp,kp->k", jack, rk) + np.einsum("kp,kpq,kq->k", jack, gk, jack)
        else:
            every = np.zeros((k, a.shape[1]))
            every[:, idx] = jack
            pred = np.take_along_axis(a @ every.T, blk[:, None], axis=1)[:, 0]  # each row by the fit without its block
            cv = np.bincount(blk, weights=w_cv * (b - pred) ** 2, minlength=k)
    return BlockFit(list(cols), x, cov, inv, res, var_j, cv, jack, a, idx, w)


def joint_variance(res, nv: int, dof: int) -> np.ndarray:
    """(nv,) residual variance of each joint, rows sample-major, on dof degrees of freedom."""
    r = res.reshape(-1, nv)
    # the residual's dof spread over the joints alike; einsum, as a column mean is slow on (N, 6)
    return np.maximum(np.einsum("ij,ij->j", r, r) * nv / dof, 1e-30)


def _solve_folds(gs, rs, d):
    """G_i^-1 r_i for every fold at once, columns scaled by d (the full Gram's); one fold at
    a time where that fails (a column that one fold does not see)."""
    d = np.where(d > 0, d, 1.0)
    try:
        x = np.linalg.solve(gs / np.outer(d, d), (rs / d)[..., None])[..., 0] / d
        if np.all(np.isfinite(x)):
            return x
    except np.linalg.LinAlgError:
        pass
    return np.stack([_solve_only(g, r) for g, r in zip(gs, rs)])


def _solve_only(g, r):
    """G^-1 r without the inverse (the folds need only the estimate)."""
    d = np.sqrt(np.clip(np.diag(g), 0, None))
    d[d == 0] = 1.0
    try:
        x = np.linalg.solve(g / np.outer(d, d), r / d) / d
        if np.all(np.isfinite(x)):
            return x
    except np.linalg.LinAlgError:
        pass
    return solve_normal(g, r)[0]


def jackknife_cov(jack: np.ndarray) -> np.ndarray:
    k = jack.shape[0]
    d = jack - jack.mean(0)
    return (k - 1) / k * d.T @ d


def inflate(cov: np.ndarray, floor: np.ndarray) -> np.ndarray:
    """cov with each variance raised to floor's where that is larger, correlations kept."""
    s = np.sqrt(np.maximum(1.0, np.diag(floor) / np.maximum(np.diag(cov), 1e-300)))
    return cov * np.outer(s, s)


@dataclass
class Choice:
    chosen: str
    table: list[dict] = field(default_factory=list)  # one row per candidate: name, cv, mass, admissible
    std_parts: dict = field(default_factory=dict)  # mass std of each part, kg


def fit_difference(design, *, weighting: str = "wls", inertia: str = "auto", physical: bool = True,
                   cond_limit: float = 300.0, nuisance: str = "auto", gain_terms=(), n_blocks: int = N_BLOCKS,
                   uncertainty: bool = True, calibrated: tuple[bool, bool] | None = None,
                   friction_change: float = FRICTION_CHANGE) -> tuple[Fit, Choice]:
    """TS on a DifferenceDesign: candidates fitted and scored, one chosen, the payload with
    its full covariance. gain_terms: (f, variance) pairs, the calibration's errors (an error e
    changes the measured torque difference by db_gain * f * e; where f has 2 nv entries, by
    db_gain * f[:nv] e + db_braking * f[nv:] e, Calibration.drive_terms).

    calibrated: the (offset, load) candidate a calibration chose, where the mass was known.
    Its torque-dependent term is kept (that term and a gain scale are nearly the same column
    where a joint only drives), and its offset setting is the choice: in a pair of unknown
    mass an offset also absorbs part of the payload's gravity torque, so the held-out score
    can prefer it while the mass moves by several standard errors. The other offset setting
    is still fitted and scored: where it is admissible its payload enters the model spread,
    and it is taken (with a warning) only where it lowers the held-out error by more than two
    standard errors and by OFFSET_SWITCH.
    friction_change: see the module docstring (0: leave that part out)."""
    if nuisance not in NUISANCE:
        raise ValueError(f"nuisance must be one of {', '.join(NUISANCE)}, not {nuisance!r}.")
    cands = NUISANCE[nuisance] or CANDIDATES
    if calibrated is not None and nuisance == "auto":
        cands = tuple(c for c in cands if c[1] == calibrated[1])
    n, nv, _ = design.y_pay.shape
    rhs = design.b.reshape(-1)
    joint = np.tile(np.arange(nv), n)
    blk = time_blocks(n, nv, n_blocks)
    warnings: list[str] = []

    # Common weights: the noise level of each joint from the simplest model's residual, so
    # that every candidate is scored on the same scale.
    base_a = np.concatenate([design.y_pay, design.friction], axis=-1).reshape(n * nv, -1)
    ones = np.ones(n * nv)
    x_base = solve_normal(base_a.T @ base_a, base_a.T @ rhs)[0]
    w_cv = 1.0 / joint_variance(rhs - base_a @ x_base, nv, max(len(rhs) - base_a.shape[1], 1))[joint]
    w = w_cv if weighting == "wls" else ones

    # One pool of columns [payload | friction | offset | torque-dependent, per seed], their
    # block Gram matrices formed once and extended; each candidate fits a subset of them.
    pool = np.concatenate([design.y_pay, design.friction, design.offset], axis=-1).reshape(n * nv, -1)
    grams = block_grams(pool, rhs, w, blk)
    nf, no = design.friction.shape[-1], design.offset.shape[-1]
    fric, offs = list(range(10, 10 + nf)), list(range(10 + nf, 10 + nf + no))
    load_cols: dict = {}

    def fit_one(offset, load, theta):
        nonlocal pool, grams
        nz = fric + (offs if offset else [])
        if load:
            if offset not in load_cols:
                new = design.load(theta).reshape(n * nv, -1)
                grams = extend_grams(grams, pool, new, rhs, w)
                load_cols[offset] = list(range(pool.shape[1], pool.shape[1] + new.shape[1]))
                pool = np.concatenate([pool, new], axis=1)
            nz = nz + load_cols[offset]
        every = FULL + nz
        cond_full = gram_cond(grams[0].sum(0)[np.ix_(every, every)])  # weighted: each joint counts by its noise
        wl: list[str] = []
        cols = choose_columns(cond_full, inertia, cond_limit, wl)
        f = block_fit(pool, rhs, w, w_cv, blk, joint, nv, cols, weighting, grams=grams, idx=list(cols) + nz)
        if inertia == "auto" and cols is FULL and not inertia_resolved(f.x, f.cov, wl):
            cols = MASS_COM
            f = block_fit(pool, rhs, w, w_cv, blk, joint, nv, cols, weighting, grams=grams, idx=list(cols) + nz)
        return f, cond_full, wl

    fits = {}
    first = {}  # the payload of each offset setting without the torque term seeds its columns
    for offset, load in sorted(cands, key=lambda c: c[1]):
        theta = None
        if load:
            if offset not in first:
                first[offset] = fit_one(offset, False, None)
            f0 = first[offset][0]
            theta = np.full(10, np.nan)
            theta[f0.cols] = f0.x[: len(f0.cols)]
        fits[(offset, load)] = fit_one(offset, load, theta)
        if not load:
            first[offset] = fits[(offset, load)]

    scores = {c: fits[c][0].cv for c in cands}
    best = min(cands, key=lambda c: scores[c].sum())
    se = {c: float(np.std(scores[c] - scores[best], ddof=1) * np.sqrt(len(scores[c]))) for c in cands}
    within = lambda c, m: scores[c].sum() <= scores[best].sum() + m * se[c]  # noqa: E731
    if calibrated is not None and tuple(calibrated) in cands:
        chosen = tuple(calibrated)
        ratio = scores[best].sum() / scores[chosen].sum()
        if not within(chosen, 2.0) and ratio < OFFSET_SWITCH:
            warnings.append(f"these runs need nuisance {candidate_name(*best)} where the calibration's pair needed "
                            f"{candidate_name(*chosen)} (held-out error {1 - ratio:.0%} lower with it); taken. A "
                            "current offset that changed between the runs does this.")
            chosen = best
    else:
        chosen = next(c for c in cands if within(c, 1.0))
    f, cond_full, wl = fits[chosen]
    warnings += wl
    m = len(f.cols)
    theta = f.x[:m]

    cov_ls = f.cov[:m, :m]
    cov_stat = inflate(cov_ls, jackknife_cov(f.jack)[:m, :m]) if uncertainty else cov_ls
    cov_model = np.zeros((m, m))
    admissible = [c for c in cands if within(c, 2.0) or c == chosen] if uncertainty else [chosen]
    for c in admissible:
        g = fits[c][0]
        common = [i for i, col in enumerate(f.cols) if col in g.cols]
        d = np.zeros(m)
        d[common] = g.x[[g.cols.index(f.cols[i]) for i in common]] - theta[common]
        cov_model += np.outer(d, d) / len(admissible)
    cov_cal = np.zeros((m, m))
    for fj, var in gain_terms:
        dx = f.moved(drive_error(fj, design.db_gain, design.db_braking).reshape(-1))[:m]
        cov_cal += var * np.outer(dx, dx)
    cov_fc = np.zeros((m, m))
    if uncertainty and friction_change > 0:
        dm = f.moved(design.friction_change_directions())[:m]  # (m, 2 nv): per unit share, each joint and run
        cov_fc = friction_change**2 * dm @ dm.T
    cov = cov_stat + cov_model + cov_cal + cov_fc

    params, full_cov, shift = finish(theta, cov, f.cols, physical, warnings, metric=cov_stat + cov_model)
    residual_std = np.sqrt(f.var_j)
    fit = Fit(params, full_cov, list(f.cols), cond_full, f.x[m:], residual_std, n * nv, shift, warnings,
              residual=f.residual.reshape(n, nv))
    table = [{"nuisance": candidate_name(*c), "cv_score": float(scores[c].sum() / len(rhs)),
              "mass_kg": float(fits[c][0].x[0]), "admissible": c in admissible, "chosen": c == chosen}
             for c in cands]
    parts = {"least_squares": float(np.sqrt(cov_ls[0, 0])), "statistical": float(np.sqrt(cov_stat[0, 0])),
             "model": float(np.sqrt(cov_model[0, 0])), "calibration": float(np.sqrt(cov_cal[0, 0])),
             "friction_change": float(np.sqrt(cov_fc[0, 0]))}
    return fit, Choice(candidate_name(*chosen), table, parts)


__all__ = ["CANDIDATES", "Choice", "FRICTION_CHANGE", "NUISANCE", "OFFSET_SWITCH", "block_fit", "block_grams",
           "candidate_name", "extend_grams", "fit_difference", "inflate", "jackknife_cov"]
