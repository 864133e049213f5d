"""Current-to-torque gain calibration from a reference mass.

With the reference mass m known, the torque difference s_j k_j (i_L - i_U)_j on joint j
equals the payload's Y_j theta (theta[0] = m fixes the scale) plus friction-difference
terms, with the per-joint scales s_j, the first moments (and inertia) and the friction
terms unknown.

A joint keeps its own scale where the data determines it (relative standard error below
`per_joint_tol`); the others take the common scale fitted with one s for all joints.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from payloadid.errors import PayloadIDError
from payloadid.identification.solve import _lstsq, equilibrated_cond

CALIBRATION_SCHEMA = 1


@dataclass
class Calibration:
    robot: str
    scales: list[float]  # multiply the robot's nominal torque per ampere
    scale_std: list[float]
    per_joint: list[bool]  # True where the joint's own scale was kept
    common_scale: float
    common_scale_std: float
    reference_mass: float
    method: str = "reference-mass"
    nominal_torque_per_amp: list[float] = field(default_factory=list)
    data_sha256: dict = field(default_factory=dict)
    schema_version: int = CALIBRATION_SCHEMA
    notes: list[str] = field(default_factory=list)

    def __post_init__(self):
        n = len(self.scales)
        lens = {len(self.scale_std), len(self.per_joint), len(self.nominal_torque_per_amp)}
        if n == 0 or lens != {n}:
            raise PayloadIDError(f"calibration for {self.robot!r}: scales, scale_std, per_joint and "
                                 "nominal_torque_per_amp must all have one entry per joint.")
        if not all(np.isfinite(self.scales)) or min(self.scales) <= 0:
            raise PayloadIDError(f"calibration for {self.robot!r}: every gain scale must be a positive number.")

    @property
    def gains(self) -> np.ndarray:
        return np.asarray(self.nominal_torque_per_amp) * np.asarray(self.scales)

    def check_robot(self, robot: str, source: str = "calibration") -> None:
        if robot != self.robot:
            raise PayloadIDError(f"{source} was made for robot {self.robot!r}, not {robot!r}; calibrate this robot "
                                 "with a reference mass first.")

    def scale_terms(self) -> list[tuple[np.ndarray, float]]:
        """Independent errors of the calibration as (f, variance) pairs: an error e of one
        term changes every joint torque tau_j by tau_j f_j e. One term per joint that kept its
        own scale, one shared term for the joints on the common scale."""
        scales = np.asarray(self.scales, float)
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
        try:
            d = json.loads(p.read_text())
        except (OSError, json.JSONDecodeError) as e:
            raise PayloadIDError(f"{p}: not a readable calibration file ({e}).") from None
        if not isinstance(d, dict) or "scales" not in d or "robot" not in d:
            raise PayloadIDError(f"{p}: not a payloadid calibration file (no 'robot' and 'scales' fields).")
        if d.get("schema_version", 0) > CALIBRATION_SCHEMA:
            raise PayloadIDError(f"{p}: calibration schema {d['schema_version']} is newer than this payloadid reads "
                                 f"({CALIBRATION_SCHEMA}).")
        known = set(cls.__dataclass_fields__)
        try:
            return cls(**{k: v for k, v in d.items() if k in known})
        except TypeError as e:
            raise PayloadIDError(f"{p}: calibration file is missing fields ({e}).") from None
        except PayloadIDError as e:
            raise PayloadIDError(f"{p}: {e}") from None


def file_sha256(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def fit_scales(y_pay, y_nuis, di, k_nom, mass: float, cols: list[int], per_joint_tol: float = 0.02,
               correction=None, iterations: int = 30):
    """Solve for the gain scales. y_pay (N, nv, 10), y_nuis (N, nv, k), di (N, nv) current
    difference in A, k_nom (nv,) nominal torque per ampere, correction (N, nv) the nominal
    model's torque difference from tracking (subtracted like TS does). Returns a dict.

    The measured current stays on the left-hand side, k_nom di_j = g_j (Y_j theta) + f_j
    with g_j = 1 / s_j, so that its noise does not bias the scales (errors in variables);
    the bilinear problem is solved by Gauss-Newton from g = 1.
    """
    n, nv, _ = y_pay.shape
    rest = [c for c in cols if c != 0]
    b = k_nom * di - (0.0 if correction is None else correction)  # (N, nv)
    y0 = y_pay[:, :, 0] * mass  # (N, nv)
    yr = y_pay[:, :, rest]  # (N, nv, r)
    k = y_nuis.shape[-1]
    r = len(rest)
    joint_rows = np.tile(np.arange(nv), n)

    def solve(groups):
        """groups[j]: index of the scale joint j uses (one for all: zeros)."""
        ng = int(groups.max()) + 1
        g = np.ones(ng)
        w = np.ones(n * nv)
        theta, phi = np.zeros(r), np.zeros(k)
        for it in range(iterations):
            gj = g[groups]  # (nv,)
            model = y0 + yr @ theta  # (N, nv) payload torque
            res = (b - gj * model - y_nuis @ phi).reshape(-1)
            jac_g = np.zeros((n, nv, ng))
            jac_g[:, np.arange(nv), groups] = model
            jac = np.concatenate([jac_g, gj[None, :, None] * yr, y_nuis], axis=-1).reshape(n * nv, -1)
            if it == 2:  # per-joint weights once the fit is close
                var = np.array([np.mean(res[joint_rows == j] ** 2) for j in range(nv)]) + 1e-30
                w = 1.0 / var[joint_rows]
            step, inv, _ = _lstsq(jac, res, w)
            g, theta, phi = g + step[:ng], theta + step[ng:ng + r], phi + step[ng + r:]
            if np.max(np.abs(step[:ng])) < 1e-12:
                break
        gj = g[groups]
        res = (b - gj * (y0 + yr @ theta) - y_nuis @ phi).reshape(-1)
        dof = max(n * nv - jac.shape[1], 1)
        cov = inv * float(np.sum(res**2 * w) / dof)
        s = 1.0 / g
        s_std = np.sqrt(np.clip(np.diag(cov)[:ng], 0, None)) / g**2
        return s, s_std, equilibrated_cond(jac)

    common, common_std, cond_c = solve(np.zeros(nv, int))
    s_joint, s_joint_std, cond_p = solve(np.arange(nv))
    s_common, s_common_std = float(common[0]), float(common_std[0])
    keep = (s_joint > 0) & (s_joint_std < per_joint_tol * np.abs(s_joint))
    scales = np.where(keep, s_joint, s_common)
    stds = np.where(keep, s_joint_std, s_common_std)
    return {"scales": scales, "stds": stds, "keep": keep, "common": s_common, "common_std": s_common_std,
            "cond_common": cond_c, "cond_joint": cond_p, "joint_raw": s_joint, "joint_raw_std": s_joint_std}


def calibrate(robot, unloaded, loaded, mass: float, signal=None, inertia: str = "mass_com",
              per_joint_tol: float = 0.02, tracking_correction: bool = True,
              sources: dict | None = None, load_friction: bool = True) -> Calibration:
    """Gain correction from one unloaded / loaded pair carrying a known reference mass (kg).

    inertia 'mass_com' (default) fits only the reference body's centre of mass besides the
    scales: a reference mass is usually compact, and its inertia columns would compete with
    the scales for the same torque. 'full' fits its inertia too; 'point' takes it as a point
    mass at the flange origin (for comparison with tools that assume so). load_friction: the
    same torque-dependent friction term as TS (keep the two alike)."""
    from payloadid.identification.design import as_spec, difference_design, dynamics_for
    from payloadid.identification.solve import FULL, MASS_COM
    from payloadid.signal.prepare import prepare_pair

    if not mass > 0:
        raise PayloadIDError(f"the reference mass must be positive, got {mass!r} kg.")
    spec = as_spec(robot)
    k_nom = spec.torque_per_amp()
    u, lo, info = prepare_pair(unloaded, loaded, signal)
    dyn = dynamics_for(spec)
    # b = k_nom * di - correction; the design's b with unit gains gives di directly
    y_pay, y_nuis, _ = difference_design(dyn, u, lo, np.ones(dyn.nv), True, False, load_friction)
    di = lo.current - u.current
    corr = dyn.rnea(lo.q, lo.qd, lo.qdd) - dyn.rnea(u.q, u.qd, u.qdd) if tracking_correction else None
    if inertia not in ("mass_com", "full", "point"):
        raise PayloadIDError(f"calibration inertia must be 'mass_com', 'full' or 'point', not {inertia!r}.")
    cols = {"full": FULL, "mass_com": MASS_COM, "point": [0]}[inertia]
    r = fit_scales(y_pay, y_nuis, di, k_nom, mass, cols, per_joint_tol, corr)
    notes = [f"aligned with a lag of {info['lag_s']:.3f} s, position RMS {info['position_rms_rad']:.2g} rad"]
    weak = [str(j + 1) for j in np.flatnonzero(~r["keep"])]
    if weak:
        notes.append(f"joints {', '.join(weak)} take the common scale (their own scale is not determined to "
                     f"{per_joint_tol:.0%} by this pair)")
    return Calibration(
        robot=spec.name, scales=[float(x) for x in r["scales"]], scale_std=[float(x) for x in r["stds"]],
        per_joint=[bool(x) for x in r["keep"]], common_scale=r["common"], common_scale_std=r["common_std"],
        reference_mass=float(mass), nominal_torque_per_amp=[float(x) for x in k_nom],
        data_sha256=dict(sources or {}), notes=notes, method=f"reference-mass ({inertia}{', torque-dependent friction' if load_friction else ''})")
