"""Task scenarios of seed 1 Table 6 (KUKA KR20): a peak flange acceleration, a centre-of-mass
offset of the workpiece, and a fluctuating contact load. Accelerations are measured on the
flange in MuJoCo (not with the identifier's dynamics) and reached by scaling the designed
excitation's amplitudes."""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from payloadid.errors import PayloadIDError
from payloadid.excitation.fourier import FourierTrajectory
from payloadid.recording.record import Recording
from payloadid.robots.spec import RobotSpec

G = 9.81


@dataclass(frozen=True)
class Scenario:
    name: str = "standard"
    accel_g: tuple[float, float] | None = None  # peak linear flange acceleration drawn per repetition, in g
    com_offset: float = 0.0  # m: the payload's COM moves by up to +- this in flange x and y (per recording)
    load_fluctuation: float = 0.0  # kg: a vertical contact force of +- this weight at the flange
    fluctuation_hz: float = 1.0
    reciprocating: bool = False  # the excitation runs one path forward and back (cosine terms only)
    description: str = ""

    def __post_init__(self):
        if self.accel_g is not None and not 0 < self.accel_g[0] <= self.accel_g[1]:
            raise PayloadIDError(f"scenario {self.name}: accel_g must be (low, high) with 0 < low <= high.")
        if self.com_offset < 0 or self.load_fluctuation < 0:
            raise PayloadIDError(f"scenario {self.name}: offsets and fluctuations must not be negative.")


def flange_acceleration(spec: RobotSpec, traj: FourierTrajectory, rate: float = 250.0) -> np.ndarray:
    """|linear acceleration| of the flange origin along the trajectory, m/s^2, (N,)."""
    m = mujoco.MjModel.from_xml_string(spec.to_mjcf())
    d = mujoco.MjData(m)
    site = m.site("flange").id
    _, q, _, _ = traj.sample(rate)
    pos = np.empty((len(q), 3))
    for k, qk in enumerate(q):
        d.qpos[:] = qk
        mujoco.mj_kinematics(m, d)
        pos[k] = d.site_xpos[site]
    acc = (pos[2:] - 2 * pos[1:-1] + pos[:-2]) * rate**2
    return np.linalg.norm(acc, axis=1)


def scale_to_peak_acceleration(spec: RobotSpec, traj: FourierTrajectory, target_g: float) -> FourierTrajectory:
    """The excitation with its amplitudes scaled so that the flange's peak acceleration is
    target_g. The peak grows between linearly (joint accelerations) and quadratically
    (centripetal terms) with the scale, so a damped fixed point (square root) converges."""
    from payloadid.excitation.design import check_limits

    s = 1.0
    out = traj
    for _ in range(30):
        ratio = target_g * G / float(flange_acceleration(spec, out).max())
        if abs(ratio - 1) < 1e-3:
            break
        s *= np.sqrt(ratio)
        out = traj.scaled(s)
    problems = check_limits(spec, out)
    if problems:
        raise PayloadIDError(f"{spec.name}: the excitation scaled to a {target_g:g} g peak leaves the robot's limits "
                             f"({problems[0]}).")
    return out


def contact_force(amplitude_kg: float, hz: float, phase: float):
    """Vertical world-frame force at the flange, +- amplitude_kg * g (a polishing contact)."""
    def force(t: float) -> np.ndarray:
        return np.array([0.0, 0.0, -amplitude_kg * G * np.sin(2 * np.pi * hz * t + phase)])
    return force


def payload_changes(runs: list, starts: list[float], payloads: list) -> Recording:
    """One recording in which the payload changes: runs of one trajectory with different
    payloads (same twin, same clock), cut at `starts` (s) and joined, so that from starts[k]
    on the arm carries payloads[k] (a Link or None). The schedule goes into the meta as
    `payload_schedule` [{t, mass_kg, com_m}]: what a pick and a drop look like to the logger."""
    if not (len(runs) == len(starts) == len(payloads)) or starts[0] != 0 or list(starts) != sorted(starts):
        raise PayloadIDError("payload_changes: one start per run, the first at 0, in order.")
    t = runs[0].t
    if any(r.n_samples != runs[0].n_samples or not np.array_equal(r.t, t) for r in runs):
        raise PayloadIDError("payload_changes: the runs must share one clock (one trajectory, one twin).")
    seg = np.searchsorted(starts, t, side="right") - 1  # which run each sample comes from
    sig = {k: np.empty_like(v) for k, v in runs[0].signals.items()}
    for k in sig:
        for i, r in enumerate(runs):
            sig[k][seg == i] = r.signals[k][seg == i]
    meta = dict(runs[0].meta)
    meta["payload_schedule"] = [{"t": float(s), "mass_kg": 0.0 if p is None else float(p.mass),
                                 "com_m": [0.0, 0.0, 0.0] if p is None else [float(x) for x in p.com]}
                                for s, p in zip(starts, payloads)]
    meta.pop("payload", None)
    meta["scenario"] = "payload-changes"
    return Recording(t.copy(), sig, meta)
