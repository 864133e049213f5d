"""Rigid-body dynamics on Pinocchio, vectorised over whole trajectories.

Arrays of samples are (N, nv). Regressors are (N, nv, p): stack them to (N*nv, p) with
`stack` for least squares. Pinocchio's regressor excludes the armature (reflected rotor
inertia) that its rnea includes; `armature_regressor` supplies those columns.
"""

from __future__ import annotations

import os
import tempfile

import numpy as np
import pinocchio as pin

from payloadid.dynamics.params import transform_matrix
from payloadid.errors import PayloadIDError
from payloadid.robots.spec import Link, RobotSpec


def build_pinocchio(spec: RobotSpec, payload: Link | None = None) -> pin.Model:
    """Pinocchio model of spec from its MJCF text (the same text the MuJoCo twin loads)."""
    fd, path = tempfile.mkstemp(suffix=".xml")
    try:
        with os.fdopen(fd, "w") as f:
            f.write(spec.to_mjcf(payload=payload))
        return pin.buildModelFromMJCF(path)
    finally:
        os.unlink(path)


def stack(y: np.ndarray) -> np.ndarray:
    """(N, nv, p) -> (N*nv, p), sample-major (rows of sample 0 first)."""
    return y.reshape(-1, y.shape[-1])


def _as2d(x, nv: int, what: str) -> np.ndarray:
    x = np.asarray(x, float)
    if x.ndim == 1:
        x = x[None, :]
    if x.ndim != 2 or x.shape[1] != nv:
        raise PayloadIDError(f"{what}: expected shape (N, {nv}), got {x.shape}.")
    return x


class Dynamics:
    """Inverse dynamics and regressors of one robot; Pinocchio data is allocated once."""

    def __init__(self, spec: RobotSpec, payload: Link | None = None):
        self.spec, self.payload = spec, payload
        self.model = build_pinocchio(spec, payload)
        self.data = self.model.createData()
        self.nv = self.model.nv
        self.flange_id = self.model.getFrameId("flange")
        self.armature = np.array(self.model.armature)
        # Payload parameters in the flange frame -> parameters of the last body (its joint frame).
        f = self.model.frames[self.flange_id].placement
        self._flange_map = transform_matrix(f.rotation, f.translation)
        self._link_parameters = self.link_parameters()

    # ---- parameters ---------------------------------------------------------------
    def link_parameters(self) -> np.ndarray:
        """Nominal link parameters, 10 per moving body, joint order: (10*nv,)."""
        return np.concatenate([self.model.inertias[i].toDynamicParameters() for i in range(1, self.model.njoints)])

    @property
    def flange_map(self) -> np.ndarray:
        """10x10 matrix: flange-frame payload parameters -> last-body parameters."""
        return self._flange_map

    # ---- dynamics -----------------------------------------------------------------
    def rnea(self, q, qd, qdd) -> np.ndarray:
        """Joint torques (N, nv), armature included."""
        q, qd, qdd = (_as2d(x, self.nv, n) for x, n in ((q, "q"), (qd, "qd"), (qdd, "qdd")))
        out = np.empty_like(q)
        m, d = self.model, self.data
        for k in range(q.shape[0]):
            out[k] = pin.rnea(m, d, q[k], qd[k], qdd[k])
        return out

    def regressor(self, q, qd, qdd) -> np.ndarray:
        """Full link regressor (N, nv, 10*nv): regressor @ link_parameters == rnea - armature*qdd."""
        q, qd, qdd = (_as2d(x, self.nv, n) for x, n in ((q, "q"), (qd, "qd"), (qdd, "qdd")))
        out = np.empty((q.shape[0], self.nv, 10 * self.nv))
        m, d = self.model, self.data
        for k in range(q.shape[0]):
            out[k] = pin.computeJointTorqueRegressor(m, d, q[k], qd[k], qdd[k])
        return out

    def payload_regressor(self, q, qd, qdd) -> np.ndarray:
        """Regressor (N, nv, 10) of a rigid payload whose parameters are given in the flange frame."""
        return self._payload_pass(q, qd, qdd, False)[1]

    def rnea_and_payload_regressor(self, q, qd, qdd) -> tuple[np.ndarray, np.ndarray]:
        """(rnea (N, nv), payload_regressor (N, nv, 10)) from one regressor pass: the torque is
        the full regressor times the link parameters, plus the armature's part."""
        return self._payload_pass(q, qd, qdd, True)

    def _payload_pass(self, q, qd, qdd, with_torque: bool):
        q, qd, qdd = (_as2d(x, self.nv, n) for x, n in ((q, "q"), (qd, "qd"), (qdd, "qdd")))
        n, nv = q.shape
        m, d = self.model, self.data
        full = np.empty((n, nv, 10 * nv))
        for k in range(n):
            full[k] = pin.computeJointTorqueRegressor(m, d, q[k], qd[k], qdd[k])
        tau = None
        if with_torque:
            tau = (full.reshape(n * nv, -1) @ self._link_parameters).reshape(n, nv) + self.armature * qdd
        return tau, full[:, :, -10:] @ self._flange_map

    def armature_regressor(self, qdd) -> np.ndarray:
        """(N, nv, nv): column j is qdd_j on joint j (rotor inertia reflected through the gear)."""
        qdd = _as2d(qdd, self.nv, "qdd")
        out = np.zeros((qdd.shape[0], self.nv, self.nv))
        idx = np.arange(self.nv)
        out[:, idx, idx] = qdd
        return out

    def friction_regressor(self, qd, coulomb_width: float = 0.0) -> np.ndarray:
        """(N, nv, 3*nv): per joint [Coulomb sign(qd), viscous qd, constant offset].

        coulomb_width > 0 replaces sign(qd) by tanh(qd / width), which tolerates noise near
        zero velocity.
        """
        qd = _as2d(qd, self.nv, "qd")
        s = np.sign(qd) if coulomb_width <= 0 else np.tanh(qd / coulomb_width)
        out = np.zeros((qd.shape[0], self.nv, 3 * self.nv))
        idx = np.arange(self.nv)
        out[:, idx, 3 * idx] = s
        out[:, idx, 3 * idx + 1] = qd
        out[:, idx, 3 * idx + 2] = 1.0
        return out

    def flange_pose(self, q) -> pin.SE3:
        pin.framesForwardKinematics(self.model, self.data, np.asarray(q, float))
        return self.data.oMf[self.flange_id].copy()
