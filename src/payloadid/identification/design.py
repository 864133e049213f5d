"""Regression rows shared by the estimators: the torque-difference (TS) design and the
whole-robot base-parameter design (GP, PD)."""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from payloadid.dynamics.base import BaseParameters, base_parameters, full_regressor
from payloadid.dynamics.model import Dynamics
from payloadid.robots.loader import resolve_robot
from payloadid.robots.spec import RobotSpec
from payloadid.signal.prepare import Motion

COULOMB_WIDTH = 0.02  # rad/s: tanh instead of sign, so noise near zero velocity does not flip it


def as_spec(robot) -> RobotSpec:
    return robot if isinstance(robot, RobotSpec) else resolve_robot(robot)


@lru_cache(maxsize=8)
def dynamics_for(spec: RobotSpec) -> Dynamics:
    return Dynamics(spec)


@lru_cache(maxsize=8)
def base_for(spec: RobotSpec) -> BaseParameters:
    """Structural base parameters of [links | armature | friction] (from random states)."""
    return base_parameters(dynamics_for(spec), n_samples=400, seed=0, with_armature=True, with_friction=True)


def difference_design(dyn: Dynamics, u: Motion, lo: Motion, gains, friction: bool = True,
                      tracking_correction: bool = True, load_friction: bool = True):
    """TS rows: tau_L - tau_U = Y_payload(x_L) theta + friction difference.

    Friction difference: per joint Coulomb, viscous and offset terms (the joints warm between
    runs, so these change), and with load_friction a term that grows with the joint torque,
    c_j (|tau_L| sign(qd_L) - |tau_U| sign(qd_U)): harmonic drives lose more to friction the
    more torque they carry, and a drive that is less efficient when it brakes than when it
    drives has exactly this signature, so it would otherwise pass for payload.

    With tracking_correction the nominal model's torque difference between the two actual
    motions is subtracted: the loaded arm tracks slightly differently, and that change
    in the arm's own torque is not the payload's.
    Returns y_pay (N, nv, 10), y_nuis (N, nv, k), b (N, nv).
    """
    b = lo.torque(gains) - u.torque(gains)
    if tracking_correction:
        b = b - (dyn.rnea(lo.q, lo.qd, lo.qdd) - dyn.rnea(u.q, u.qd, u.qdd))
    y_pay = dyn.payload_regressor(lo.q, lo.qd, lo.qdd)
    y_nuis = friction_columns(dyn, lo.qd) if friction else np.zeros(b.shape + (0,))
    if friction and load_friction:
        y_nuis = np.concatenate([y_nuis, load_friction_columns(u, lo, gains)], axis=-1)
    return y_pay, y_nuis, b


def torque_friction(tau, qd) -> np.ndarray:
    """(N, nv, nv): joint j's torque-dependent friction column |tau_j| sign(qd_j) on row j."""
    col = np.abs(tau) * np.tanh(qd / COULOMB_WIDTH)  # (N, nv)
    nv = col.shape[1]
    out = np.zeros(col.shape + (nv,))
    out[:, np.arange(nv), np.arange(nv)] = col
    return out


def load_friction_columns(u: Motion, lo: Motion, gains) -> np.ndarray:
    """(N, nv, nv): the torque-dependent friction, loaded minus unloaded, from the measured torque."""
    return torque_friction(lo.torque(gains), lo.qd) - torque_friction(u.torque(gains), u.qd)


def friction_columns(dyn: Dynamics, qd) -> np.ndarray:
    return dyn.friction_regressor(qd, COULOMB_WIDTH)


def base_design(spec: RobotSpec, m: Motion):
    """Base-parameter rows of the whole robot: (N*nv, r) regressor."""
    dyn = dynamics_for(spec)
    bp = base_for(spec)
    w = full_regressor(dyn, m.q, m.qd, m.qdd, with_armature=True, with_friction=False)
    w = np.concatenate([w, friction_columns(dyn, m.qd)], axis=-1)
    return bp.reduce(w).reshape(-1, bp.rank), bp


def payload_to_base(spec: RobotSpec) -> np.ndarray:
    """(r, 10): how flange-frame payload parameters change the base parameters (a payload's
    mass is regrouped into several of them)."""
    dyn = dynamics_for(spec)
    bp = base_for(spec)
    nv = dyn.nv
    last = slice(10 * (nv - 1), 10 * nv)
    return bp.K[:, last] @ dyn.flange_map


def reference_vector(spec: RobotSpec, reference: RobotSpec | None = None) -> np.ndarray:
    """Standard parameters [links | armature | friction = 0] of the reference robot."""
    ref = dynamics_for(reference or spec)
    return np.concatenate([ref.link_parameters(), ref.armature, np.zeros(3 * ref.nv)])


def rigid_rows(spec: RobotSpec) -> np.ndarray:
    """Base parameters that do not involve friction columns (those the payload can change)."""
    bp = base_for(spec)
    nv = dynamics_for(spec).nv
    fric = bp.K[:, 11 * nv:]
    return np.flatnonzero(np.abs(fric).sum(axis=1) < 1e-9)
