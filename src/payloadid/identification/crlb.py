"""The Cramer-Rao bound: the smallest covariance any unbiased estimator of the payload can
reach from a run pair, given the sensor noise. For the benchmarks on the twin, where the
noise is known; it uses the twin's noise-free target motion, not the identifier's inputs."""

from __future__ import annotations

import numpy as np

from payloadid.identification.design import as_spec, dynamics_for, friction_columns, torque_friction
from payloadid.identification.solve import FULL
from payloadid.recording.record import Recording


def crlb_difference(robot, loaded: Recording, current_std, torque_per_amp, cols=FULL, friction: bool = True,
                    runs: int = 2, unloaded: Recording | None = None) -> np.ndarray:
    """Bound on the covariance of the payload parameters `cols` from the difference of
    `runs` runs (2: loaded minus unloaded, each with white current noise of current_std A
    per joint), friction-difference terms as nuisance parameters. With the unloaded run
    given, TS's torque-dependent friction terms are nuisance parameters too (built from the
    commanded currents). Every logged sample counts (the bound ignores dropped samples)."""
    spec = as_spec(robot)
    dyn = dynamics_for(spec)
    q, qd, qdd = loaded["q_target"], loaded["qd_target"], loaded["qdd_target"]
    y = dyn.payload_regressor(q, qd, qdd)[:, :, cols]
    if friction:
        y = np.concatenate([y, friction_columns(dyn, qd)], axis=-1)
        if unloaded is not None:  # TS's torque-dependent block, from the noise-free commanded currents
            k = np.asarray(torque_per_amp, float)
            t = loaded.t
            src = "control_current" if "control_current" in unloaded.signals else "current"
            tau_u = np.column_stack([np.interp(t, unloaded.t, unloaded[src][:, j]) for j in range(spec.dof)]) * k
            qd_u = np.column_stack([np.interp(t, unloaded.t, unloaded["qd_target"][:, j]) for j in range(spec.dof)])
            tau_l = loaded["control_current" if "control_current" in loaded.signals else "current"] * k
            y = np.concatenate([y, torque_friction(tau_l, qd), -torque_friction(tau_u, qd_u)], axis=-1)
    sigma2 = runs * (np.broadcast_to(np.asarray(current_std, float), (spec.dof,)) * torque_per_amp) ** 2
    info = np.einsum("nji,j,njk->ik", y, 1.0 / sigma2, y)
    return np.linalg.pinv(info)[: len(cols), : len(cols)]


def twin_current_std(twin_config: dict) -> float:
    """Current noise std of a twin recording: white noise plus uniform quantisation."""
    s = float(twin_config.get("current_noise", 0.0))
    qz = float(twin_config.get("current_quantum", 0.0))
    return float(np.sqrt(s**2 + qz**2 / 12))
