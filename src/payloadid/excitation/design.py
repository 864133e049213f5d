"""Excitation design: Fourier coefficients optimised for the regressor's condition number.

Constraints: joint position, velocity and acceleration limits and the workspace (a floor, a
box, no link into another; see excitation.workspace), on a grid during the search, then
checked at 1 kHz and enforced by scaling the amplitudes; and zero velocity and acceleration
at the start and end (a whole number of periods, with sum_k k a_ik = 0 and sum_k k^2 b_ik = 0
imposed exactly by solving for the first harmonic).

`reciprocating=True` keeps only the cosine terms: q(T - t) = q(t), so the arm runs one path
forward and then back along it (a reciprocating stroke, seed 1's polishing scenario).

The search is chaotic: a change of 1e-13 in its objective gives another design (another
CPU's BLAS and vector maths are enough). Designs the protocols use are therefore stored
(`designs.json`, written by scripts/store_designs.py), so that a dataset is the same on
every machine; any other is optimised where it is asked for.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import numpy as np
import scipy.optimize

from payloadid.dynamics.base import BaseParameters, base_parameters
from payloadid.dynamics.model import Dynamics, stack
from payloadid.errors import PayloadIDError
from payloadid.excitation.fourier import FourierTrajectory
from payloadid.excitation.workspace import Capsules, Workspace


@dataclass(frozen=True)
class ExcitationConfig:
    harmonics: int = 5  # K (seed 1: 5)
    duration: float = 19.2  # s (seed 2: 2400 samples at 125 Hz)
    periods: int = 2  # whole periods in the duration
    span: float = 1.2  # rad, largest excursion of a joint from its centre
    velocity_scale: float = 0.8  # fraction of the robot's velocity limit used
    acceleration_scale: float = 1.0  # fraction of the robot's acceleration limit used
    criterion: str = "payload"  # "payload" or "base": which regressor's condition number
    grid: int = 120  # samples per evaluation of the condition number
    maxiter: int = 150
    seed: int = 0
    center: tuple | None = None  # joint centre; default the robot's home pose
    reciprocating: bool = False  # cosine terms only: the path is run forward, then back
    workspace: Workspace = Workspace()  # floor at the base plane, no box, no self-collision

    def __post_init__(self):
        if self.harmonics < 2:
            raise PayloadIDError(f"harmonics must be at least 2 (got {self.harmonics}) to meet the start/stop conditions.")
        if not self.duration > 0 or self.periods < 1:
            raise PayloadIDError("duration must be positive and periods at least 1.")
        if not 0 < self.span:
            raise PayloadIDError(f"span must be positive, got {self.span}.")
        for k in ("velocity_scale", "acceleration_scale"):
            v = getattr(self, k)
            if not 0 < v <= 1:
                raise PayloadIDError(f"{k} = {v} is outside the robot's limits: it must lie in (0, 1].")
        if self.criterion not in ("payload", "base"):
            raise PayloadIDError(f"criterion must be 'payload' or 'base', got {self.criterion!r}.")


@dataclass
class ExcitationResult:
    trajectory: FourierTrajectory
    initial: FourierTrajectory
    cond: float
    cond_initial: float
    iterations: int
    stored: bool = False  # the stored design of these settings, not searched here


class _Problem:
    def __init__(self, dyn: Dynamics, cfg: ExcitationConfig):
        self.dyn, self.cfg = dyn, cfg
        spec = dyn.spec
        lim = spec.limits()
        n, k = spec.dof, cfg.harmonics
        self.n, self.k = n, k
        center = np.asarray(cfg.center if cfg.center is not None else spec.home, float)
        if center.shape != (n,):
            raise PayloadIDError(f"center must have {n} joint values, got {center.shape[0]}.")
        bad = [spec.joints[i].name for i in range(n) if not lim["lower"][i] < center[i] < lim["upper"][i]]
        if bad:
            raise PayloadIDError(f"the requested centre lies outside the position limits of {', '.join(bad)}.")
        self.center = center
        self.lo = np.maximum(lim["lower"], center - cfg.span)
        self.hi = np.minimum(lim["upper"], center + cfg.span)
        self.vmax = lim["velocity"] * cfg.velocity_scale
        self.amax = lim["acceleration"] * cfg.acceleration_scale
        self.period = cfg.duration / cfg.periods
        self.t_grid = np.linspace(0, self.period, cfg.grid, endpoint=False)
        self.t_check = np.linspace(0, self.period, 400, endpoint=False)
        self.kk = np.arange(1, k + 1)
        self.base: BaseParameters | None = base_parameters(dyn, with_armature=True) if cfg.criterion == "base" else None
        ws = cfg.workspace
        active = ws.floor is not None or ws.box is not None or ws.self_collision
        self.caps = Capsules(dyn, ws) if active else None
        if self.caps is not None:
            bad = self.caps.violations(center[None], np.zeros(1))
            if bad:
                raise PayloadIDError(f"the excitation's centre pose is already outside the workspace: {bad[0]}")

    @property
    def n_free(self) -> int:
        return self.n * (self.k - 1) * (1 if self.cfg.reciprocating else 2)

    # x = [q0 (n), a[:,1:] (n*(k-1)) unless reciprocating, b[:,1:] (n*(k-1))]
    def unpack(self, x) -> FourierTrajectory:
        n, k = self.n, self.k
        q0 = x[:n]
        if self.cfg.reciprocating:
            a_free = np.zeros((n, k - 1))
            b_free = x[n:].reshape(n, k - 1)
        else:
            a_free = x[n:n + n * (k - 1)].reshape(n, k - 1)
            b_free = x[n + n * (k - 1):].reshape(n, k - 1)
        kk = self.kk[1:]
        a1 = -(a_free @ kk)  # qd(0) = w * sum_k k a_k = 0
        b1 = -(b_free @ kk**2)  # qdd(0) = -w^2 sum_k k^2 b_k = 0
        a = np.hstack([a1[:, None], a_free])
        b = np.hstack([b1[:, None], b_free])
        return FourierTrajectory(q0.copy(), a, b, self.period, self.cfg.duration)

    def pack(self, traj: FourierTrajectory) -> np.ndarray:
        if self.cfg.reciprocating:
            return np.concatenate([traj.q0, traj.b[:, 1:].ravel()])
        return np.concatenate([traj.q0, traj.a[:, 1:].ravel(), traj.b[:, 1:].ravel()])

    def margins(self, traj: FourierTrajectory, t) -> np.ndarray:
        """Per joint: [hi - max q, min q - lo, vmax - max|qd|, amax - max|qdd|], relative; >= 0 is feasible."""
        q, qd, qdd = traj.evaluate(t)
        span = self.hi - self.lo
        parts = [(self.hi - q.max(0)) / span, (q.min(0) - self.lo) / span,
                 1 - np.abs(qd).max(0) / self.vmax, 1 - np.abs(qdd).max(0) / self.amax]
        return np.concatenate(parts)

    def cond(self, traj: FourierTrajectory, t=None) -> float:
        q, qd, qdd = traj.evaluate(self.t_grid if t is None else t)
        if self.base is None:
            w = stack(self.dyn.payload_regressor(q, qd, qdd))
        else:
            from payloadid.dynamics.base import full_regressor

            w = self.base.reduce(stack(full_regressor(self.dyn, q, qd, qdd)))
        s = np.linalg.svd(w, compute_uv=False)
        return float(s[0] / s[-1]) if s[-1] > 0 else np.inf

    def make_feasible(self, traj: FourierTrajectory, t) -> FourierTrajectory:
        """Scale amplitudes about q0 (clipped into the box) until every limit holds on t."""
        q0 = np.clip(traj.q0, self.lo + 1e-3 * (self.hi - self.lo), self.hi - 1e-3 * (self.hi - self.lo))
        traj = FourierTrajectory(q0, traj.a, traj.b, traj.period, traj.duration)
        q, qd, qdd = traj.evaluate(t)
        dev = q - q0
        with np.errstate(divide="ignore", invalid="ignore"):
            s_hi = np.where(dev.max(0) > 0, (self.hi - q0) / dev.max(0), np.inf)
            s_lo = np.where(dev.min(0) < 0, (self.lo - q0) / dev.min(0), np.inf)
            s_v = self.vmax / np.abs(qd).max(0)
            s_a = self.amax / np.abs(qdd).max(0)
        s = float(np.min(np.concatenate([s_hi, s_lo, s_v, s_a])))
        traj = traj.scaled(min(1.0, 0.999 * s))
        return self.keep_in_workspace(traj, t)

    def clear(self, traj: FourierTrajectory, t) -> bool:
        return self.caps is None or all(np.all(c >= 0) for c in self.caps.clearances(traj.evaluate(t)[0]).values())

    def keep_in_workspace(self, traj: FourierTrajectory, t) -> FourierTrajectory:
        """The largest amplitude scale (bisection) at which every capsule stays clear."""
        if self.clear(traj, t):
            return traj
        lo, hi = 0.0, 1.0
        for _ in range(20):
            mid = 0.5 * (lo + hi)
            if self.clear(traj.scaled(mid), t):
                lo = mid
            else:
                hi = mid
        if lo < 0.05:
            q = traj.evaluate(t)[0]
            why = self.caps.violations(q, t)
            raise PayloadIDError("no excitation around this centre stays in the workspace"
                                 + (f": {why[0]}" if why else "") + " Choose another --center, a lower --span or a "
                                 "smaller margin.")
        return traj.scaled(lo)


def initial_guess(dyn: Dynamics, cfg: ExcitationConfig) -> FourierTrajectory:
    """The seeded random start of the search, scaled to respect every limit."""
    p = _Problem(dyn, cfg)
    return _initial(p)


def _initial(p: _Problem) -> FourierTrajectory:
    rng = np.random.default_rng(p.cfg.seed)
    x = np.concatenate([p.center, rng.normal(size=p.n_free) * 0.1])
    return p.make_feasible(p.unpack(x), p.t_check)


WORKSPACE_WEIGHT = 100.0  # penalty per (0.1 m)^2 of summed violation, against log(condition number)


DESIGN_VERSION = 2  # raise when the search changes: the stored designs are then made again
FALLBACK_CANDIDATES = 8  # earlier improvements checked at 1 kHz when the search's best fails there
STORE = Path(__file__).with_name("designs.json")


def design_key(dyn: Dynamics, cfg: ExcitationConfig) -> str:
    """What a design depends on: the robot's model, the settings and the search's version."""
    text = f"{DESIGN_VERSION}\n{dyn.spec.to_mjcf(payload=dyn.payload)}\n{cfg!r}"
    return hashlib.sha256(text.encode()).hexdigest()[:20]


@cache
def _stored() -> dict:
    return json.loads(STORE.read_text())["designs"] if STORE.is_file() else {}


def stored_design(dyn: Dynamics, cfg: ExcitationConfig) -> dict | None:
    """The stored design of these settings on this robot, or None."""
    return _stored().get(design_key(dyn, cfg))


def design_entry(dyn: Dynamics, cfg: ExcitationConfig, res: ExcitationResult) -> dict:
    """A design as the store keeps it (JSON floats round-trip exactly)."""
    tr = res.trajectory
    return {"robot": dyn.spec.name, "config": repr(cfg), "q0": tr.q0.tolist(), "a": tr.a.tolist(),
            "b": tr.b.tolist(), "period": tr.period, "duration": tr.duration, "cond": res.cond,
            "iterations": res.iterations}


def design_excitation(dyn: Dynamics, cfg: ExcitationConfig | None = None, stored: bool = True) -> ExcitationResult:
    """Optimise the Fourier coefficients for the condition number under the limits (the
    stored design where there is one, unless stored is False)."""
    cfg = cfg or ExcitationConfig()
    p = _Problem(dyn, cfg)
    init = _initial(p)
    entry = stored_design(dyn, cfg) if stored else None
    if entry is not None:
        best = FourierTrajectory(np.array(entry["q0"]), np.array(entry["a"]), np.array(entry["b"]),
                                 entry["period"], entry["duration"])
        return ExcitationResult(best, init, p.cond(best), p.cond(init), int(entry["iterations"]), stored=True)
    x0 = p.pack(init)

    def objective(x):
        traj = p.unpack(x)
        c = p.cond(traj)
        # the workspace as a smooth penalty (its clearances are minima over time and links,
        # too rough for SLSQP as constraints); feasibility is enforced afterwards
        pen = 0.0 if p.caps is None else WORKSPACE_WEIGHT * p.caps.penalty(traj.evaluate(p.t_grid)[0])
        return (np.log(c) if np.isfinite(c) else 1e3) + pen

    cons = [{"type": "ineq", "fun": lambda x: p.margins(p.unpack(x), p.t_grid)}]
    bounds = [(lo, hi) for lo, hi in zip(p.lo, p.hi)] + [(None, None)] * (len(x0) - p.n)
    # SLSQP's iterates may sit just outside the constraints: each is made feasible on the grid
    # (amplitudes scaled) and the best of those is kept
    feasible = {"traj": init, "f": np.log(p.cond(init)), "better": []}  # every improvement, the best last

    def track(x):
        try:
            traj = p.make_feasible(p.unpack(x), p.t_grid)
        except PayloadIDError:
            return
        c = p.cond(traj)
        if np.isfinite(c) and np.log(c) < feasible["f"]:
            feasible.update(traj=traj, f=np.log(c))
            feasible["better"].append(traj)

    res = scipy.optimize.minimize(objective, x0, method="SLSQP", constraints=cons, bounds=bounds,
                                  options={"maxiter": cfg.maxiter, "ftol": 1e-6}, callback=track)
    track(res.x)
    t_khz = np.arange(0, p.period, 1e-3)  # limits are verified at 1 kHz
    best = p.make_feasible(feasible["traj"], t_khz)
    cond_best, cond_init = p.cond(best), p.cond(init)
    if cond_best > cond_init:  # never hand back something worse than the start
        best, cond_best = init, cond_init
        # made feasible at 1 kHz, the grid's best can end below the start (a link that dips
        # under the floor between grid points scales the whole motion down): the earlier
        # improvements before it (the last few, best first) are checked the same way and the best kept
        for traj in feasible["better"][-1 - FALLBACK_CANDIDATES:-1][::-1]:
            try:
                cand = p.make_feasible(traj, t_khz)
            except PayloadIDError:
                continue
            c = p.cond(cand)
            if c < cond_best:
                best, cond_best = cand, c
    return ExcitationResult(best, init, cond_best, cond_init, int(res.nit))


def check_workspace(dyn: Dynamics, traj: FourierTrajectory, ws: Workspace, rate: float = 1000.0) -> list[str]:
    """Sentences naming every part of the arm that leaves the workspace at rate Hz (empty if none)."""
    t, q, _, _ = traj.sample(rate)
    return Capsules(dyn, ws).violations(q, t)


def check_limits(spec, traj: FourierTrajectory, rate: float = 1000.0, tol: float = 1e-9) -> list[str]:
    """Sentences naming every joint limit the trajectory breaks at rate Hz (empty if none)."""
    lim = spec.limits()
    _, q, qd, qdd = traj.sample(rate)
    out = []
    for i, j in enumerate(spec.joints):
        if q[:, i].min() < lim["lower"][i] - tol or q[:, i].max() > lim["upper"][i] + tol:
            out.append(f"{j.name} leaves its position range [{lim['lower'][i]:.4g}, {lim['upper'][i]:.4g}] rad.")
        if np.abs(qd[:, i]).max() > lim["velocity"][i] + tol:
            out.append(f"{j.name} exceeds its velocity limit {lim['velocity'][i]:.4g} rad/s.")
        if np.abs(qdd[:, i]).max() > lim["acceleration"][i] + tol:
            out.append(f"{j.name} exceeds its acceleration limit {lim['acceleration'][i]:.4g} rad/s^2.")
    return out
