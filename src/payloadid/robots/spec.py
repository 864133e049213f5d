"""Typed robot descriptions and the MJCF text that feeds both MuJoCo and Pinocchio."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from payloadid.errors import PayloadIDError


def _rpy_matrix(rpy) -> np.ndarray:
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx  # URDF convention: fixed axes x, then y, then z


def _matrix_quat(rot: np.ndarray) -> np.ndarray:
    """Rotation matrix -> unit quaternion (w, x, y, z), MuJoCo's order."""
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(rot).as_quat()
    return np.array([w, x, y, z])


@dataclass(frozen=True)
class Link:
    """Inertial description of one moving body, in its own (joint) frame.

    inertia is (ixx, iyy, izz, ixy, ixz, iyz) about the centre of mass, body axes.
    """

    name: str
    mass: float
    com: tuple[float, float, float]
    inertia: tuple[float, float, float, float, float, float]

    def __post_init__(self):
        if not (self.mass > 0 and math.isfinite(self.mass)):
            raise PayloadIDError(f"link {self.name}: mass must be a positive number, got {self.mass}.")
        i = self.inertia_matrix()
        ev = np.linalg.eigvalsh(i)
        if ev.min() <= 0 or ev.max() > ev.sum() - ev.max() + 1e-12 * ev.max():
            raise PayloadIDError(
                f"link {self.name}: inertia {self.inertia} is not a physical rigid-body inertia "
                "(it must be positive definite and satisfy the triangle inequality)."
            )

    def inertia_matrix(self) -> np.ndarray:
        ixx, iyy, izz, ixy, ixz, iyz = self.inertia
        return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])


@dataclass(frozen=True)
class Joint:
    """A revolute joint: its placement in the parent body frame, axis, limits and drive.

    Drive: joint torque = current * torque_constant * gear_ratio * efficiency.
    """

    name: str
    xyz: tuple[float, float, float]
    rpy: tuple[float, float, float]
    lower: float
    upper: float
    velocity: float  # rad/s
    acceleration: float  # rad/s^2, the limit the excitation designer respects
    effort: float  # N.m, rated
    axis: tuple[float, float, float] = (0.0, 0.0, 1.0)
    gear_ratio: float = 100.0
    torque_constant: float = 0.1  # N.m/A at the motor
    efficiency: float = 0.9
    armature: float = 0.0  # reflected rotor inertia, kg m^2
    damping: float = 0.0

    def __post_init__(self):
        if not self.lower < self.upper:
            raise PayloadIDError(f"joint {self.name}: lower limit {self.lower} is not below upper {self.upper}.")
        for fld in ("velocity", "acceleration", "effort", "gear_ratio", "torque_constant"):
            v = getattr(self, fld)
            if not (v > 0 and math.isfinite(v)):
                raise PayloadIDError(f"joint {self.name}: {fld} must be a positive number, got {v}.")
        if not 0 < self.efficiency <= 1:
            raise PayloadIDError(f"joint {self.name}: efficiency must lie in (0, 1], got {self.efficiency}.")
        if np.linalg.norm(self.axis) < 1e-9:
            raise PayloadIDError(f"joint {self.name}: axis must not be zero.")

    @property
    def torque_per_amp(self) -> float:
        """Joint torque per motor ampere (N.m/A)."""
        return self.torque_constant * self.gear_ratio * self.efficiency


@dataclass(frozen=True)
class RobotSpec:
    """A serial 6-axis arm: kinematics, nominal inertias, limits, drives and flange."""

    name: str
    title: str
    vendor: str
    joints: tuple[Joint, ...]
    links: tuple[Link, ...]
    flange_xyz: tuple[float, float, float]
    flange_rpy: tuple[float, float, float]
    rated_payload: float  # kg
    sample_rate: float  # Hz, the controller's logging rate
    approximate: bool
    sources: str
    base_xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    home: tuple[float, ...] = ()  # a safe centre pose for excitation; zeros if empty
    notes: str = ""
    extra: dict = field(default_factory=dict, compare=False)

    def __post_init__(self):
        if len(self.joints) != len(self.links) or not self.joints:
            raise PayloadIDError(
                f"robot {self.name}: needs one link per joint, got {len(self.joints)} joints and {len(self.links)} links."
            )
        names = [j.name for j in self.joints]
        if len(set(names)) != len(names):
            raise PayloadIDError(f"robot {self.name}: joint names must be unique, got {names}.")
        if not self.home:
            object.__setattr__(self, "home", tuple(0.0 for _ in self.joints))
        if len(self.home) != len(self.joints):
            raise PayloadIDError(f"robot {self.name}: home pose needs {len(self.joints)} values.")
        if not self.rated_payload > 0:
            raise PayloadIDError(f"robot {self.name}: rated payload must be positive.")

    @property
    def dof(self) -> int:
        return len(self.joints)

    @property
    def joint_names(self) -> list[str]:
        return [j.name for j in self.joints]

    def limits(self) -> dict[str, np.ndarray]:
        """Arrays of per-joint limits: lower, upper, velocity, acceleration, effort."""
        return {
            k: np.array([getattr(j, k) for j in self.joints])
            for k in ("lower", "upper", "velocity", "acceleration", "effort")
        }

    def torque_per_amp(self) -> np.ndarray:
        return np.array([j.torque_per_amp for j in self.joints])

    def with_links(self, links) -> "RobotSpec":
        return replace(self, links=tuple(links))

    def to_mjcf(self, payload: "Link | None" = None, timestep: float = 0.002) -> str:
        """MJCF text of this robot; a payload Link (in the flange frame) is welded on if given."""
        out = [
            f'<mujoco model="{self.name}">',
            '  <compiler angle="radian" autolimits="true"/>',
            f'  <option integrator="RK4" timestep="{timestep:.6g}" gravity="0 0 -9.81"/>',
            "  <worldbody>",
        ]
        indent = "    "
        opened = 0
        for k, (j, l) in enumerate(zip(self.joints, self.links)):
            rot = _rpy_matrix(j.rpy)
            pos = np.array(j.xyz) + (np.array(self.base_xyz) if k == 0 else 0.0)
            out.append(f'{indent}<body name="{l.name}" pos="{_f(pos)}" quat="{_f(_matrix_quat(rot))}">')
            indent += "  "
            axis = np.array(j.axis) / np.linalg.norm(j.axis)
            out.append(
                f'{indent}<joint name="{j.name}" type="hinge" axis="{_f(axis)}" range="{j.lower:.12g} {j.upper:.12g}" '
                f'armature="{j.armature:.12g}" damping="{j.damping:.12g}"/>'
            )
            out.append(_inertial(indent, l))
            opened += 1
        fquat = _matrix_quat(_rpy_matrix(self.flange_rpy))
        out.append(f'{indent}<site name="flange" pos="{_f(self.flange_xyz)}" quat="{_f(fquat)}"/>')
        if payload is not None:
            out.append(f'{indent}<body name="payload" pos="{_f(self.flange_xyz)}" quat="{_f(fquat)}">')
            out.append(_inertial(indent + "  ", payload))
            out.append(f"{indent}</body>")
        for _ in range(opened):
            indent = indent[:-2]
            out.append(f"{indent}</body>")
        out.append("  </worldbody>")
        out.append("  <actuator>")
        for j in self.joints:
            out.append(f'    <motor name="{j.name}_motor" joint="{j.name}" gear="1"/>')
        out.append("  </actuator>")
        out.append("</mujoco>")
        return "\n".join(out) + "\n"


def _f(v) -> str:
    return " ".join(f"{float(x):.15g}" for x in v)


def _inertial(indent: str, l: Link) -> str:
    ixx, iyy, izz, ixy, ixz, iyz = l.inertia
    return (
        f'{indent}<inertial pos="{_f(l.com)}" mass="{l.mass:.15g}" '
        f'fullinertia="{ixx:.15g} {iyy:.15g} {izz:.15g} {ixy:.15g} {ixz:.15g} {iyz:.15g}"/>'
    )


# ---- helpers for writing specs from published figures -------------------------------


def dh_placements(d, a, alpha, offset=None):
    """Standard DH rows -> per-joint (xyz, rpy) placements and the flange placement.

    Body i's frame is frame i-1 rotated by q_i about z; the constant part of DH row i
    (Rz(offset) Tz(d) Tx(a) Rx(alpha)) becomes the placement of joint i+1 (or the flange).
    Returns (placements, flange, dh_to_body) where dh_to_body[i] maps points given in DH
    frame i (as published COMs are) into body i's frame.
    """
    n = len(d)
    offset = offset if offset is not None else [0.0] * n
    mats = []
    for i in range(n):
        ct, st = math.cos(offset[i]), math.sin(offset[i])
        ca, sa = math.cos(alpha[i]), math.sin(alpha[i])
        t = np.eye(4)
        t[:3, :3] = np.array([[ct, -st, 0], [st, ct, 0], [0, 0, 1]]) @ np.array([[1, 0, 0], [0, ca, -sa], [0, sa, ca]])
        t[:3, 3] = [a[i] * ct, a[i] * st, d[i]]
        mats.append(t)
    from scipy.spatial.transform import Rotation

    def xyz_rpy(t):
        rpy = Rotation.from_matrix(t[:3, :3]).as_euler("xyz")  # extrinsic xyz == URDF rpy
        return tuple(float(x) for x in t[:3, 3]), tuple(float(x) for x in rpy)

    placements = [((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))] + [xyz_rpy(mats[i]) for i in range(n - 1)]
    return placements, xyz_rpy(mats[-1]), mats


def solid_cylinder_link(name: str, mass: float, p0, p1, radius: float, com=None) -> Link:
    """Estimate a link as a solid cylinder from p0 to p1 (body frame) of the given mass.

    Used where a vendor publishes masses and geometry but no inertias; specs built this way
    are marked approximate.
    """
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    axis = p1 - p0
    length = float(np.linalg.norm(axis))
    c = (p0 + p1) / 2 if com is None else np.asarray(com, float)
    if length < 1e-6:  # a compact body: treat as a solid sphere
        i = np.eye(3) * 0.4 * mass * radius**2
    else:
        u = axis / length
        i_ax = 0.5 * mass * radius**2
        i_tr = mass * (3 * radius**2 + length**2) / 12
        i = i_tr * np.eye(3) + (i_ax - i_tr) * np.outer(u, u)
    return Link(name, float(mass), tuple(float(x) for x in c),
                (i[0, 0], i[1, 1], i[2, 2], i[0, 1], i[0, 2], i[1, 2]))
