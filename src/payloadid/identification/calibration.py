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

CALIBRATION_SCHEMA = 2

# How far a joint's torque per ampere may be from the robot's drive figures: the published
# torque constants and gear ratios of catalog robots, and a wider spread where the figures
# are estimates (approximate specs, URDF robots). The calibration's prior on gain ratios, and
# the uncertainty of the nominal gains when no calibration is given.
RATIO_PRIOR = {"published": 0.10, "approximate": 0.25}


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

    @property
    def gains(self) -> np.ndarray:
        return np.asarray(self.nominal_torque_per_amp) * np.asarray(self.scales)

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


def fit_scales(designs, masses, cols: list[int], offset: bool, load: bool, ratio_prior: float,
               thetas=None, n_blocks: int = 10, iterations: int = 40,
               friction_change: float = FRICTION_CHANGE) -> ScaleFit:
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
    (friction_change, as in TS: identification.choice), which every later result inherits."""
    nv = designs[0].b.shape[1]
    rest = [c for c in cols if c != 0]
    r = len(rest)
    per = []  # per pair: b, y0, yr, nuisance, joint ids, block ids
    for p, (d, m) in enumerate(zip(designs, masses)):
        n = d.b.shape[0]
        th = thetas[p] if thetas is not None else None
        y_n = d.nuisance(offset, load, th)
        per.append((d.b.reshape(-1), (d.y_pay[:, :, 0] * m).reshape(-1), d.y_pay[:, :, rest].reshape(n * nv, r),
                    y_n.reshape(n * nv, -1), np.tile(np.arange(nv), n), time_blocks(n, nv, n_blocks)))
    sizes = [r + q[3].shape[1] for q in per]
    npar = nv + 1 + sum(sizes)
    x = np.zeros(npar)  # u = 0: the nominal gains
    starts = np.cumsum([nv + 1] + sizes)[:-1]

    def rows(x):
        g = np.exp(x[:nv])
        out = []
        for (b, y0, yr, yn, joint, _), s0 in zip(per, starts):
            th, ph = x[s0:s0 + r], x[s0 + r:s0 + r + yn.shape[1]]
            pay = y0 + yr @ th
            res = b - g[joint] * pay - yn @ ph
            jac = np.zeros((len(b), npar))
            jac[np.arange(len(b)), joint] = g[joint] * pay
            jac[:, s0:s0 + r] = g[joint][:, None] * yr
            jac[:, s0 + r:s0 + r + yn.shape[1]] = yn
            out.append((res, jac))
        return out

    def prior(x):
        u, uc = x[:nv], x[nv]
        res = np.concatenate([-(u - uc) / ratio_prior, [-uc]])
        jac = np.zeros((nv + 1, npar))
        jac[np.arange(nv), np.arange(nv)] = 1.0 / ratio_prior
        jac[np.arange(nv), nv] = -1.0 / ratio_prior
        jac[nv, nv] = 1.0
        return res, jac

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
            if np.all(np.abs(y[:nv + 1]) < 3.0) and cost(y) <= c0 * (1 + 1e-12):
                break
            t *= 0.5
        else:
            break
        x = x + t * step
        if np.max(np.abs(t * step[:nv + 1])) < 1e-12 and it > 3:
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
    cv, jack = np.zeros(k), np.zeros((k, nv + 1))
    for i in range(k):
        gk = np.zeros_like(g_mat)
        rk = np.zeros(npar)
        parts = []
        for (res, jac), w, q in zip(data, weights, per):
            m = q[5] == i
            gk += (jac[m] * w[m, None]).T @ jac[m]
            rk += (jac[m] * w[m, None]).T @ res[m]
            parts.append((res[m], jac[m], w[m]))
        delta, _ = solve_normal(g_mat - gk, -rk)  # the full fit's gradient is zero: drop block i's part
        cv[i] = sum(float(np.sum(w * (res - jac @ delta) ** 2)) for res, jac, w in parts)
        jack[i] = x[:nv + 1] + delta[:nv + 1]
    cov_u = inflate(cov[:nv + 1, :nv + 1], (k - 1) * np.cov(jack.T, bias=True))
    if friction_change > 0:
        for (_, jac), w, d in zip(data, weights, designs):
            dx = (inv @ ((jac * w[:, None]).T @ d.friction_change_directions()))[:nv + 1]  # (nv + 1, 2 nv)
            cov_u = cov_u + friction_change**2 * dx @ dx.T
    scales = np.exp(-x[:nv + 1])  # s = 1 / g = exp(-u): ds/du = -s
    cov_s = cov_u * np.outer(scales, scales)
    thetas_out = []
    for s0, m in zip(starts, masses):
        th = np.zeros(10)
        th[0] = m
        th[rest] = x[s0:s0 + r]
        thetas_out.append(th)
    var_j = [np.array([np.mean(res[q[4] == j] ** 2) for j in range(nv)]) for (res, _), q in zip(data, per)]
    return ScaleFit(scales[:nv], cov_s[:nv, :nv], float(scales[nv]), float(np.sqrt(cov_s[nv, nv])), cv, thetas_out,
                    var_j)
