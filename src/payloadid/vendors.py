"""The identified payload in the form each controller takes.

All inputs are in payloadid's flange frame (UR's tool0 with a zero TCP: z out of the
flange): mass kg, COM m, inertia [Ixx, Iyy, Izz, Ixy, Ixz, Iyz] kg m^2 about the COM.

- UR, URScript `set_target_payload(m, cog, inertia)`: CoG in m from the tool mount;
  inertia about the CoG, axes aligned with the tool flange, same order as ours. Without
  an identified inertia it is left out, which the controller takes as zero.
- KUKA, `LOAD_DATA` (M, X, Y, Z, A, B, C, JX, JY, JZ): COM in mm in the flange coordinate
  system, whose X axis points out of the flange; A, B, C (deg, rotations about Z, Y', X'')
  orient the principal axes of inertia; JX, JY, JZ the principal moments (kg m^2).
- ABB, RAPID `loaddata` [mass, cog, aom, ix, iy, iz]: cog in mm in tool0 (z out of the
  flange), aom the quaternion of the principal axes, ix, iy, iz the principal moments.

The roll of a vendor's flange frame about the tool axis is fixed by the robot's
description: check it once against a pendant reading before trusting the x / y signs.
"""

from __future__ import annotations

import numpy as np

from payloadid.errors import PayloadIDError

EMITTERS = ("urscript", "kuka", "abb")

# payloadid flange (z out) -> KUKA flange (x out): a rotation of +90 deg about y.
R_KUKA = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])


def _sym(i6) -> np.ndarray:
    ixx, iyy, izz, ixy, ixz, iyz = i6
    return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])


def principal_axes(inertia: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(moments (3,), rotation (3, 3) whose columns are the axes), right-handed, close to
    the identity when the inertia is already diagonal."""
    w, v = np.linalg.eigh(inertia)
    # order the axes like the frame's axes they are closest to
    order = []
    for k in range(3):
        cand = [c for c in range(3) if c not in order]
        order.append(max(cand, key=lambda c: abs(v[k, c])))
    v, w = v[:, order], w[order]
    v = v * np.sign(np.where(np.diag(v) == 0, 1.0, np.diag(v)))
    if np.linalg.det(v) < 0:
        v[:, 2] *= -1
    return w, v


def zyx_euler_deg(r: np.ndarray) -> tuple[float, float, float]:
    """KUKA A, B, C: r = Rz(A) Ry(B) Rx(C)."""
    b = np.arcsin(-np.clip(r[2, 0], -1, 1))
    a = np.arctan2(r[1, 0], r[0, 0])
    c = np.arctan2(r[2, 1], r[2, 2])
    return tuple(round(float(np.degrees(x)), 9) + 0.0 for x in (a, b, c))  # no "-0.000" from round-off


def quaternion(r: np.ndarray) -> tuple[float, float, float, float]:
    """(q1, q2, q3, q4) = (w, x, y, z), ABB's order, w >= 0."""
    tr = np.trace(r)
    if tr > 0:
        s = 2 * np.sqrt(tr + 1)
        q = [0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s]
    else:
        k = int(np.argmax(np.diag(r)))
        i, j = (k + 1) % 3, (k + 2) % 3
        s = 2 * np.sqrt(1 + r[k, k] - r[i, i] - r[j, j])
        q = [0.0] * 4
        q[0] = (r[j, i] - r[i, j]) / s
        q[1 + k] = 0.25 * s
        q[1 + i] = (r[i, k] + r[k, i]) / s
        q[1 + j] = (r[j, k] + r[k, j]) / s
    q = np.array(q)
    q = q if q[0] >= 0 else -q
    return tuple(float(x) for x in q / np.linalg.norm(q))


def emit(kind: str, mass: float, com, inertia=None) -> str:
    com = np.asarray(com, float)
    i_c = None if inertia is None else _sym(inertia)
    if kind == "urscript":
        args = f"{mass:.4f}, [{com[0]:.5f}, {com[1]:.5f}, {com[2]:.5f}]"
        if i_c is not None:
            args += ", [" + ", ".join(f"{x:.6f}" for x in inertia) + "]"
        return f"set_target_payload({args})"
    if kind == "kuka":
        c = R_KUKA @ com * 1000
        if i_c is None:
            j, (a, b, cc) = np.zeros(3), (0.0, 0.0, 0.0)
            note = " ; inertia not identified: point mass"
        else:
            j, v = principal_axes(R_KUKA @ i_c @ R_KUKA.T)
            a, b, cc = zyx_euler_deg(v)
            note = ""
        return (f"; M, X, Y, Z (mm), A, B, C (deg), JX, JY, JZ (kg m2) in the flange frame{note}\n"
                f"LOAD_DATA[1]={{M {mass:.4f},CM {{X {c[0]:.2f},Y {c[1]:.2f},Z {c[2]:.2f},A {a:.3f},B {b:.3f},"
                f"C {cc:.3f}}},J {{X {j[0]:.6f},Y {j[1]:.6f},Z {j[2]:.6f}}}}}")
    if kind == "abb":
        c = com * 1000
        if i_c is None:
            j, qt, note = np.zeros(3), (1.0, 0.0, 0.0, 0.0), " ! inertia not identified: point mass"
        else:
            j, v = principal_axes(i_c)
            qt, note = quaternion(v), ""
        q = ",".join(f"{x:.6f}" for x in qt)
        return (f"PERS loaddata payload:=[{mass:.4f},[{c[0]:.2f},{c[1]:.2f},{c[2]:.2f}],[{q}],"
                f"{j[0]:.6f},{j[1]:.6f},{j[2]:.6f}];{note}")
    raise PayloadIDError(f"unknown --emit {kind!r}; choose one of {', '.join(EMITTERS)}.")
