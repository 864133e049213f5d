"""A twin of the user's own robot: its effects measured from unloaded logs, and a twin run
compared with a real one statistic by statistic.

Every statistic is computed by one function, `run_stats`, on a real log and on a twin
recording alike, so a fitted twin is judged by the same numbers it was fitted to.

- friction: joint torque from the current (torque per ampere x current) minus the nominal
  rigid-body torque along the logged motion, fitted per joint on the samples where the joint
  moves: Coulomb sign(qd), viscous qd, an offset (the nominal gravity model's error),
  Stribeck exp(-(qd / 0.05)^2) sign(qd), the torque-dependent |tau_model| sign(qd) and
  tau_model itself (the rigid-body torque the nominal model misses, reported), and the
  position ripple at multiples of the gear ratio (on samples where it is below a third of
  the sample rate, so it does not alias);
- noise: the current's part above 4 Hz while moving; at rest (all joints slower than 0.01
  rad/s for 1 s or more, 0.3 s dropped at each end) its std and lag-1 autocorrelation;
- standstill: the current held beyond the gravity current at each rest, RMS over the rests
  (friction holds the arm where it stopped);
- the target current: the controller's torque per ampere and friction compensation,
  from target current = target torque / k + Coulomb sign(qd) / k + viscous qd / k + offset;
- the clock: the logger's mean period, the tick its stamps fall on, the share of long steps
  and of dropped samples; the decimals the log was written with.
"""

from __future__ import annotations

import json
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np

from payloadid.dynamics import Dynamics
from payloadid.dynamics.params import from_vector
from payloadid.errors import PayloadIDError
from payloadid.identification.physical import nearest_physical
from payloadid.recording.record import Recording
from payloadid.robots.spec import RobotSpec
from payloadid.sim.config import TwinConfig
from payloadid.sim.replay import trajectory_from, true_runs
from payloadid.sim.twin import MOVING_SPEED, Twin, ar1, arm_spec
from payloadid.signal.align import resample, too_few
from payloadid.signal.filters import butter_lowpass, central_difference

SCHEMA_VERSION = 1
REST_SPEED, REST_MIN, REST_EDGE = 0.01, 1.0, 0.3  # rad/s, s, s
NOISE_BAND = 4.0  # Hz: the current above this, while moving, counts as noise
STRIBECK_VELOCITY = 0.05  # rad/s, the twin's
MIN_MOVING = 50  # samples a joint must move in a run for its friction to be fitted
MODEL_SIZE, MODEL_MISMATCH = 0.05, 0.35  # joints whose target torque is 5 % of rated: ours within 35 % of it
HELD_FACTOR = 2.0  # torque held at rest beyond this many times the Coulomb level is not friction
SIGNIFICANT = 3.0  # a Stribeck or load term is kept where its coefficient is this many std above zero

# (key, what, unit) of the per-joint statistics, in table order
JOINT_STATS = (
    ("coulomb_nm", "Coulomb friction", "N.m"),
    ("viscous_nms", "viscous friction", "N.m s/rad"),
    ("noise_moving_a", "current noise while moving (above 4 Hz)", "A"),
    ("noise_rest_a", "current noise at rest", "A"),
    ("ar1_rest", "noise lag-1 autocorrelation at rest", ""),
    ("standstill_a", "standstill current beyond gravity (RMS over rests)", "A"),
    ("ripple_nm", "position ripple (largest order)", "N.m"),
    ("controller_gain", "controller torque per ampere / nominal", ""),
    ("target_coulomb_nm", "Coulomb compensation in the target current", "N.m"),
    ("target_viscous_nms", "viscous compensation in the target current", "N.m s/rad"),
)
JOINT_KEYS = {key for key, _, _ in JOINT_STATS}
CLOCK_STATS = (
    ("clock_period_s", "logger mean period", "s"),
    ("clock_tick_s", "tick the stamps fall on", "s"),
    ("long_step_share", "share of steps longer than the shortest common one", ""),
    ("drop_share", "share of dropped samples", ""),
    ("decimals", "decimals of the logged signals", ""),
)


def rest_segments(t: np.ndarray, qd: np.ndarray) -> list[tuple[int, int]]:
    """(start, stop) sample ranges where every joint rests for REST_MIN s, REST_EDGE s dropped at each end."""
    out = []
    for k, j in true_runs(np.abs(qd).max(1) < REST_SPEED):
        a = np.searchsorted(t, t[k] + REST_EDGE)
        b = np.searchsorted(t, t[j - 1] - REST_EDGE, side="right")
        if t[j - 1] - t[k] >= REST_MIN and b - a >= 20:
            out.append((int(a), int(b)))
    return out


def clock_stats(t: np.ndarray) -> dict:
    dt = np.diff(t)
    med = float(np.median(dt))
    dropped = dt > 1.6 * med
    step = np.round(dt[~dropped], 4)
    vals, counts = np.unique(step, return_counts=True)
    common = vals[counts >= 0.05 * step.size]
    tick = float(np.min(np.diff(common))) if common.size > 1 else float(common[0])
    return {"clock_period_s": float(dt[~dropped].mean()), "clock_tick_s": tick,
            "long_step_share": float(np.mean(step > common.min() + 1e-6)),
            "drop_share": float(dropped.sum() / max(dt.size, 1))}


def decimals(x: np.ndarray, most: int = 8) -> int | None:
    """The fewest decimals that reproduce every finite value, or None (more than `most`)."""
    x = np.asarray(x, float)
    x = x[np.isfinite(x)][:20000]
    for d in range(most + 1):
        if np.all(np.abs(x * 10**d - np.round(x * 10**d)) < 1e-6 * max(1.0, 10 ** (d - 4))):
            return d
    return None


def _ols(a: np.ndarray, y: np.ndarray):
    x, *_ = np.linalg.lstsq(a, y, rcond=None)
    r = y - a @ x
    dof = max(a.shape[0] - a.shape[1], 1)
    cov = np.linalg.pinv(a.T @ a) * (r @ r) / dof
    return x, np.sqrt(np.maximum(np.diag(cov), 0)), r


def controller_gains(spec: RobotSpec, rec: Recording) -> np.ndarray:
    """The controller's own torque per ampere / nominal per joint, from its target current and
    target torque (NaN where the log lacks them or the joint does not move)."""
    return _target(spec, rec)[0]


def _target(spec, rec):
    n = spec.dof
    gain, fc, fv, ok = (np.full(n, np.nan) for _ in range(4))
    s = rec.signals
    if "current_target" not in s or "torque_target" not in s or "qd" not in s:
        return gain, fc, fv, ok
    k = spec.torque_per_amp()
    for j in range(n):
        m = np.abs(s["qd"][:, j]) > MOVING_SPEED
        if m.sum() < MIN_MOVING:
            continue
        qd = s["qd"][m, j]
        a = np.column_stack([s["torque_target"][m, j], np.tanh(qd / 0.01), qd, np.ones(m.sum())])
        y = s["current_target"][m, j]
        x, se, r = _ols(a, y)
        if not x[0] > 0 or se[0] > 0.02 * x[0]:  # the target torque too small on this joint to tell its gain
            continue
        gain[j], fc[j], fv[j] = 1 / x[0] / k[j], x[1] / x[0], x[2] / x[0]
        ok[j] = 1 - r.var() / max(y.var(), 1e-30)
    return gain, fc, fv, ok


def _motion(rec: Recording):
    """The run on a uniform clock with its filtered velocity and acceleration (10 Hz, or 0.4 x
    the rate): (resampled run, rate, qd, qdd)."""
    rate = 1.0 / np.median(np.diff(rec.t))
    u = resample(rec, rate, signals=["q", "qd", "current"])
    cut = min(10.0, 0.4 * rate)
    qd = butter_lowpass(u.signals["qd"], rate, cut)
    return u, rate, qd, butter_lowpass(central_difference(qd, 1 / rate), rate, cut)


def run_stats(spec: RobotSpec, rec: Recording, gains, dyn: Dynamics | None = None,
              orders=TwinConfig.ripple_orders) -> dict:
    """Every statistic of one unloaded run (see the module docstring); per-joint values are
    arrays, NaN where the run cannot tell (a joint that does not move, no rest, no target)."""
    for need in ("q", "qd", "current"):
        if need not in rec.signals:
            raise PayloadIDError(f"{rec.meta.get('source', 'recording')}: a twin fit needs signal {need!r}.")
    n = spec.dof
    if rec.dof != n:
        raise PayloadIDError(f"{rec.meta.get('source', 'recording')} has {rec.dof} joints; robot {spec.name} has {n}.")
    too_few(rec, 10)  # as the pair's alignment asks
    dyn = dyn or Dynamics(spec)
    k = np.asarray(gains, float)
    t, s = rec.t, rec.signals
    clock = clock_stats(t)
    u, rate, qd_u, qdd_u = _motion(rec)
    tau_u = dyn.rnea(u.signals["q"], qd_u, qdd_u)
    # back to the logged samples, where the raw current and position carry the ripple
    tau = np.column_stack([np.interp(t, u.t, tau_u[:, j]) for j in range(n)])
    qd_s = np.column_stack([np.interp(t, u.t, qd_u[:, j]) for j in range(n)])
    fr = s["current"] * k - tau
    mismatch = np.full(n, np.nan)  # the controller's own model torque against ours, where it is logged
    if "torque_target" in s:
        tt = s["torque_target"]
        size = np.sqrt(np.mean(tt**2, 0))
        big = size > MODEL_SIZE * spec.limits()["effort"]
        mismatch[big] = (np.sqrt(np.mean((tau - tt) ** 2, 0)) / np.maximum(size, 1e-12))[big]
    hp = u.signals["current"] - butter_lowpass(u.signals["current"], rate, min(NOISE_BAND, 0.2 * rate))
    gear = np.array([j.gear_ratio for j in spec.joints])
    out = {key: np.full(n, np.nan) for key, _, _ in JOINT_STATS}
    out.update(model_mismatch=mismatch, model_torque_scale=np.full(n, np.nan), stribeck_nm=np.full(n, np.nan), stribeck_t=np.full(n, np.nan), load_share=np.full(n, np.nan),
               load_t=np.full(n, np.nan), friction_explained=np.full(n, np.nan),
               ripple_coef=np.full((n, len(orders), 2), np.nan))
    for j in range(n):
        m = np.abs(qd_s[:, j]) > MOVING_SPEED
        if m.sum() < MIN_MOVING or (qd_s[m, j] > 0).sum() < 10 or (qd_s[m, j] < 0).sum() < 10:
            continue
        v = qd_s[m, j]
        sg = np.sign(v)
        # the last column takes the rigid-body torque the nominal model misses (its inertias are not
        # this arm's), so that it is not read as friction
        cols = [sg, v, np.ones(v.size), np.exp(-(v / STRIBECK_VELOCITY) ** 2) * sg, np.abs(tau[m, j]) * sg, tau[m, j]]
        x, se, r = _ols(np.column_stack(cols), fr[m, j])
        out["model_torque_scale"][j] = x[5]
        out["coulomb_nm"][j], out["viscous_nms"][j] = x[0], x[1]
        out["stribeck_nm"][j], out["stribeck_t"][j] = x[3], x[3] / max(se[3], 1e-12)
        out["load_share"][j], out["load_t"][j] = x[4], x[4] / max(se[4], 1e-12)
        out["friction_explained"][j] = 1 - r.var() / max(fr[m, j].var(), 1e-30)
        # ripple on the residual, where h |qd| stays below a third of the sample rate
        h = gear[j] * np.asarray(orders)
        slow = np.abs(v) * h.max() / (2 * np.pi) < rate / 3
        if slow.sum() >= MIN_MOVING:
            qj = s["q"][m, j][slow]
            a = np.column_stack([np.ones(qj.size)] + [f(hh * qj) for hh in h for f in (np.sin, np.cos)])
            c, _, _ = _ols(a, r[slow])
            coef = c[1:].reshape(len(orders), 2)
            out["ripple_coef"][j] = coef
            out["ripple_nm"][j] = np.hypot(coef[:, 0], coef[:, 1]).max()
        mu = np.abs(u.signals["qd"][:, j]) > MOVING_SPEED
        out["noise_moving_a"][j] = hp[mu, j].std()
    rests = rest_segments(t, s["qd"])
    if rests:
        e = [s["current"][a:b] - s["current"][a:b].mean(0) for a, b in rests]
        pooled = np.vstack(e)
        out["noise_rest_a"] = pooled.std(0)
        lag = sum((x[1:] * x[:-1]).sum(0) for x in e)
        out["ar1_rest"] = lag / np.maximum((pooled**2).sum(0), 1e-30)
        held = []
        for a, b in rests:
            qm = s["q"][a:b].mean(0)
            g = dyn.rnea(qm[None], np.zeros((1, n)), np.zeros((1, n)))[0]
            held.append(s["current"][a:b].mean(0) - g / k)
        out["standstill_a"] = np.sqrt(np.mean(np.square(held), 0))
    gain, fc, fv, _ = _target(spec, rec)
    out["controller_gain"], out["target_coulomb_nm"], out["target_viscous_nms"] = gain, fc, fv
    dec = [decimals(s[x]) for x in ("q", "qd", "current")]
    out.update(clock, decimals=None if None in dec else max(dec), rests=len(rests), samples=int(t.shape[0]),
               duration_s=float(t[-1] - t[0]))
    return out


# prior std of the arm's own rigid body around the published one: mass 5 % (+ 0.05 kg), COM
# 1 cm, inertia 100 % (+ m x (2 cm)^2), rotor inertia 100 % (+ 1e-3 kg m^2). The runs fix the
# base parameters whatever these are; the prior holds the rest at the published values.
LINK_PRIOR = {"mass": 0.05, "com_m": 0.01, "inertia": 1.0, "armature": 1.0}
LINK_STEP = 2  # every 2nd sample of a run goes into the link fit
LOAD_PRIOR = 0.2  # prior std of the torque-dependent friction share


def _link_prior_std(dyn: Dynamics) -> np.ndarray:
    p, out = dyn.link_parameters(), []
    for j in range(dyn.nv):
        m, mc, i_o = p[10 * j], p[10 * j + 1:10 * j + 4], p[10 * j + 4:10 * j + 10]
        di = LINK_PRIOR["inertia"] * np.mean(i_o[[0, 2, 5]]) + m * 0.02**2
        out += [LINK_PRIOR["mass"] * m + 0.05, *(LINK_PRIOR["mass"] * np.abs(mc) + LINK_PRIOR["com_m"] * m)] + [di] * 6
    return np.array(out + list(LINK_PRIOR["armature"] * dyn.armature + 1e-3))


def fit_links(spec: RobotSpec, recs: list[Recording], gains, dyn: Dynamics | None = None):
    """The arm's own rigid body (link parameters and rotor inertias) from its unloaded runs.

    Torque from the current (gains x current) = link regressor @ theta + armature x qdd
    + per run and joint Coulomb sign(qd), viscous qd and an offset + a torque-dependent
    friction share |tau_model| sign(qd) per joint (tau_model from the first pass, so no
    measured signal sits in a column), on the samples where each joint moves; weighted per
    joint by the first pass's residual; a Gaussian prior (LINK_PRIOR) around the published
    parameters; each link then made physical (nearest in its posterior metric). Returns
    (links for TwinConfig.links, armature, report): the report has, per joint, the RMS
    torque residual on each run left out of the fit (friction refitted on it) with the
    published and with the fitted rigid body.
    """
    dyn = dyn or Dynamics(spec)
    n, k = spec.dof, np.asarray(gains, float)
    p0 = np.concatenate([dyn.link_parameters(), dyn.armature])
    npar = p0.size
    prior = np.concatenate([1 / _link_prior_std(dyn) ** 2, np.full(n, 1 / LOAD_PRIOR**2)])
    data = []
    for rec in recs:
        u, _, qd, qdd = _motion(rec)
        sl = slice(None, None, LINK_STEP)
        q, qd, qdd = u.signals["q"][sl], qd[sl], qdd[sl]
        y = np.concatenate([dyn.regressor(q, qd, qdd), dyn.armature_regressor(qdd)], 2)  # (N, n, npar)
        joints = []  # per joint: its moving rows, the sign of qd there, and its friction columns' basis
        for j in range(n):
            m = np.abs(qd[:, j]) > MOVING_SPEED
            v = qd[m, j]
            joints.append(None if m.sum() < MIN_MOVING else
                          (m, np.sign(v), np.linalg.qr(np.column_stack([np.sign(v), v, np.ones(v.size)]))[0]))
        data.append((y, u.signals["current"][sl] * k - y @ p0, joints))

    def grams(delta, sigma):
        """Per run and joint: Gram, right-hand side and sum of squares, the run's own friction
        columns projected out; columns: link and rotor parameters, then the load shares."""
        out = []
        for y, r, joints in data:
            tau = y @ (p0 + delta)
            per = []
            for j, cell in enumerate(joints):
                if cell is None:
                    per.append(None)
                    continue
                m, sg, q_f = cell
                a = np.zeros((sg.size, npar + n))
                a[:, :npar] = y[m, j]
                a[:, npar + j] = np.abs(tau[m, j]) * sg
                a_p = (a - q_f @ (q_f.T @ a)) / sigma[j]
                r_p = (r[m, j] - q_f @ (q_f.T @ r[m, j])) / sigma[j]
                per.append((a_p.T @ a_p, a_p.T @ r_p, float(r_p @ r_p), int(sg.size)))
            out.append(per)
        return out

    def solve(gs, skip=None):
        g = np.diag(prior).astype(float)
        b = np.zeros(npar + n)
        for i, per in enumerate(gs):
            for cell in per:
                if cell is not None and i != skip:
                    g += cell[0]
                    b += cell[1]
        return np.linalg.solve(g, b), g

    def sse(cell, x):  # sum of squares of a cell's residual at parameters x
        g, b, yy, _ = cell
        return yy - 2 * x @ b + x @ g @ x

    sigma = np.ones(n)
    gs = grams(np.zeros(npar), sigma)
    x, _ = solve(gs)
    # per-joint residual of the first pass sets the weights; its torque builds the load column
    ss, cnt = np.zeros(n), np.zeros(n)
    for per in gs:
        for j, cell in enumerate(per):
            if cell is not None:
                ss[j] += sse(cell, x)
                cnt[j] += cell[3]
    sigma = np.sqrt(np.maximum(ss, 1e-12) / np.maximum(cnt, 1))
    gs = grams(x[:npar], sigma)
    x, g = solve(gs)
    held = {"published": np.zeros(n), "fitted": np.zeros(n)}
    if len(recs) > 1:  # each run left out in turn
        tot = np.zeros((2, n))
        for i, per in enumerate(gs):
            xi, _ = solve(gs, skip=i)
            for j, cell in enumerate(per):
                if cell is not None:
                    tot[0, j] += cell[2]
                    tot[1, j] += sse(cell, xi)
        for row, key in enumerate(("published", "fitted")):
            held[key] = np.sqrt(np.maximum(tot[row], 0) / np.maximum(cnt, 1)) * sigma
    cov = np.linalg.inv(g)[:npar, :npar]
    p = p0 + x[:npar]
    links, moved = [], []
    for j in range(n):
        sl = slice(10 * j, 10 * j + 10)
        pj, dist = nearest_physical(p[sl], np.linalg.inv(cov[sl, sl]))
        m, c, i_c = from_vector(pj, f"link {j + 1}")
        links.append((m, *c, i_c[0, 0], i_c[1, 1], i_c[2, 2], i_c[0, 1], i_c[0, 2], i_c[1, 2]))
        moved.append(dist)
    armature = np.maximum(p[10 * n:], 0.0)
    report = {"held_out_rms_nm": {key: v.tolist() for key, v in held.items()},
              "load_share": x[npar:].tolist(), "physical_move": moved,
              "mass_kg": [l[0] for l in links], "armature": armature.tolist()}
    return tuple(tuple(float(v) for v in l) for l in links), tuple(float(a) for a in armature), report


def _median(stats: list[dict], key: str) -> np.ndarray:
    a = np.array([s[key] for s in stats], float)
    with np.errstate(all="ignore"):
        return np.nanmedian(a, 0) if np.isfinite(a).any() else np.full(a.shape[1:], np.nan)


def _hp_gain(rho: float, rate: float) -> float:
    """std of AR(1) noise above NOISE_BAND over its whole std (a fixed seeded sequence)."""
    x = ar1(np.random.default_rng(12345).standard_normal(20000), rho)
    return float((x - butter_lowpass(x, rate, min(NOISE_BAND, 0.2 * rate))).std() / x.std())


def _jitter_for(period: float, tick: float, long_share: float) -> float:
    """The logger jitter whose clock gives the measured share of long steps (grid search)."""
    best, out = np.inf, 0.0
    rng = np.random.default_rng(7)
    k = np.arange(4000)
    for sd in tick * np.array([0.0, 0.1, 0.2, 0.35, 0.5, 0.75, 1.0, 1.5]):
        st = np.ceil((k * period + sd * rng.standard_normal(k.size)) / tick - 1e-9)
        dt = np.diff(np.unique(st)) * tick
        share = np.mean(dt > dt.min() + 1e-9) if dt.size else 0.0
        if abs(share - long_share) < best - 1e-3:
            best, out = abs(share - long_share), float(sd)
    return out


def fit_twin(spec: RobotSpec, recs: list[Recording], gains=None, names=None, base: TwinConfig | None = None,
             refine: bool = True, links: bool = True) -> tuple[TwinConfig, dict]:
    """A twin of this robot from its unloaded runs. gains: the torque per ampere (from a
    reference-mass calibration); without it, the controller's own ratio read from the target
    current and torque (or the nominal one where the log has neither). refine: one twin run of
    the longest log to set the noise level while moving (the twin's controller adds its own).
    links: the arm's own rigid body (fit_links); its friction and standstill statistics are
    then taken against that body (False: the published links)."""
    if not recs:
        raise PayloadIDError("fit-twin needs at least one unloaded run.")
    names = names or [r.meta.get("source", f"run {i + 1}") for i, r in enumerate(recs)]
    n = spec.dof
    for r, name in zip(recs, names):
        if r.dof != n:
            raise PayloadIDError(f"{name} has {r.dof} joints; robot {spec.name} has {n}.")
    k_nom = spec.torque_per_amp()
    ctrl = np.array([controller_gains(spec, r) for r in recs])
    with np.errstate(all="ignore"):
        ctrl_med = np.nanmedian(ctrl, 0) if np.isfinite(ctrl).any() else np.full(n, np.nan)
    if gains is not None:
        k, gain_source = np.asarray(gains, float), "calibration"
    else:
        k = np.where(np.isfinite(ctrl_med), k_nom * np.nan_to_num(ctrl_med, nan=1.0), k_nom)
        gain_source = "controller" if np.isfinite(ctrl_med).all() else "nominal"
    dyn = Dynamics(spec)
    stats = [run_stats(spec, r, k, dyn) for r in recs]
    _check_model(spec, stats, names)
    moved = np.array([np.isfinite(s["coulomb_nm"]) for s in stats])
    for j in range(n):
        if not moved[:, j].any():
            raise PayloadIDError(f"joint {j + 1} ({spec.joints[j].name}) moves too little in every run (at least "
                                 f"{MIN_MOVING} samples faster than {MOVING_SPEED:g} rad/s in both directions) to fit "
                                 "its friction.")
    _check_held(spec, stats, names, k, np.maximum(_median(stats, "coulomb_nm"), 0))
    body, link_report = {}, None
    if links:
        own, armature, link_report = fit_links(spec, recs, k, dyn)
        link_report["beyond_published_share"] = _median(stats, "model_torque_scale").tolist()
        body = {"links": own, "armature": armature}
        dyn = Dynamics(arm_spec(spec, TwinConfig(**body)))
        stats = [run_stats(spec, r, k, dyn) for r in recs]
    fc, fv = np.maximum(_median(stats, "coulomb_nm"), 0), np.maximum(_median(stats, "viscous_nms"), 0)
    keep = lambda key, tkey: np.where((_median(stats, tkey) > SIGNIFICANT) & (_median(stats, key) > 0),  # noqa: E731
                                      _median(stats, key), 0.0)
    fs, lf = keep("stribeck_nm", "stribeck_t"), keep("load_share", "load_t")
    with np.errstate(all="ignore"):
        c_all = np.array([s["coulomb_nm"] for s in stats])
        spread = float(np.nanmedian(np.nanstd(c_all, 0) / np.nanmean(c_all, 0))) if len(recs) > 1 else 0.0
        coefs = np.array([s["ripple_coef"] for s in stats])  # (runs, n, orders, 2)
        ripple = np.nanmean(coefs, 0)
        # the phase from the mean over runs, the amplitude the runs' median (a phase that wanders
        # between runs would shrink a plain mean)
        amp = np.nanmedian(np.hypot(coefs[..., 0], coefs[..., 1]), 0)
        ripple = ripple * (amp / np.maximum(np.hypot(ripple[..., 0], ripple[..., 1]), 1e-12))[..., None]
    ripple = np.nan_to_num(ripple)
    rho = np.clip(np.nan_to_num(_median(stats, "ar1_rest"), nan=0.0), 0.0, 0.98)
    rest = _median(stats, "noise_rest_a")
    rate = 1.0 / float(np.median([s["clock_period_s"] for s in stats]))
    hp = np.array([_hp_gain(r, rate) for r in rho])
    moving = _median(stats, "noise_moving_a") / hp
    rest = np.where(np.isfinite(rest), rest, moving)
    period = float(np.median([s["clock_period_s"] for s in stats]))
    tick = float(np.median([s["clock_tick_s"] for s in stats]))
    long_share = float(np.median([s["long_step_share"] for s in stats]))
    dec = [s["decimals"] for s in stats]
    tgt_c, tgt_v = _median(stats, "target_coulomb_nm"), _median(stats, "target_viscous_nms")
    has_target = bool(np.isfinite(tgt_c).all())
    cfg = replace(
        base or TwinConfig(), gain_error=0.0, efficiency_motoring=None, efficiency_braking=None,
        temperature_drift=False, coulomb_nm=tuple(fc), viscous_nms=tuple(fv), stribeck_nm=tuple(fs),
        load_friction_joints=tuple(lf), friction_spread=round(spread, 4), noise_rest=tuple(rest),
        noise_moving=tuple(moving), noise_ar1_joints=tuple(rho), ripple_nm=tuple(tuple(r.ravel()) for r in ripple),
        gain_scales=tuple(k / k_nom), controller_gain_scales=tuple(np.nan_to_num(ctrl_med, nan=1.0)),
        target_coulomb_nm=tuple(np.maximum(tgt_c, 0)) if has_target else None,
        target_viscous_nms=tuple(np.maximum(tgt_v, 0)) if has_target else None,
        clock_period=period if tick < period * 0.6 else None, clock_tick=tick if tick < period * 0.6 else None,
        clock_jitter=_jitter_for(period, tick, long_share) if tick < period * 0.6 else 0.0,
        timing_jitter=0.0, drop_rate=float(np.median([s["drop_share"] for s in stats])),
        log_decimals=None if None in dec else max(set(dec), key=lambda d: (dec.count(d), -d)), stick=True, **body)
    report = {"runs": [dict(_jsonable(s), file=str(nm)) for s, nm in zip(stats, names)],
              "gain_source": gain_source, "torque_per_amp": k.tolist(),
              "range": {key: _range(stats, key) for key, _, _ in JOINT_STATS},
              "range_clock": {key: _range(stats, key, scalar=True) for key, _, _ in CLOCK_STATS},
              "links": link_report}
    if refine:
        cfg = _refine(spec, cfg, recs, stats, k, dyn, hp, report, names)
    return cfg, report


def _check_model(spec, stats, names):
    """The controller logs its own model's torque: on joints where it is large, ours must be
    close to it, or the logs are of another robot."""
    for st, name in zip(stats, names):
        mm = st["model_mismatch"]
        if np.isfinite(mm).any() and np.nanmax(mm) > MODEL_MISMATCH:
            j = int(np.nanargmax(mm))
            raise PayloadIDError(f"{name}: the controller's own target torque differs from robot {spec.name}'s model "
                                 f"by {mm[j] * 100:.0f} % on joint {j + 1} (at most {MODEL_MISMATCH * 100:.0f} % for "
                                 f"the same robot); is this a log of {spec.name}?")


def _check_held(spec, stats, names, k, fc):
    """Friction can hold the arm against at most about its Coulomb level; far more torque held at
    rest beyond the model's gravity means the model is not this arm's (another robot, a payload)."""
    for st, name in zip(stats, names):
        held = st["standstill_a"] * k
        bound = HELD_FACTOR * fc + 0.02 * spec.limits()["effort"]
        bad = np.where(np.isfinite(held) & (held > bound))[0]
        if bad.size:
            j = int(bad[np.argmax((held - bound)[bad])])
            raise PayloadIDError(
                f"{name}: at rest joint {j + 1} holds {held[j]:.1f} N.m beyond the gravity of robot {spec.name}'s "
                f"model, more than its friction (about {fc[j]:.1f} N.m) could hold; is this an unloaded run of "
                f"{spec.name}?")


INTEGRAL_GRID = (0.0, 1.0, 2.0, 5.0, 10.0)  # rad/s, the drive's integral corner tried by _refine


def _refine(spec, cfg, recs, stats, k, dyn, hp, report, names):
    """Two settings need the twin's own controller: its integral action (which, with static
    friction, sets the current held at standstill) and the noise level while moving (the
    controller adds current of its own). The longest run is simulated for each integral
    corner in INTEGRAL_GRID; the one whose standstill currents are closest to the runs'
    median (in log ratio) is kept, and the noise corrected by what that twin run adds."""
    longest = int(np.argmax([r.t[-1] - r.t[0] for r in recs]))
    keys = ("standstill_a", "noise_rest_a")  # integral action that holds the arm must not make it hunt at rest
    targets = [_median(stats, key) for key in keys]
    best, scores = None, {}
    for wi in INTEGRAL_GRID:
        c = replace(cfg, pd_integral=wi)
        st = run_stats(spec, simulate_like(spec, c, recs[longest]), k, dyn)
        score = 0.0
        for key, target in zip(keys, targets):
            ok = np.isfinite(target) & np.isfinite(st[key]) & (target > 0)
            if ok.any():
                score += float(np.mean(np.log(np.maximum(st[key][ok], 1e-6) / target[ok]) ** 2))
        scores[wi] = score
        if best is None or score < best[0]:
            best = (score, c, st)
    report["integral_scores"] = {f"{w:g}": v for w, v in scores.items()}
    _, cfg, st = best
    twin_hp, real_hp = st["noise_moving_a"], stats[longest]["noise_moving_a"]
    ok = np.isfinite(twin_hp) & np.isfinite(real_hp)
    moving = np.asarray(cfg.noise_moving)
    var = moving**2 + np.where(ok, real_hp**2 - twin_hp**2, 0.0) / hp**2
    report["refined_on"] = str(names[longest])
    return replace(cfg, noise_moving=tuple(np.sqrt(np.maximum(var, (0.2 * moving) ** 2))))


def _range(stats, key, scalar=False):
    a = np.array([np.nan if s[key] is None else s[key] for s in stats], float)
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a statistic no run could tell stays NaN
        lo, hi = np.nanmin(a, 0), np.nanmax(a, 0)
    return [float(lo), float(hi)] if scalar else [lo.tolist(), hi.tolist()]


def _jsonable(d: dict) -> dict:
    return {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in d.items()}


def simulate_like(spec: RobotSpec, cfg: TwinConfig, rec: Recording, seed: int = 0, payload=None, run: int = 0):
    """The twin running what the recording's arm did (its positions as a spline), unloaded."""
    traj, _ = trajectory_from(rec)
    return Twin(spec, cfg, seed=seed).run(traj, payload, run=run, rate=1.0 / np.median(np.diff(rec.t)),
                                          scenario="replay")


def compare(spec: RobotSpec, cfg: TwinConfig, rec: Recording, ranges: dict | None = None, seed: int = 0) -> list[dict]:
    """Real vs twin on one run: a row per statistic (and joint), with whether the twin is within
    25 % of the real value or inside the run-to-run range of the runs the twin was fitted on.
    Both are taken against the twin's own rigid body (the published one unless it has links),
    as the fit took them."""
    k = spec.torque_per_amp() * (1.0 if cfg.gain_scales is None else np.asarray(cfg.gain_scales))
    dyn = Dynamics(arm_spec(spec, cfg))
    real = run_stats(spec, rec, k, dyn)
    twin = run_stats(spec, simulate_like(spec, cfg, rec, seed), k, dyn)
    ranges = ranges or {}
    rows = []
    for key, what, unit in JOINT_STATS + CLOCK_STATS:
        per_joint = key in JOINT_KEYS
        rv, tv = np.atleast_1d(np.asarray(real[key], float)), np.atleast_1d(np.asarray(twin[key], float))
        rg = ranges.get(key)
        for j in range(rv.shape[0]):
            lo_hi = None
            if rg is not None:
                lo_hi = (rg[0][j], rg[1][j]) if per_joint else tuple(rg)
            a, b = rv[j], tv[j]
            within = bool(np.isfinite(a) and np.isfinite(b) and abs(b - a) <= 0.25 * abs(a) + 1e-12)
            inside = bool(lo_hi is not None and np.isfinite(b) and lo_hi[0] <= b <= lo_hi[1])
            rows.append({"stat": key, "what": what, "unit": unit, "joint": j + 1 if per_joint else None,
                         "within_25pct": within if np.isfinite(a) and np.isfinite(b) else None,
                         "real": None if not np.isfinite(a) else float(a),
                         "twin": None if not np.isfinite(b) else float(b),
                         "run_range": None if lo_hi is None else [float(x) for x in lo_hi],
                         "ok": within or inside if np.isfinite(a) and np.isfinite(b) else None})
    return rows


def write_twin(path, spec: RobotSpec, cfg: TwinConfig, report: dict) -> None:
    Path(path).write_text(json.dumps({"kind": "payloadid twin", "schema_version": SCHEMA_VERSION,
                                      "robot": spec.name, "config": cfg.to_dict(), "report": report}, indent=1))
