"""The online estimator: the payload's mass and centre of mass from a stream, on a window
that slides at a set hop.

The arm's own torque along any motion comes from a baseline: its base parameters (links,
rotor inertia, friction) fitted on an unloaded run (identification.basefit, as PD does).
What the measured torque has beyond it is the payload's, Y(q, qd, qdd) theta with
theta = [m, m c] in the flange frame, solved by weighted least squares over the window,
together with a per-joint Coulomb and viscous friction change since the baseline's run
(weak prior; see friction_drift).

The stated std holds every part we can name: the window's noise (raised by its own
chi-square when the residuals are larger than the baseline's, and by (1 + rho) / (1 - rho)
for the residuals' correlation rho from row to row), the baseline's parameter
covariance carried through the solve, the gain calibration's errors, and static friction
at joints that rest (their torque is then only known to within the Coulomb level, so those
rows count for less). A weak prior on theta (centred on the configured payload, std twice
the rated payload) keeps a motion that hardly excites the payload solvable: it then widens
the interval instead of giving a confident wrong mass. `excitation` is 1 / condition
number of the window's equilibrated information (0: nothing to tell mass and COM apart).

Nothing is shared between estimators: each owns its Dynamics (Pinocchio data is not
thread-safe) and its ring buffers, allocated once.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from payloadid.dynamics.base import full_regressor
from payloadid.dynamics.model import Dynamics
from payloadid.errors import PayloadIDError, read_json_file
from payloadid.identification.basefit import identify_base
from payloadid.identification.calibration import Calibration, nominal_gain_terms
from payloadid.identification.classical import resolve_gains
from payloadid.live.config import MonitorConfig
from payloadid.identification.design import COULOMB_WIDTH, as_spec, base_for, torque_friction
from payloadid.recording.record import Recording
from payloadid.recording.sources import Block, SourceError
from payloadid.signal.causal import CausalStates
from payloadid.signal.prepare import SignalConfig, drive_torque, prepare

BASELINE_SCHEMA = 1
P = 4  # [m, m cx, m cy, m cz]
SETTLE_PERIODS = 3.0  # after a (re)start the filters settle for this many cut-off periods
MIN_FILL = 0.75  # share of a full window's rows an estimate needs (a gap and the filters' settling cost rows)
RATE_TOLERANCE = 0.1  # a stream may run this share faster or slower than what it is compared with


def check_stream_rate(rate: float, ref_rate: float, what: str, hint: str = "") -> None:
    """One sentence when the stream's rate is more than RATE_TOLERANCE off ref_rate; what
    says where ref_rate comes from ("the baseline was fitted at")."""
    if abs(rate / ref_rate - 1) > RATE_TOLERANCE:
        raise SourceError(f"the stream runs at {rate:.4g} Hz; {what} {ref_rate:.4g} Hz{hint}.")


@dataclass
class Baseline:
    """The unloaded arm's model for a stream: base parameters fitted on an unloaded run,
    with the gains and signal settings it was made with."""
    robot: str
    beta: list[float]  # base parameters [links | armature | friction] then per-joint load friction
    cov: list[list[float]]
    residual_std_nm: list[float]  # per joint, what the fit leaves
    coulomb_nm: list[float]  # per joint: the torque static friction may hold at rest
    viscous_nms: list[float]  # per joint, N.m per rad/s: the scale of its drift while the joints warm
    gains: list[float]  # N.m/A per joint
    gain_terms: list[tuple[list[float], float]]  # (f, variance): the gains' independent errors
    rate_hz: float  # the unloaded run's sample rate; a stream must match it
    cutoff_hz: float = 10.0
    source: str = ""
    schema_version: int = BASELINE_SCHEMA
    notes: list[str] = field(default_factory=list)
    braking: list[float] | None = None  # the calibration's braking ratios (signal.prepare.drive_torque); None: 1

    @classmethod
    def fit(cls, robot, unloaded: Recording, gains=None, calibration: Calibration | None = None,
            cutoff: float = 10.0) -> "Baseline":
        spec = as_spec(robot)
        if unloaded.dof != spec.dof:
            raise PayloadIDError(f"{unloaded.meta.get('source', 'the unloaded run')} has {unloaded.dof} joints; "
                                 f"{spec.name} has {spec.dof}.")
        notes: list[str] = []
        g = resolve_gains(spec, gains, calibration, notes)
        nv = spec.dof
        braking = None if calibration is None else calibration.braking
        terms = calibration.drive_terms() if calibration is not None else nominal_gain_terms(spec)
        # a braking ratio's error taken as if every row braked: the window's rows are not sorted by it (an upper bound)
        terms = [(f[:nv] + f[nv:] if len(f) > nv else f, var) for f, var in terms]
        m = prepare(unloaded, SignalConfig(cutoff=cutoff))
        fit = identify_base(spec, m, g, "wls", (), load_friction=True, braking=braking)
        bp = base_for(spec)
        coul, visc = np.zeros(nv), np.zeros(nv)
        for j in range(nv):  # the Coulomb and viscous columns are base parameters of their own
            for out, k in ((coul, 0), (visc, 1)):
                hit = np.flatnonzero(bp.independent == 11 * nv + 3 * j + k)
                out[j] = abs(fit.beta[hit[0]]) if hit.size else 0.0
        return cls(spec.name, [float(x) for x in fit.beta], np.asarray(fit.cov).tolist(),
                   [float(x) for x in fit.residual_std], coul.tolist(), visc.tolist(), [float(x) for x in g],
                   [([float(v) for v in f], float(var)) for f, var in terms], float(unloaded.rate), float(cutoff),
                   str(unloaded.meta.get("source", "")), notes=notes,
                   braking=None if braking is None else [float(x) for x in braking])

    def write(self, path) -> None:
        Path(path).write_text(json.dumps(asdict(self), indent=1) + "\n")

    @classmethod
    def read(cls, path) -> "Baseline":
        p = Path(path)
        d = read_json_file(p, "baseline", ("robot", "beta"))
        if d.get("schema_version", 0) > BASELINE_SCHEMA:
            raise PayloadIDError(f"{p}: baseline schema {d['schema_version']} is newer than this payloadid reads.")
        try:
            return cls(**d)
        except TypeError as e:
            raise PayloadIDError(f"{p}: baseline file has unexpected fields ({e}).") from None


@dataclass
class Estimate:
    t: float  # s, the source's clock at the window's newest row
    mass_kg: float
    mass_std_kg: float  # everything: noise, the baseline's and the gains' errors
    mass_noise_std_kg: float  # the window's noise alone: what differs between two windows of one payload
    com_m: list[float] | None  # None: the estimator tells no centre of mass (a network)
    com_std_m: list[float] | None
    excitation: float | None  # 1 / condition number of the equilibrated information, 0..1
    rows: int  # samples in the window
    chi2: float | None  # residual chi-square per degree of freedom

    def to_dict(self) -> dict:
        return asdict(self)


class OnlineEstimator:
    """push(block) -> the estimates due. Settings: window_s of rows, one estimate every
    hop_s; rows are taken at about 2 x the cut-off (the offline decimation), so that their
    noise is nearly white."""

    def __init__(self, robot, baseline: Baseline, window_s: float = MonitorConfig.window_s,
                 hop_s: float = MonitorConfig.hop_s,
                 configured: tuple[float, tuple] | None = None, rate: float | None = None, order: int = 2,
                 friction_drift: float = MonitorConfig.friction_drift):
        self.spec = as_spec(robot)
        if baseline.robot != self.spec.name:
            raise PayloadIDError(f"the baseline was fitted on robot {baseline.robot!r}, not {self.spec.name!r}.")
        if not 0 < hop_s <= window_s:
            raise PayloadIDError(f"the hop ({hop_s} s) must be positive and not longer than the window ({window_s} s).")
        self.baseline, self.window_s, self.hop_s, self.order = baseline, window_s, hop_s, order
        self.rate = float(rate or baseline.rate_hz)
        check_stream_rate(self.rate, baseline.rate_hz, "the baseline was fitted at",
                          " (record the unloaded run at the stream's rate)")
        self.dyn = Dynamics(self.spec)  # our own: Pinocchio data is not shared between threads
        self.bp = base_for(self.spec)
        nv = self.nv = self.spec.dof
        self.beta = np.asarray(baseline.beta)
        self.r = self.bp.rank
        self.cov_beta = np.asarray(baseline.cov)
        self.var0 = np.asarray(baseline.residual_std_nm) ** 2
        self.coulomb = np.asarray(baseline.coulomb_nm)
        # with friction_drift, per joint a Coulomb and a viscous change join the payload in each
        # window's solve, with a prior of that fraction of the baseline's values: the joints warm
        # (and friction falls) after the unloaded run was made
        self.friction_drift = friction_drift
        self.k = P + (2 * nv if friction_drift > 0 else 0)
        effort = np.array([j.effort for j in self.spec.joints])
        self._drift_std = np.concatenate([np.maximum(friction_drift * self.coulomb, 0.005 * effort),
                                          np.maximum(friction_drift * np.asarray(baseline.viscous_nms),
                                                     0.005 * effort)])
        self.gains = np.asarray(baseline.gains)
        self.braking = None if baseline.braking is None else np.asarray(baseline.braking)
        self._f = np.array([f for f, _ in baseline.gain_terms], float).reshape(-1, nv)  # (terms, nv)
        self._v = np.array([v for _, v in baseline.gain_terms], float)
        self.step = max(1, int(round(self.rate / (2 * baseline.cutoff_hz))))
        cap = int(np.ceil(window_s * self.rate / self.step)) + 1
        self.cap = cap
        # ring buffers, allocated once
        self._t = np.full(cap, -np.inf)
        k = self.k
        self._a = np.zeros((cap, nv, k, k))  # per row and joint Y_j' Y_j / var_j
        self._c = np.zeros((cap, k))
        self._s = np.zeros(cap)
        self._d = np.zeros((cap, k, len(self.beta)))  # Y' W / var: how a baseline error moves theta
        self._n = np.zeros(cap, int)
        self._y = np.zeros((cap, nv, k))  # rows and right-hand sides, whitened: the residuals' correlation
        self._b = np.zeros((cap, nv))
        self._head = 0
        self._count = 0
        self.set_configured(configured)
        self._stage = np.empty((max(8, int(4 * hop_s * self.rate)), 1 + 3 * nv))  # samples not yet filtered
        self._staged = 0
        self.reset_filters()
        self._process_every = max(self.step, int(hop_s * self.rate / 4))
        self._due = None  # source time of the next estimate
        self._last_estimate = -np.inf  # newest row time of the last estimate

    def set_configured(self, configured) -> None:
        rated = self.spec.rated_payload
        self.theta0 = np.zeros(self.k)
        if configured is not None:
            m, c = configured
            self.theta0[:P] = [m, *(m * np.asarray(c, float))]
        prior_std = np.concatenate([[2 * rated], [0.6 * rated] * 3, self._drift_std[:self.k - P]])
        self.prior = np.diag(1 / prior_std**2)

    def reset_filters(self) -> None:
        """After a gap: the filters start again; the rows already in the window stay. The
        samples staged before the gap go through the old filters first: the new ones must
        not start on them and then run across the gap's jump."""
        self._process()  # nothing staged yet at the start
        self.states = CausalStates(self.rate, self.nv, self.baseline.cutoff_hz, self.order)
        self._k = 0  # rows since the reset (for the decimation phase)
        self._settle_until = None  # rows before this time carry the filters' start-up and are not used

    @property
    def delay_s(self) -> float:
        return self.states.delay_s + 1.0 / self.rate

    def push(self, block: Block) -> list[Estimate]:
        """Stage the block's samples; the filters and regressors run a quarter hop at a time,
        on all the samples staged (a block of one sample costs a copy). A block that spans
        several hops (a burst after a stall) gives each hop its own estimate."""
        if block.dof != self.nv:
            raise SourceError(f"the stream has {block.dof} joints; {self.spec.name} has {self.nv}.")
        n = len(block.t)
        if n > self._process_every:
            out = []
            for i in range(0, n, self._process_every):
                s = slice(i, i + self._process_every)
                out += self.push(Block(block.t[s], block.q[s], block.qd[s], block.current[s], block.payload,
                                       block.received))
            return out
        if self._staged + n > self._stage.shape[0]:
            self._process()
            if n > self._stage.shape[0]:
                self._stage = np.empty((n, 1 + 3 * self.nv))
        st = self._stage[self._staged:self._staged + n]
        st[:, 0] = block.t
        st[:, 1:1 + self.nv], st[:, 1 + self.nv:1 + 2 * self.nv], st[:, 1 + 2 * self.nv:] = block.q, block.qd, block.current
        self._staged += n
        if self._due is None:
            self._due = float(block.t[0]) + self.hop_s
        out = []
        if self._staged >= self._process_every:  # a quarter hop at a time: less work left for the estimate's push
            self._process()
        if block.t[-1] >= self._due:
            self._process()
            newest = self._t[(self._head - 1) % self.cap]
            slack = (self.step + 1.5) / self.rate  # rows come every step
            if self._count and newest >= self._due - slack:
                # the window must be full (nearly, after a short gap): no estimate from a few rows
                held = np.count_nonzero(self._t > newest - self.window_s)
                full = (newest - self._first >= self.window_s - slack
                        and held >= MIN_FILL * self.window_s * self.rate / self.step)
                # after a gap the next hop on the grid may fall just after the resume: not half a hop
                # after the last estimate
                if full and newest - self._last_estimate >= 0.5 * self.hop_s:
                    out.append(self.estimate())
                    self._last_estimate = newest
                while self._due <= newest + slack:  # hops that fell in a gap get no estimate of their own
                    self._due += self.hop_s
        return out

    def _process(self) -> None:
        if not self._staged:
            return
        st, nv = self._stage[:self._staged], self.nv
        self._staged = 0
        t, q, qd, qdd, cur = self.states(st[:, 0], st[:, 1:1 + nv], st[:, 1 + nv:1 + 2 * nv], st[:, 1 + 2 * nv:])
        if t.size:
            if self._settle_until is None:
                self._settle_until = t[0] + SETTLE_PERIODS / self.baseline.cutoff_hz
            keep = ((self._k + np.arange(t.size)) % self.step == 0) & (t >= self._settle_until)
            self._k += t.size
            if keep.any():
                self._add_rows(t[keep], q[keep], qd[keep], qdd[keep], cur[keep])

    def _add_rows(self, t, q, qd, qdd, cur) -> None:
        nv, r = self.nv, self.r
        w = full_regressor(self.dyn, q, qd, qdd, with_armature=True, with_friction=False)  # (m, nv, 11 nv)
        y = (w[:, :, 10 * (nv - 1):10 * nv] @ self.dyn.flange_map)[:, :, :P]  # (m, nv, 4)
        fr = self.dyn.friction_regressor(qd, COULOMB_WIDTH)  # (m, nv, 3 nv): [Coulomb, viscous, offset] per joint
        if self.k > P:  # the friction-drift columns beside the payload's: (m, nv, 4 + 2 nv)
            y = np.concatenate([y, fr[:, :, 0::3], fr[:, :, 1::3]], axis=-1)
        wb = np.concatenate([w, fr], axis=-1)[..., self.bp.independent]
        model = wb @ self.beta[:r]
        wl = torque_friction(model, qd)  # (m, nv, nv)
        wf = np.concatenate([wb, wl], axis=-1)  # (m, nv, r + nv)
        b = drive_torque(cur, qd, self.gains, self.braking) - (model + wl @ self.beta[r:])  # what the payload adds, N.m
        rest = 1 - np.abs(np.tanh(qd / COULOMB_WIDTH))
        var = self.var0 + (self.coulomb * rest) ** 2  # (m, nv)
        yw = y / var[..., None]  # (m, nv, k)
        m = t.size
        if m > self.cap:  # only the newest rows fit
            t, y, yw, b, var, wf, m = t[-self.cap:], y[-self.cap:], yw[-self.cap:], b[-self.cap:], var[-self.cap:], \
                wf[-self.cap:], self.cap
        idx = (self._head + np.arange(m)) % self.cap
        self._t[idx] = t
        self._a[idx] = yw[..., :, None] * y[..., None, :]
        self._c[idx] = np.einsum("mja,mj->ma", yw, b)
        self._s[idx] = np.einsum("mj,mj->m", b, b / var)
        self._d[idx] = np.einsum("mja,mjk->mak", yw, wf)
        self._n[idx] = nv
        sd = np.sqrt(var)
        self._y[idx] = y / sd[..., None]
        self._b[idx] = b / sd
        if self._count == 0:
            self._first = float(t[0])
        self._head = (self._head + m) % self.cap
        self._count = min(self._count + m, self.cap)

    def _correlation(self, sel, theta) -> float:
        """(1 + rho) / (1 - rho) for the residuals' lag-one correlation rho between rows (per
        joint, averaged): the rows of a model that misses something slowly varying are not
        independent, and the window then holds fewer independent rows than it counts."""
        order = np.argsort(self._t[sel])
        res = (self._b[sel] - np.einsum("mja,a->mj", self._y[sel], theta))[order]  # (rows, nv), time order
        if res.shape[0] < 8:
            return 1.0
        r0 = res - res.mean(axis=0)
        num = np.sum(r0[1:] * r0[:-1], axis=0)
        den = np.sum(r0 * r0, axis=0)
        rho = float(np.clip(np.mean(num / np.maximum(den, 1e-300)), 0.0, 0.95))
        return (1 + rho) / (1 - rho)

    def estimate(self) -> Estimate:
        newest = self._t[(self._head - 1) % self.cap]
        sel = self._t > newest - self.window_s  # rows in the window (older ones, and empty slots, are -inf or out)
        aj = self._a[sel].sum(axis=0)  # (nv, k, k)
        a = aj.sum(axis=0)
        c = self._c[sel].sum(axis=0)
        s = self._s[sel].sum()
        n_obs = int(self._n[sel].sum())
        info = a + self.prior
        inv = np.linalg.inv(info)
        theta = inv @ (c + self.prior @ self.theta0)
        chi2 = (s - 2 * theta @ c + theta @ a @ theta) / max(n_obs - self.k, 1)
        cov = inv * max(1.0, chi2) * self._correlation(sel, theta)
        noise = float(np.sqrt(cov[0, 0]))
        g = inv @ self._d[sel].sum(axis=0)  # (k, r + nv)
        cov = cov + g @ self.cov_beta @ g.T
        if self._f.size:  # a gain error scales the payload's torque on each joint
            dth = inv @ np.einsum("tj,jab,b->at", self._f, aj, theta)  # (k, terms)
            cov = cov + (dth * self._v) @ dth.T
        cov, theta = cov[:P, :P], theta[:P]  # the payload's part
        ap = a[:P, :P]
        d = np.sqrt(np.maximum(np.diag(ap), 1e-300))
        ev = np.linalg.eigvalsh(ap / np.outer(d, d))
        excitation = float(max(ev[0], 0.0) / ev[-1]) if ev[-1] > 0 else 0.0
        m = theta[0]
        mm = m if abs(m) > 1e-6 else 1e-6
        com = theta[1:] / mm
        jac = np.zeros((3, P))  # d(c)/d(theta)
        jac[:, 0] = -theta[1:] / mm**2
        jac[:, 1:] = np.eye(3) / mm
        com_std = np.sqrt(np.maximum(np.diag(jac @ cov @ jac.T), 0.0))
        return Estimate(float(newest), float(m), float(np.sqrt(cov[0, 0])), noise, com.tolist(), com_std.tolist(),
                        excitation, int(sel.sum()), float(chi2))
