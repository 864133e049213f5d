"""The Cramer-Rao bound: the smallest covariance any unbiased estimator of the payload can
reach from a run pair, given the sensor noise. For the benchmarks on the twin, where the
noise is known; it uses the twin's noise-free target motion, not the identifier's inputs."""

from __future__ import annotations

import numpy as np

from payloadid.identification.design import as_spec, coulomb_rate, dynamics_for, friction_columns, torque_friction
from payloadid.identification.solve import FULL
from payloadid.recording.record import Recording


def crlb_difference(robot, loaded: Recording, current_std, torque_per_amp, cols=FULL, friction: bool = True,
                    runs: int = 2, unloaded: Recording | None = None, ar1=0.0) -> np.ndarray:
    """Bound on the covariance of the payload parameters `cols` from the difference of
    `runs` runs (2: loaded minus unloaded, each with Gaussian current noise of current_std A
    per joint, AR(1) in time with lag-1 autocorrelation ar1 per joint at the log rate),
    friction-difference terms as nuisance parameters. With the unloaded run given, TS's
    torque-dependent friction terms are nuisance parameters too (built from the commanded
    currents). Every logged sample counts (the bound ignores dropped samples)."""
    spec = as_spec(robot)
    dyn = dynamics_for(spec)
    q, qd, qdd = loaded["q_target"], loaded["qd_target"], loaded["qdd_target"]
    y = dyn.payload_regressor(q, qd, qdd)[:, :, cols]
    if friction:
        y = np.concatenate([y, friction_columns(dyn, qd), coulomb_rate(qd, qdd)], axis=-1)  # TS's friction block
        if unloaded is not None:  # TS's torque-dependent block, from the noise-free commanded currents
            k = np.asarray(torque_per_amp, float)
            t = loaded.t
            src = "control_current" if "control_current" in unloaded.signals else "current"
            tau_u = np.column_stack([np.interp(t, unloaded.t, unloaded[src][:, j]) for j in range(spec.dof)]) * k
            qd_u = np.column_stack([np.interp(t, unloaded.t, unloaded["qd_target"][:, j]) for j in range(spec.dof)])
            tau_l = loaded["control_current" if "control_current" in loaded.signals else "current"] * k
            y = np.concatenate([y, torque_friction(tau_l, qd), -torque_friction(tau_u, qd_u)], axis=-1)
    sigma2 = runs * (np.broadcast_to(np.asarray(current_std, float), (spec.dof,)) * torque_per_amp) ** 2
    rho = np.broadcast_to(np.asarray(ar1, float), (spec.dof,))
    # exact Gaussian AR(1) likelihood: rows whitened by y_t - rho y_(t-1) (the first scaled,
    # Prais-Winsten), innovations of variance sigma^2 (1 - rho^2)
    z = np.empty_like(y)
    z[1:] = y[1:] - rho[None, :, None] * y[:-1]
    z[0] = y[0] * np.sqrt(1 - rho**2)[:, None]
    info = np.einsum("nji,j,njk->ik", z, 1.0 / (sigma2 * (1 - rho**2)), z)
    return np.linalg.pinv(info)[: len(cols), : len(cols)]


def twin_noise(twin_config: dict, dof: int) -> tuple[np.ndarray, np.ndarray]:
    """Current noise of a twin recording while the joints move, per joint: (std A, lag-1
    autocorrelation at the log rate). The std holds the uniform quantisation's share."""
    c = twin_config
    rest = (np.full(dof, float(c.get("current_noise", 0.0))) if c.get("noise_rest") is None
            else np.asarray(c["noise_rest"], float))
    moving = rest if c.get("noise_moving") is None else np.asarray(c["noise_moving"], float)
    qz = float(c.get("current_quantum", 0.0) or 0.0)
    rho = (np.full(dof, float(c.get("noise_ar1", 0.0))) if c.get("noise_ar1_joints") is None
           else np.asarray(c["noise_ar1_joints"], float))
    return np.sqrt(moving**2 + qz**2 / 12), rho
