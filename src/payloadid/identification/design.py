"""Regression rows shared by the estimators: the torque-difference (TS) design and the
whole-robot base-parameter design (GP, PD)."""

from __future__ import annotations

import threading
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from payloadid.dynamics.base import BaseParameters, base_parameters, full_regressor
from payloadid.dynamics.model import Dynamics
from payloadid.robots.loader import resolve_robot
from payloadid.robots.spec import RobotSpec
from payloadid.signal.prepare import Motion, brakes

COULOMB_WIDTH = 0.02  # rad/s: tanh instead of sign, so noise near zero velocity does not flip it


def as_spec(robot) -> RobotSpec:
    return robot if isinstance(robot, RobotSpec) else resolve_robot(robot)


_local = threading.local()


def dynamics_for(spec: RobotSpec) -> Dynamics:
    """One Dynamics per robot and thread: its Pinocchio data is scratch space, so callers on
    different threads (the monitor's estimator, a server) must not share it."""
    cache = getattr(_local, "dynamics", None)
    if cache is None:
        cache = _local.dynamics = {}
    if spec not in cache:
        if len(cache) >= 8:
            cache.pop(next(iter(cache)))
        cache[spec] = Dynamics(spec)
    return cache[spec]


@lru_cache(maxsize=8)
def base_for(spec: RobotSpec) -> BaseParameters:
    """Structural base parameters of [links | armature | friction] (from random states)."""
    return base_parameters(dynamics_for(spec), n_samples=400, seed=0, with_armature=True, with_friction=True)


@dataclass
class DifferenceDesign:
    """TS rows of one aligned pair: tau_L - tau_U = Y_payload(x_L) theta + friction difference.

    Nuisance blocks, each (N, nv, k), chosen per fit (see identification.choice):
    - friction: per joint Coulomb and viscous difference (the joints warm between runs), and
      the Coulomb difference's rate (coulomb_rate: the controller meets a friction change
      with its own lag, so it reaches the current late near each reversal);
    - offset: a constant per joint (a current-sensor offset that differs between runs). It
      can also absorb the payload's gravity torque where that is nearly constant along the
      trajectory, so it is not used unless the data asks for it;
    - load: c_j |tau_L| sign(qd_L) - c'_j |tau_U| sign(qd_U): harmonic drives lose more to
      friction the more torque they carry (and less as they warm, so c and c' may differ), and
      a drive less efficient when it brakes than when it drives has exactly this signature.
      The torques in it are the model's along the measured
      motion (nominal arm plus the payload estimate), never the measured current: a column
      built from the right-hand side would absorb it (errors in variables).

    With tracking_correction the nominal model's torque difference between the two actual
    motions is subtracted: the loaded arm tracks slightly differently, and that change in the
    arm's own torque is not the payload's.
    """
    b: np.ndarray  # (N, nv) N.m
    y_pay: np.ndarray  # (N, nv, 10)
    friction: np.ndarray  # (N, nv, 2 nv)
    offset: np.ndarray  # (N, nv, nv)
    tau_u: np.ndarray  # (N, nv) the nominal model's torque along the unloaded motion
    tau_l: np.ndarray  # (N, nv) ... along the loaded motion, without the payload
    qd_u: np.ndarray
    qd_l: np.ndarray
    db_gain: np.ndarray  # (N, nv) the measured torque difference (what a gain scale error multiplies)
    torque_u: np.ndarray  # (N, nv) the measured (smoothed) torque of each run: only the direction
    torque_l: np.ndarray  # of an error in the stated std (friction_change_directions), never a column
    db_braking: np.ndarray  # (N, nv) the part of db_gain where the current brakes (what a braking ratio multiplies)
    brakes: np.ndarray  # (2, N, nv) bool: where the current brakes in the unloaded and in the loaded run

    def load(self, theta: np.ndarray) -> np.ndarray:
        """(N, nv, 2 nv) torque-dependent friction columns for a payload estimate theta (10,):
        |tau_L| sign(qd_L) and |tau_U| sign(qd_U) with coefficients of their own, so that the
        term may change between the runs (it falls as the joints warm)."""
        th = np.where(np.isnan(theta), 0.0, theta)
        return np.concatenate([torque_friction(self.tau_l + self.y_pay @ th, self.qd_l),
                               -torque_friction(self.tau_u, self.qd_u)], axis=-1)

    def friction_change_directions(self) -> np.ndarray:
        """(N nv, 2 nv): how a change of each run's torque-dependent friction share moves the
        torque difference, per joint and run: |tau| sign(qd) of that run's measured torque,
        friction included (what a drive's losses follow). For the stated std only."""
        n, nv = self.b.shape
        return np.concatenate([torque_friction(self.torque_l, self.qd_l), torque_friction(self.torque_u, self.qd_u)],
                              axis=-1).reshape(n * nv, -1)

    def nuisance(self, offset: bool, load: bool, theta=None) -> np.ndarray:
        blocks = [self.friction] + ([self.offset] if offset else []) + ([self.load(theta)] if load else [])
        return np.concatenate(blocks, axis=-1)


def difference_design(dyn: Dynamics, u: Motion, lo: Motion, gains, tracking_correction: bool = True,
                      braking=None) -> DifferenceDesign:
    """braking: the drive's braking ratio per joint (a calibration's; None: 1), see drive_torque."""
    tau_u, tau_l, y_pay = motion_torques(dyn, u, lo)
    meas_u, meas_l = u.torque(gains, braking), lo.torque(gains, braking)
    db = meas_l - meas_u
    braking_rows = np.stack([brakes(u.current, u.qd), brakes(lo.current, lo.qd)])
    db_br = np.where(braking_rows[1], meas_l, 0.0) - np.where(braking_rows[0], meas_u, 0.0)
    b = db - (tau_l - tau_u) if tracking_correction else db
    fr = friction_columns(dyn, lo.qd)  # [Coulomb, viscous, offset] per joint
    nv = dyn.nv
    cv = np.concatenate([3 * np.arange(nv)[:, None], 3 * np.arange(nv)[:, None] + 1], axis=1).reshape(-1)
    friction = np.concatenate([fr[:, :, cv], coulomb_rate(lo.qd, lo.qdd)], axis=-1)
    return DifferenceDesign(b, y_pay, friction, fr[:, :, 3 * np.arange(nv) + 2],
                            tau_u, tau_l, u.qd, lo.qd, db, meas_u, meas_l, db_br, braking_rows)


def motion_torques(dyn: Dynamics, u: Motion, lo: Motion) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(tau_u, tau_l, y_pay): the nominal arm's torque (N, nv) along the unloaded and along the
    loaded motion, and the payload regressor (N, nv, 10) along the loaded one. tau_l - tau_u
    is the arm's own torque change between the two motions (the loaded arm tracks a little
    differently, by more the heavier the payload): what a measured torque difference loses
    before it is the payload's (the tracking correction)."""
    tau_u = dyn.rnea(u.q, u.qd, u.qdd)
    tau_l, y_pay = dyn.rnea_and_payload_regressor(lo.q, lo.qd, lo.qdd)
    return tau_u, tau_l, y_pay


def torque_friction(tau, qd) -> np.ndarray:
    """(N, nv, nv): joint j's torque-dependent friction column |tau_j| sign(qd_j) on row j."""
    col = np.abs(tau) * np.tanh(qd / COULOMB_WIDTH)  # (N, nv)
    nv = col.shape[1]
    out = np.zeros(col.shape + (nv,))
    out[:, np.arange(nv), np.arange(nv)] = col
    return out


def friction_columns(dyn: Dynamics, qd) -> np.ndarray:
    return dyn.friction_regressor(qd, COULOMB_WIDTH)


def coulomb_rate(qd, qdd) -> np.ndarray:
    """(N, nv, nv): joint j's d/dt tanh(qd_j / COULOMB_WIDTH) on row j. A Coulomb change that
    reaches the current d seconds late is c (s - d s') to first order: the current follows the
    joint's friction through the controller, which meets a change of it with its own lag (the
    twin's PD loop, a real arm's drive). Nonzero only near a reversal, so it does not trade
    with the payload's torque; on the model-mismatch suite it takes the warming between runs'
    bias at the lightest UR10e payload from -0.56 to -0.47 % (docs/BENCHMARKS.md, "The
    Coulomb change's rate")."""
    qd, qdd = np.atleast_2d(qd), np.atleast_2d(qdd)
    col = qdd * (1.0 - np.tanh(qd / COULOMB_WIDTH) ** 2) / COULOMB_WIDTH  # sech^2, without cosh's overflow
    nv = col.shape[1]
    out = np.zeros(col.shape + (nv,))
    out[:, np.arange(nv), np.arange(nv)] = col
    return out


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


# How well a description's link parameters are known (1 sd), each as a share of its own link's
# scale of it (reference_variance): a catalog's published masses and centres of mass come
# from CAD; an approximate description (inertias a maker does not publish, URDF estimates)
# is known less well. The same two classes as the drive's prior (calibration.RATIO_PRIOR)
LINK_PRIOR = {"published": 0.10, "approximate": 0.25}


def reference_variance(spec: RobotSpec, reference: RobotSpec | None = None) -> np.ndarray:
    """(p,) the variance of each standard parameter of reference_vector: a link of mass m whose
    mass lies at an RMS distance l from its frame's origin (l^2 = trace(I) / 2m, I about that
    origin) has its mass known to LINK_PRIOR of m, each first moment to LINK_PRIOR of m l (its
    centre of mass to LINK_PRIOR of l), each inertia element to LINK_PRIOR of m l^2; each
    armature to LINK_PRIOR of itself; friction is not compared (0). GP's payload, a change
    from that description, carries them (a twin's links 3 % off read the seed-2 loads 50 g
    off with a stated std that covered none, docs/IDENTIFICATION.md)."""
    ref = reference or spec
    dyn = dynamics_for(ref)
    share = LINK_PRIOR["approximate" if ref.approximate else "published"]
    links = dyn.link_parameters().reshape(dyn.nv, 10)  # m, m c (3), Ixx, Ixy, Iyy, Ixz, Iyz, Izz
    m = links[:, 0]
    l2 = np.divide(links[:, 4] + links[:, 6] + links[:, 9], 2.0 * m, out=np.zeros_like(m), where=m > 0)
    sd = np.column_stack([m, np.repeat((m * np.sqrt(l2))[:, None], 3, 1), np.repeat((m * l2)[:, None], 6, 1)])
    return np.concatenate([(share * sd.ravel()) ** 2, (share * dyn.armature) ** 2, np.zeros(3 * dyn.nv)])


def rigid_rows(spec: RobotSpec) -> np.ndarray:
    """Base parameters that do not involve friction columns (those the payload can change)."""
    bp = base_for(spec)
    nv = dynamics_for(spec).nv
    fric = bp.K[:, 11 * nv:]
    return np.flatnonzero(np.abs(fric).sum(axis=1) < 1e-9)
