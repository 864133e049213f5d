"""Trajectory export: a CSV of (t, q, qd, qdd) and a URScript program for UR controllers."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from payloadid.errors import PayloadIDError
from payloadid.excitation.fourier import FourierTrajectory


def write_csv(path, spec, traj: FourierTrajectory, rate: float) -> None:
    t, q, qd, qdd = traj.sample(rate)
    names = spec.joint_names
    header = ["t"] + [f"q_{n}" for n in names] + [f"qd_{n}" for n in names] + [f"qdd_{n}" for n in names]
    data = np.hstack([t[:, None], q, qd, qdd])
    np.savetxt(path, data, delimiter=",", header=",".join(header), comments="", fmt="%.9g")


def _series(q0: float, a, b, w: float) -> str:
    terms = [f"{q0:.9g}"]
    for k, (ak, bk) in enumerate(zip(a, b), start=1):
        terms.append(f"{ak:.9g}*sin({k * w:.9g}*t)")
        terms.append(f"{bk:.9g}*cos({k * w:.9g}*t)")
    return " + ".join(terms).replace("+ -", "- ")


def urscript(spec, traj: FourierTrajectory, mode: str = "servoj", waypoint_rate: float = 5.0) -> str:
    """A URScript program that moves to the start pose and runs the excitation once.

    servoj: the controller evaluates the Fourier series itself every control period.
    movej: blended movej through waypoints sampled at waypoint_rate Hz.
    """
    if spec.vendor != "Universal Robots":
        raise PayloadIDError(f"URScript export is for Universal Robots arms; {spec.name} is a {spec.vendor} robot.")
    if mode not in ("servoj", "movej"):
        raise PayloadIDError(f"URScript mode must be 'servoj' or 'movej', got {mode!r}.")
    lim = spec.limits()
    dt = 1.0 / spec.sample_rate
    q_start = traj.evaluate(0.0)[0][0]
    lines = [
        "def payloadid_excitation():",
        f"  # payloadid excitation for {spec.title}: {traj.harmonics} harmonics, period {traj.period:.6g} s, "
        f"duration {traj.duration:.6g} s.",
        "  # joints: " + ", ".join(spec.joint_names),
        "  # velocity limits (rad/s): " + ", ".join(f"{v:.4g}" for v in lim["velocity"]),
        "  # acceleration limits (rad/s^2): " + ", ".join(f"{v:.4g}" for v in lim["acceleration"]),
        '  textmsg("payloadid: moving to the excitation start pose")',
        f"  movej({_list(q_start)}, a=0.5, v=0.3)",
    ]
    if mode == "servoj":
        w = traj.omega
        lines += ['  textmsg("payloadid: excitation running")', "  t = 0.0", f"  while t < {traj.duration:.9g}:"]
        for i in range(traj.dof):
            lines.append(f"    q{i} = {_series(traj.q0[i], traj.a[i], traj.b[i], w)}")
        lines.append(f"    servoj([{', '.join(f'q{i}' for i in range(traj.dof))}], 0, 0, {dt:.6g}, 0.1, 300)")
        lines.append(f"    t = t + {dt:.6g}")
        lines.append("  end")
    else:
        t_w = np.arange(0, traj.duration, 1.0 / waypoint_rate)[1:]
        q, qd, qdd = traj.evaluate(t_w)
        # movej takes one speed and acceleration for the leading joint: the largest used, capped by the limits.
        v = float(min(np.abs(qd).max(), lim["velocity"].min()))
        a = float(min(np.abs(qdd).max(), lim["acceleration"].min()))
        for qi in q:
            lines.append(f"  movej({_list(qi)}, a={max(a, 0.1):.4g}, v={max(v, 0.05):.4g}, r=0.02)")
        lines.append(f"  movej({_list(q_start)}, a=0.5, v=0.3)")
    lines += ["  stopj(2.0)", '  textmsg("payloadid: excitation done")', "end", "payloadid_excitation()", ""]
    return "\n".join(lines)


def _list(q) -> str:
    return "[" + ", ".join(f"{x:.9g}" for x in q) + "]"


def write_urscript(path, spec, traj: FourierTrajectory, mode: str = "servoj") -> None:
    Path(path).write_text(urscript(spec, traj, mode))
