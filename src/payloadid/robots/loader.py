"""Robots from a user's URDF or MJCF file, converted to a RobotSpec.

Drive figures are not in such files, so they take placeholder values and the spec is
marked approximate; calibrate the current-to-torque gains with a reference mass.
"""

from __future__ import annotations

import contextlib
import os
import sys
from pathlib import Path

import numpy as np

from payloadid.errors import PayloadIDError
from payloadid.robots.catalog import get_robot
from payloadid.robots.spec import Joint, Link, RobotSpec


def _rpy(rot) -> tuple[float, float, float]:
    import pinocchio as pin

    return tuple(float(x) for x in pin.rpy.matrixToRpy(np.asarray(rot)))


@contextlib.contextmanager
def _quiet_stderr():
    fd = sys.stderr.fileno() if hasattr(sys.stderr, "fileno") else 2
    try:
        saved = os.dup(fd)
    except OSError:
        yield
        return
    with open(os.devnull, "w") as null:
        os.dup2(null.fileno(), fd)
        try:
            yield
        finally:
            os.dup2(saved, fd)
            os.close(saved)


def spec_from_file(path, flange: str | None = None) -> RobotSpec:
    """Read a URDF (.urdf) or MJCF (.xml) serial arm with revolute joints."""
    import pinocchio as pin

    p = Path(path)
    if not p.is_file():
        raise PayloadIDError(f"robot description {p} does not exist.")
    if p.suffix.lower() not in (".urdf", ".xml"):
        raise PayloadIDError(f"robot description {p} must be a .urdf or an MJCF .xml file.")
    try:
        with _quiet_stderr():  # the URDF parser prints its own diagnostics in C++
            model = pin.buildModelFromUrdf(str(p)) if p.suffix.lower() == ".urdf" else pin.buildModelFromMJCF(str(p))
    except Exception as e:  # Pinocchio raises plain RuntimeError / ValueError with long text
        text = str(e).strip()
        # Pinocchio's C++ exceptions put where they were thrown first and the message after "message:"
        reason = text.split("message:")[-1].strip() if "message:" in text else text
        reason = reason.splitlines()[0].rstrip(".") if reason else type(e).__name__
        raise PayloadIDError(f"robot description {p} does not load: {reason}.") from None
    if model.njoints < 2:
        raise PayloadIDError(f"robot description {p} has no movable joints.")
    joints, links = [], []
    for i in range(1, model.njoints):
        jm = model.joints[i]
        kind = jm.shortname()
        if model.parents[i] != i - 1:
            raise PayloadIDError(f"robot description {p}: joint {model.names[i]} is not part of a serial chain.")
        if kind.startswith("JointModelR") and "Unbounded" not in kind and kind != "JointModelRevoluteUnaligned":
            axis = {"X": (1.0, 0.0, 0.0), "Y": (0.0, 1.0, 0.0), "Z": (0.0, 0.0, 1.0)}[kind[-1]]
        elif kind == "JointModelRevoluteUnaligned":
            axis = tuple(float(x) for x in jm.extract().axis)
        else:
            raise PayloadIDError(f"robot description {p}: joint {model.names[i]} is {kind}; only revolute joints are supported.")
        pl = model.jointPlacements[i]
        k = i - 1
        lo, hi = float(model.lowerPositionLimit[k]), float(model.upperPositionLimit[k])
        if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
            lo, hi = -2 * np.pi, 2 * np.pi
        vel = float(model.velocityLimit[k]) if np.isfinite(model.velocityLimit[k]) and model.velocityLimit[k] > 0 else np.pi
        eff = float(model.effortLimit[k]) if np.isfinite(model.effortLimit[k]) and model.effortLimit[k] > 0 else 100.0
        joints.append(Joint(name=model.names[i], xyz=tuple(float(x) for x in pl.translation), rpy=_rpy(pl.rotation),
                            axis=axis, lower=lo, upper=hi, velocity=vel, acceleration=5.0, effort=eff,
                            armature=float(model.armature[k])))
        inert = model.inertias[i]
        if inert.mass <= 0:
            raise PayloadIDError(f"robot description {p}: the body moved by joint {model.names[i]} has no mass.")
        i3 = inert.inertia
        links.append(Link(f"{model.names[i]}_body", float(inert.mass), tuple(float(x) for x in inert.lever),
                          (i3[0, 0], i3[1, 1], i3[2, 2], i3[0, 1], i3[0, 2], i3[1, 2])))
    last = model.njoints - 1
    cands = [f for f in model.frames if f.parentJoint == last]
    names = [f.name for f in cands]
    if flange is not None:
        if flange not in names:
            raise PayloadIDError(f"robot description {p} has no frame {flange!r} on its last joint; frames there: {', '.join(names)}.")
        fr = cands[names.index(flange)]
    else:
        pick = [f for f in cands if f.name in ("flange", "tool0")]
        fr = pick[0] if pick else cands[-1]
    return RobotSpec(
        name=p.stem, title=f"{p.name} (user description)", vendor="user", joints=tuple(joints), links=tuple(links),
        flange_xyz=tuple(float(x) for x in fr.placement.translation), flange_rpy=_rpy(fr.placement.rotation),
        rated_payload=5.0, sample_rate=125.0, approximate=True,
        sources=f"user description {p.name}; drive figures and rated payload are placeholders.",
        extra={"drive": "assumed"},
    )


DRIVE_FIELDS = ("gear_ratio", "torque_constant", "efficiency")


def with_drive(spec: RobotSpec, path) -> RobotSpec:
    """The spec with the drive figures of a JSON file: {"gear_ratio": [...], "torque_constant":
    [...] (N.m/A at the motor), "efficiency": [...]} one value per joint, and optionally
    "rated_payload" (kg)."""
    import json
    from dataclasses import replace

    p = Path(path)
    try:
        d = json.loads(p.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise PayloadIDError(f"--drive {p}: not a readable JSON file ({e}).") from None
    if not isinstance(d, dict) or not all(k in d for k in DRIVE_FIELDS):
        raise PayloadIDError(f"--drive {p}: needs the fields {', '.join(DRIVE_FIELDS)}, one value per joint.")
    for k in DRIVE_FIELDS:
        v = d[k]
        if not isinstance(v, list) or len(v) != spec.dof or not all(isinstance(x, (int, float)) for x in v):
            raise PayloadIDError(f"--drive {p}: {k} must be a list of {spec.dof} numbers.")
    joints = tuple(replace(j, **{k: float(d[k][i]) for k in DRIVE_FIELDS}) for i, j in enumerate(spec.joints))
    rated = d.get("rated_payload", spec.rated_payload)
    if not isinstance(rated, (int, float)) or not rated > 0:
        raise PayloadIDError(f"--drive {p}: rated_payload must be a positive number of kg.")
    return replace(spec, joints=joints, rated_payload=float(rated), extra={**spec.extra, "drive": f"given in {p.name}"})


def resolve_robot(name_or_path: str) -> RobotSpec:
    """A catalog name, or a path to a URDF / MJCF file."""
    s = str(name_or_path)
    if s.lower().endswith((".urdf", ".xml")) or "/" in s:
        return spec_from_file(s)
    return get_robot(s)
