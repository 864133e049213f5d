"""Current-to-torque gain calibration from reference masses.

With a reference mass m known, the torque difference s_j k_j (i_L - i_U)_j on joint j
equals the payload's Y_j theta (theta[0] = m fixes the scale) plus friction-difference
terms, with the per-joint scales s_j, the first moments (and inertia) and the friction
terms unknown. Several reference pairs (other masses, other days) share the scales.

Every joint has its own scale. Where the data determines it, the data decides; where it
does not (a joint the payload hardly loads), a prior holds the joint's scale near the
common one, with the spread of gain ratios the robot's published drive figures allow
(`ratio_prior`), and that uncertainty goes into every later result through the scale
covariance. The nuisance terms are chosen by cross-validation over time blocks, as in TS.
A torque-dependent friction term and a gain scale are nearly the same column on rows where
a joint only drives, so TS keeps the calibration's choice of that term (an offset it
chooses per pair).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from payloadid.errors import PayloadIDError, read_json_file
from payloadid.identification.choice import FRICTION_CHANGE, inflate
from payloadid.identification.solve import solve_normal, time_blocks
from payloadid.signal.prepare import SignalConfig

CALIBRATION_SCHEMA = 3  # 3: the drive's braking ratios (braking_ratio, drive_cov)

# How far a joint's torque per ampere may be from the robot's drive figures: the published
# torque constants and gear ratios of catalog robots, and a wider spread where the figures
# are estimates (approximate specs, URDF robots). The calibration's prior on gain ratios, and
# the uncertainty of the nominal gains when no calibration is given.
RATIO_PRIOR = {"published": 0.10, "approximate": 0.25}
# The drive's braking ratio (torque per ampere braking / driving, signal.prepare.drive_torque)
# where a calibration fits it: its log within this of 0 (1 sd), and each joint's within
# BRAKING_JOINT_PRIOR of their common one. Gearbox efficiencies run 0.7-0.95 in either
# direction, so a ratio within about 0.8-1.2.
BRAKING_PRIOR = 0.2
BRAKING_JOINT_PRIOR = 0.1
# calibrate's default: braking ratios where the held-out error asks for them. Chosen on the
# model-mismatch suite (worst 1.08 -> 0.94 %, RMS 0.23 -> 0.18 %; always on, the GP7 member
# with asymmetric friction read worse) and the real UR10e cross-validation (TS 0.23 -> 0.19 %,
# PD against unloaded runs of other days 1.41 -> 1.00 % RMS): docs/BENCHMARKS.md, "Braking ratios"
BRAKING = "auto"
# The fit keeps every log gain within this of the catalog's (a factor e^3 = 20): a scale near it
# ran to the bound, which no drive does; calibrate then says the data determines nothing.
LOG_SCALE_BOUND = 3.0
# A drive's torque per ampere within this factor of its drive figures; a calibration beyond it
# says so (a reference mass given wrong, another robot), and the networks do not take it.
DRIVE_FACTOR = 2.0


def drive_prior(spec) -> float:
    return RATIO_PRIOR["approximate" if spec.approximate else "published"]


def nominal_gain_terms(spec) -> list[tuple[np.ndarray, float]]:
    """The nominal gains' errors as independent (f, variance) terms, one per joint, as
    Calibration.scale_terms gives them for a calibration."""
    var = drive_prior(spec) ** 2
    return [(np.eye(spec.dof)[j], var) for j in range(spec.dof)]


@dataclass
class Calibration:
    robot: str
    scales: list[float]  # multiply the robot's nominal torque per ampere
    scale_std: list[float]
    per_joint: list[bool]  # True where the data determines the joint's scale (std below per_joint_tol)
    common_scale: float
    common_scale_std: float
    reference_mass: float  # the first pair's (all of them in reference_masses)
    method: str = "reference-mass"
    nominal_torque_per_amp: list[float] = field(default_factory=list)
    data_sha256: dict = field(default_factory=dict)
    schema_version: int = CALIBRATION_SCHEMA
    notes: list[str] = field(default_factory=list)
    scale_cov: list[list[float]] | None = None  # (nv, nv); None in schema-1 files
    nuisance: str = "load"  # the TS nuisance setting the scales were fitted with
    ratio_prior: float | None = None
    reference_masses: list[float] = field(default_factory=list)
    signal: dict = field(default_factory=dict)  # the SignalConfig the calibration was made with
    leave_one_out: list[dict] = field(default_factory=list)
    braking_ratio: list[float] | None = None  # per joint (signal.prepare.drive_torque); None: not fitted, 1
    braking_ratio_std: list[float] | None = None
    drive_cov: list[list[float]] | None = None  # (2 nv, 2 nv) of [scales, braking ratios], where fitted

    def __post_init__(self):
        n = len(self.scales)
        lens = {len(self.scale_std), len(self.per_joint), len(self.nominal_torque_per_amp)}
        if n == 0 or lens != {n}:
            raise PayloadIDError(f"calibration for {self.robot!r}: scales, scale_std, per_joint and "
                                 "nominal_torque_per_amp must all have one entry per joint.")
        if not all(np.isfinite(self.scales)) or min(self.scales) <= 0:
            raise PayloadIDError(f"calibration for {self.robot!r}: every gain scale must be a positive number.")
        if self.scale_cov is not None and np.shape(self.scale_cov) != (n, n):
            raise PayloadIDError(f"calibration for {self.robot!r}: scale_cov must be {n} x {n}.")
        if self.braking_ratio is not None:
            if len(self.braking_ratio) != n or not all(np.isfinite(self.braking_ratio)) or min(self.braking_ratio) <= 0:
                raise PayloadIDError(f"calibration for {self.robot!r}: braking_ratio must be {n} positive numbers.")
            if self.drive_cov is None or np.shape(self.drive_cov) != (2 * n, 2 * n):
                raise PayloadIDError(f"calibration for {self.robot!r}: drive_cov must be {2 * n} x {2 * n} "
                                     "beside braking_ratio.")

    @property
    def gains(self) -> np.ndarray:
        return np.asarray(self.nominal_torque_per_amp) * np.asarray(self.scales)

    @property
    def braking(self) -> np.ndarray | None:
        """The braking ratios drive_torque takes, None where the calibration did not fit them."""
        return None if self.braking_ratio is None else np.asarray(self.braking_ratio, float)

    def drive_terms(self) -> list[tuple[np.ndarray, float]]:
        """scale_terms, with the braking ratios' errors where they were fitted: then each f has
        2 nv entries, an error e of the term changing joint j's torque by tau_j f_j e and the
        part of it where the current brakes by tau_brake_j f_(nv + j) e besides (their
        correlations with the scales kept)."""
        if self.braking_ratio is None:
            return self.scale_terms()
        d = np.concatenate([np.asarray(self.scales, float), self.braking])
        rel = np.asarray(self.drive_cov, float) / np.outer(d, d)
        ev, vec = np.linalg.eigh(0.5 * (rel + rel.T))
        return [(vec[:, k], float(ev[k])) for k in range(len(ev)) if ev[k] > 1e-16]

    @property
    def candidate(self) -> tuple[bool, bool]:
        """(offset, torque-dependent friction): the nuisance model TS keeps with this calibration."""
        return "offset" in self.nuisance, "load" in self.nuisance

    def signal_config(self) -> SignalConfig | None:
        """The signal settings the calibration was made with (None in files that predate them)."""
        return SignalConfig(**self.signal) if self.signal else None

    def check_robot(self, robot: str, source: str = "calibration") -> None:
        if robot != self.robot:
            raise PayloadIDError(f"{source} was made for robot {self.robot!r}, not {robot!r}; calibrate this robot "
                                 "with a reference mass first.")

    def scale_terms(self) -> list[tuple[np.ndarray, float]]:
        """Independent errors of the calibration as (f, variance) pairs: an error e of one
        term changes every joint torque tau_j by tau_j f_j e. From the scale covariance, one
        term per eigenvector of the relative covariance; a schema-1 file has one term per
        joint that kept its own scale and one shared term for the joints on the common scale."""
        scales = np.asarray(self.scales, float)
        if self.scale_cov is not None:
            rel = np.asarray(self.scale_cov, float) / np.outer(scales, scales)
            ev, vec = np.linalg.eigh(0.5 * (rel + rel.T))
            return [(vec[:, k], float(ev[k])) for k in range(len(ev)) if ev[k] > 1e-16]
        own = np.asarray(self.per_joint, bool)
        terms = []
        for j in np.flatnonzero(own):
            f = np.zeros(len(scales))
            f[j] = 1.0 / scales[j]
            terms.append((f, float(self.scale_std[j]) ** 2))
        if (~own).any():
            terms.append((np.where(~own, 1.0 / scales, 0.0), float(self.common_scale_std) ** 2))
        return terms

    def to_json(self) -> str:
        return json.dumps(asdict(self), indent=2)

    def write(self, path) -> None:
        Path(path).write_text(self.to_json() + "\n")

    @classmethod
    def read(cls, path) -> "Calibration":
        p = Path(path)
        d = read_json_file(p, "calibration", ("robot", "scales"))
        if not isinstance(d.get("schema_version", 0), int) or d.get("schema_version", 0) > CALIBRATION_SCHEMA:
            raise PayloadIDError(f"{p}: calibration schema {d['schema_version']} is newer than this payloadid reads "
                                 f"({CALIBRATION_SCHEMA}).")
        if d.get("schema_version", 1) < 2:
            d.setdefault("nuisance", "offset+load" if "torque-dependent" in d.get("method", "") else "offset")
        known = set(cls.__dataclass_fields__)
        try:
            return cls(**{k: v for k, v in d.items() if k in known})
        except (TypeError, ValueError) as e:
            raise PayloadIDError(f"{p}: calibration file has missing or malformed fields ({e}).") from None
        except PayloadIDError as e:
            raise PayloadIDError(f"{p}: {e}") from None


def file_sha256(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


@dataclass
class ScaleFit:
    scales: np.ndarray  # (nv,)
    cov: np.ndarray  # (nv, nv) of the scales
    common: float
    common_std: float
    cv: np.ndarray  # (K,) held-out prediction error per time block
    thetas: list  # per pair: the reference body's parameters (cols)
    var_j: list  # per pair: residual variance per joint
    braking: np.ndarray | None = None  # (nv,) braking ratios, where fitted
    drive_cov: np.ndarray | None = None  # (2 nv, 2 nv) of [scales, braking ratios], where fitted
    weights: list | None = None  # per pair: the row weights of the fit


def fit_scales(designs, masses, cols: list[int], offset: bool, load: bool, ratio_prior: float,
               thetas=None, n_blocks: int = 10, iterations: int = 40,
               friction_change: float = FRICTION_CHANGE, braking: bool = False, score_weights=None) -> ScaleFit:
    """Gain scales from reference pairs (DifferenceDesign made with the nominal gains, so
    b = k_nom di - tracking correction), by Gauss-Newton on

        b_j = g_j (Y_j theta) + N_j phi,  g_j = 1 / s_j = exp(u_j),  theta[0] = the known mass,

    with prior rows (u_j - u_c) / ratio_prior tying each joint's log gain to a common one
    (and u_c to 0 within a factor e). In logs the scales stay positive and a joint the data
    cannot see is held near the others however the bilinear fit pulls. The measured current stays on the left-hand side and the nuisance
    columns come from the model's torque (thetas: per pair, the body the torque-dependent
    columns are built for), so its noise does not bias the scales (errors in variables).
    Block cross-validation and the jackknife are linearised at the solution. The scales'
    covariance also carries each reference run's unknown change of torque-dependent friction
    (friction_change, as in TS: identification.choice), which every later result inherits.

    braking: also fit the drive's braking ratio rho_j per joint (signal.prepare.drive_torque):
    the measured difference's braking part db_braking is scaled by rho_j, b + (rho_j - 1)
    db_braking_j, with log rho_j tied to a common log ratio (BRAKING_JOINT_PRIOR) and that to
    0 (BRAKING_PRIOR). The current stays on the left here too, and each row's residual is
    divided by how much the ratios scale that row's measurement noise, sqrt((w_U^2 + w_L^2) / 2)
    with w = rho_j where that run brakes, else 1: in the units of what was measured, so a ratio
    below 1 cannot lower the fit's error by shrinking the noise (on a joint that friction and
    noise dominate it did, to 0.6 on a drive without any such effect).
    score_weights: per pair, the row weights the held-out score is summed with (default the
    fit's own, 1 / its residual variance per joint): another model's, to compare two fits on
    one scale (a better fit's own weights would make its score as large)."""
    nv = designs[0].b.shape[1]
    rest = [c for c in cols if c != 0]
    r = len(rest)
    per = []  # per pair: b, y0, yr, nuisance, joint ids, block ids, braking part, where each run brakes
    for p, (d, m) in enumerate(zip(designs, masses)):
        n = d.b.shape[0]
        th = thetas[p] if thetas is not None else None
        y_n = d.nuisance(offset, load, th)
        per.append((d.b.reshape(-1), (d.y_pay[:, :, 0] * m).reshape(-1), d.y_pay[:, :, rest].reshape(n * nv, r),
                    y_n.reshape(n * nv, -1), np.tile(np.arange(nv), n), time_blocks(n, nv, n_blocks),
                    d.db_braking.reshape(-1), d.brakes.reshape(2, -1)))
    nd = 2 * (nv + 1) if braking else nv + 1  # the drive's parameters: log gains (and log braking ratios), commons
    sizes = [r + q[3].shape[1] for q in per]
    npar = nd + sum(sizes)
    x = np.zeros(npar)  # u = 0: the nominal gains (v = 0: a braking ratio of 1)
    starts = np.cumsum([nd] + sizes)[:-1]

    def rows(x):
        g = np.exp(x[:nv])
        rho = np.exp(x[nv + 1:2 * nv + 1]) if braking else None
        out = []
        for (b, y0, yr, yn, joint, _, bbr, brakes), s0 in zip(per, starts):
            th, ph = x[s0:s0 + r], x[s0 + r:s0 + r + yn.shape[1]]
            pay = y0 + yr @ th
            res = b - g[joint] * pay - yn @ ph
            jac = np.zeros((len(b), npar))
            jac[np.arange(len(b)), joint] = g[joint] * pay
            jac[:, s0:s0 + r] = g[joint][:, None] * yr
            jac[:, s0 + r:s0 + r + yn.shape[1]] = yn
            if braking:
                res = res + (rho[joint] - 1) * bbr
                jac[np.arange(len(b)), nv + 1 + joint] = -rho[joint] * bbr
                w2 = np.where(brakes, rho[joint] ** 2, 1.0)  # (2, rows): each run's w^2
                s = np.sqrt(w2.sum(0) / 2)
                ds = np.where(brakes, rho[joint] ** 2, 0.0).sum(0) / (2 * s)  # d s / d log rho_j
                jac /= s[:, None]
                jac[np.arange(len(b)), nv + 1 + joint] += res * ds / s**2  # jac is minus d(res / s)
                res = res / s
            out.append((res, jac))
        return out

    def prior(x):
        blocks = [(0, ratio_prior, 1.0)] + ([(nv + 1, BRAKING_JOINT_PRIOR, BRAKING_PRIOR)] if braking else [])
        res, jac = [], []
        for at, joint_sd, common_sd in blocks:  # each joint's log parameter near the common one, that near 0
            u, uc = x[at:at + nv], x[at + nv]
            res.append(np.concatenate([-(u - uc) / joint_sd, [-uc / common_sd]]))
            j = np.zeros((nv + 1, npar))
            j[np.arange(nv), at + np.arange(nv)] = 1.0 / joint_sd
            j[np.arange(nv), at + nv] = -1.0 / joint_sd
            j[nv, at + nv] = 1.0 / common_sd
            jac.append(j)
        return np.concatenate(res), np.concatenate(jac)

    # weights: each pair's joints by their residual variance, from the fit with g = 1 and then refreshed
    weights = [np.ones(len(q[0])) for q in per]
    for it in range(iterations):
        data = rows(x)
        if it in (0, 3):
            weights = [1.0 / np.maximum(np.array([np.mean(res[q[4] == j] ** 2) for j in range(nv)]), 1e-30)[q[4]]
                       for (res, _), q in zip(data, per)]
        pr, pj = prior(x)
        g_mat = sum((jac * w[:, None]).T @ jac for (_, jac), w in zip(data, weights)) + pj.T @ pj
        rhs = sum((jac * w[:, None]).T @ res for (res, jac), w in zip(data, weights)) + pj.T @ pr
        step, inv = solve_normal(g_mat, rhs)
        cost = lambda y: (sum(float(np.sum(w * res**2)) for (res, _), w in zip(rows(y), weights))  # noqa: E731
                          + float(np.sum(prior(y)[0] ** 2)))
        c0, t = cost(x), 1.0
        while t > 1e-6:  # backtrack: stay where every g is positive and the cost does not rise
            y = x + t * step
            if np.all(np.abs(y[:nd]) < LOG_SCALE_BOUND) and cost(y) <= c0 * (1 + 1e-12):
                break
            t *= 0.5
        else:
            break
        x = x + t * step
        if np.max(np.abs(t * step[:nd])) < 1e-12 and it > 3:
            break
    data = rows(x)
    pr, pj = prior(x)
    g_mat = sum((jac * w[:, None]).T @ jac for (_, jac), w in zip(data, weights)) + pj.T @ pj
    _, inv = solve_normal(g_mat, np.zeros(npar))
    n_rows = sum(len(q[0]) for q in per)
    chi2 = sum(float(np.sum(w * res**2)) for (res, _), w in zip(data, weights)) / max(n_rows - npar, 1)
    cov = inv * max(chi2, 1.0)
    # linearised block folds: the held-out block's prediction error and the delete-one-block estimate
    k = int(max(q[5].max() for q in per)) + 1
    cv, jack = np.zeros(k), np.zeros((k, nd))
    scored = weights if score_weights is None else score_weights
    for i in range(k):
        gk = np.zeros_like(g_mat)
        rk = np.zeros(npar)
        parts = []
        for (res, jac), w, ws, q in zip(data, weights, scored, per):
            m = q[5] == i
            gk += (jac[m] * w[m, None]).T @ jac[m]
            rk += (jac[m] * w[m, None]).T @ res[m]
            parts.append((res[m], jac[m], ws[m]))
        delta, _ = solve_normal(g_mat - gk, -rk)  # the full fit's gradient is zero: drop block i's part
        cv[i] = sum(float(np.sum(w * (res - jac @ delta) ** 2)) for res, jac, w in parts)
        jack[i] = x[:nd] + delta[:nd]
    cov_u = inflate(cov[:nd, :nd], (k - 1) * np.cov(jack.T, bias=True))
    if friction_change > 0:
        for (_, jac), w, d in zip(data, weights, designs):
            dx = (inv @ ((jac * w[:, None]).T @ d.friction_change_directions()))[:nd]  # (nd, 2 nv)
            cov_u = cov_u + friction_change**2 * dx @ dx.T
    scales = np.exp(-x[:nv + 1])  # s = 1 / g = exp(-u): ds/du = -s
    rho = np.exp(x[nv + 1:nd])  # d rho / dv = rho
    jd = np.concatenate([-scales, rho])  # the diagonal Jacobian of [s, rho] in [u, v]
    cov_d = cov_u * np.outer(jd, jd)
    cov_s = cov_d[:nv + 1, :nv + 1]
    thetas_out = []
    for s0, m in zip(starts, masses):
        th = np.zeros(10)
        th[0] = m
        th[rest] = x[s0:s0 + r]
        thetas_out.append(th)
    var_j = [np.array([np.mean(res[q[4] == j] ** 2) for j in range(nv)]) for (res, _), q in zip(data, per)]
    own = np.r_[np.arange(nv), nv + 1 + np.arange(nv)] if braking else np.arange(nv)  # the commons left out
    return ScaleFit(scales[:nv], cov_s[:nv, :nv], float(scales[nv]), float(np.sqrt(cov_s[nv, nv])), cv, thetas_out,
                    var_j, rho[:nv] if braking else None, cov_d[np.ix_(own, own)] if braking else None, weights)
