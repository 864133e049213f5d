"""Whole-robot base-parameter identification on one run, and the step from a change of
base parameters to the payload that caused it (shared by GP and PD)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from payloadid.identification.choice import block_fit, inflate, jackknife_cov
from payloadid.identification.design import base_design, payload_to_base, rigid_rows, torque_friction
from payloadid.identification.solve import (
    Fit, _lstsq, add_known_errors, choose_and_solve, equilibrated_cond, finish, time_blocks,
)
from payloadid.robots.spec import RobotSpec
from payloadid.signal.prepare import Motion, braking_part, drive_error


@dataclass
class BaseFit:
    beta: np.ndarray  # (r,) base parameters [links | armature | friction]
    cov: np.ndarray  # (r, r), raised to the jackknife's where that is larger
    residual_std: np.ndarray  # per joint, N.m
    cond: float  # equilibrated condition number of the base regressor
    sens: list = field(default_factory=list)  # d beta per calibration error term (see Calibration.scale_terms)
    cov_ls: np.ndarray | None = None  # (r, r) the least-squares covariance (weights the payload's solve)


def identify_base(spec: RobotSpec, m: Motion, gains, weighting: str = "wls", scale_terms=(),
                  load_friction: bool = True, braking=None) -> BaseFit:
    """beta: [base parameters (r) | per-joint torque-dependent friction (nv) if load_friction].
    scale_terms: (f, variance) pairs of the calibration (Calibration.drive_terms); their d beta
    go into `sens`. braking: the calibration's braking ratios (signal.prepare.drive_torque)."""
    w, bp = base_design(spec, m)
    n, nv = m.q.shape
    tau2 = m.torque(gains, braking)  # (N, nv)
    tau_br = braking_part(m.current, m.qd, tau2)
    tau = tau2.reshape(-1)
    joint = np.tile(np.arange(nv), n)
    x, inv, res = _lstsq(w, tau, np.ones_like(tau))
    if load_friction:  # the same term as TS (see design.DifferenceDesign), built from the fitted model's torque
        model = (w @ x).reshape(n, nv)  # not the measured one: that would put its noise in a column
        w = np.concatenate([w, torque_friction(model, m.qd).reshape(-1, nv)], axis=1)
        x, inv, res = _lstsq(w, tau, np.ones_like(tau))
    dof = max(len(tau) - w.shape[1], 1)
    var = np.maximum(np.array([np.mean(res[joint == j] ** 2) for j in range(nv)]) * len(tau) / dof, 1e-30)
    wt = 1.0 / var[joint] if weighting == "wls" else np.ones_like(tau)
    # the final solve with delete-one-time-block estimates: the stated covariance is raised to
    # the jackknife's where that is larger (residuals correlated in time, model errors)
    blk = time_blocks(n, nv)
    f = block_fit(w, tau, wt, wt, blk, joint, nv, [], weighting)
    x, inv = f.x, f.inv
    cov = inflate(f.cov, jackknife_cov(f.jack))
    sens = [inv @ ((w * wt[:, None]).T @ drive_error(fj, tau2, tau_br).reshape(-1)) for fj, _ in scale_terms]
    return BaseFit(x, cov, np.sqrt(var), equilibrated_cond(w), sens, f.cov)


def payload_from_delta(spec: RobotSpec, delta: np.ndarray, cov: np.ndarray, *, inertia: str = "auto",
                       physical: bool = True, cond_limit: float = 300.0, residual_std=None,
                       delta_uncertainty=(), cov_weight: np.ndarray | None = None) -> Fit:
    """Payload parameters from a change of base parameters: generalised least squares on
    the rows that a payload can change (friction rows excluded), delta = M theta.
    delta_uncertainty: (d delta, variance) pairs of errors shared by every row (calibrated
    gain scales); their effect on the payload is added to its covariance. cov_weight: the
    covariance that weights the rows (default cov); cov is then what the estimate's
    covariance is computed from (e.g. raised by a jackknife that should not reweight)."""
    rows = rigid_rows(spec)
    mm = payload_to_base(spec)[rows]
    d = delta[rows]
    c = (cov if cov_weight is None else cov_weight)[np.ix_(rows, rows)]
    c_true = cov[np.ix_(rows, rows)]
    # whitening by the symmetric inverse square root (tolerates a near-singular covariance)
    ev, vec = np.linalg.eigh(0.5 * (c + c.T))
    keep = ev > ev.max() * 1e-14
    wh = (vec[:, keep] / np.sqrt(ev[keep])).T
    a_full, b = wh @ mm, wh @ d
    cond_full = equilibrated_cond(a_full)
    warnings: list[str] = []

    def solve(cols):
        x, inv, res = _lstsq(a_full[:, cols], b, np.ones_like(b))
        chi2 = float(res @ res / max(len(b) - len(cols), 1))
        a = a_full[:, cols]
        # the solve's covariance from the delta's own (sandwich; equals inv when cov_weight is cov)
        cov_x = inv @ a.T @ (wh @ c_true @ wh.T) @ a @ inv
        cov_s = cov_x * max(1.0, chi2)  # inflate when the change is not payload-shaped
        cov_x = add_known_errors(cov_s, inv, a_full[:, cols].T, [(wh @ dd[rows], var) for dd, var in delta_uncertainty])
        return x, cov_s, chi2, cov_x  # the Wald test of the inertia sees the data's own covariance

    cols, (x, cov_s, chi2, cov_t) = choose_and_solve(solve, cond_full, inertia, cond_limit, warnings)
    if chi2 > 4.0 and np.sqrt(cov_t[0, 0]) > 0.005 * abs(x[0]):
        warnings.append(f"the change of base parameters is not explained by a payload alone (chi-square per degree "
                        f"of freedom {chi2:.1f}); the arm's own model changed between the runs.")
    params, full_cov, shift = finish(x, cov_t, cols, physical, warnings, metric=cov_s)
    rs = np.zeros(0) if residual_std is None else np.asarray(residual_std)
    return Fit(params, full_cov, list(cols), cond_full, np.zeros(0), rs, len(b), shift, warnings)
