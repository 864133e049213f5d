"""Inertial parameters: the 10-vector, (mass, COM, inertia about COM), and physical consistency.

The 10-vector follows Pinocchio's Inertia.toDynamicParameters() order, about the body
frame's origin: [m, mcx, mcy, mcz, Ixx, Ixy, Iyy, Ixz, Iyz, Izz].
"""

from __future__ import annotations

import numpy as np

from payloadid.errors import PayloadIDError

NAMES = ("m", "mcx", "mcy", "mcz", "Ixx", "Ixy", "Iyy", "Ixz", "Iyz", "Izz")


def skew(v) -> np.ndarray:
    x, y, z = v
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def sym_to_vec(i: np.ndarray) -> np.ndarray:
    """3x3 symmetric -> (Ixx, Ixy, Iyy, Ixz, Iyz, Izz)."""
    return np.array([i[0, 0], i[0, 1], i[1, 1], i[0, 2], i[1, 2], i[2, 2]])


def vec_to_sym(v) -> np.ndarray:
    ixx, ixy, iyy, ixz, iyz, izz = v
    return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])


def to_vector(mass: float, com, inertia_com) -> np.ndarray:
    """(mass, COM, 3x3 inertia about the COM) -> 10-vector about the frame origin."""
    c = np.asarray(com, float)
    i_c = np.asarray(inertia_com, float)
    if i_c.shape == (6,):
        i_c = vec_to_sym(i_c)
    i_o = i_c - mass * skew(c) @ skew(c)  # parallel-axis theorem
    return np.concatenate([[mass], mass * c, sym_to_vec(i_o)])


def from_vector(p, what: str = "parameters") -> tuple[float, np.ndarray, np.ndarray]:
    """10-vector -> (mass, COM, 3x3 inertia about the COM); the mass must be positive."""
    p = np.asarray(p, float)
    if p.shape != (10,):
        raise PayloadIDError(f"{what}: expected 10 inertial parameters, got shape {p.shape}.")
    m = float(p[0])
    if not m > 0:
        raise PayloadIDError(f"{what}: mass {m:.6g} kg is not positive, so no centre of mass exists.")
    c = p[1:4] / m
    i_c = vec_to_sym(p[4:]) + m * skew(c) @ skew(c)
    return m, c, i_c


def pseudo_inertia(p) -> np.ndarray:
    """4x4 pseudo-inertia [[0.5 tr(I) 1 - I, h], [h^T, m]]; positive definite iff physical."""
    p = np.asarray(p, float)
    i_o = vec_to_sym(p[4:])
    j = np.zeros((4, 4))
    j[:3, :3] = 0.5 * np.trace(i_o) * np.eye(3) - i_o
    j[:3, 3] = j[3, :3] = p[1:4]
    j[3, 3] = p[0]
    return j


def is_physical(p, tol: float = 0.0) -> bool:
    """True when the pseudo-inertia is positive definite (eigenvalues > tol)."""
    return bool(np.linalg.eigvalsh(pseudo_inertia(p)).min() > tol)


def check_physical(p, what: str = "parameters") -> None:
    """Raise a one-sentence error unless the parameters describe a real rigid body."""
    ev = np.linalg.eigvalsh(pseudo_inertia(p))
    if ev.min() <= 0:
        raise PayloadIDError(
            f"{what} are not physically consistent: the pseudo-inertia matrix has eigenvalue "
            f"{ev.min():.3g} <= 0 (mass, centre of mass and inertia cannot belong to a rigid body)."
        )


def transform_matrix(rotation, translation) -> np.ndarray:
    """10x10 map taking parameters expressed in frame F to frame B, where F = (R, t) in B.

    h_B = R h_F + m t;  I_B = R I_F R^T - m [t]^2 - [t][R h_F] - [R h_F][t]  (about B's origin).
    Linear in the 10-vector, so the matrix is built column by column.
    """
    r = np.asarray(rotation, float)
    t = np.asarray(translation, float)
    st = skew(t)
    out = np.zeros((10, 10))
    for k in range(10):
        e = np.zeros(10)
        e[k] = 1.0
        m, h, i_f = e[0], e[1:4], vec_to_sym(e[4:])
        rh = r @ h
        i_b = r @ i_f @ r.T - m * st @ st - st @ skew(rh) - skew(rh) @ st
        out[:, k] = np.concatenate([[m], rh + m * t, sym_to_vec(i_b)])
    return out
