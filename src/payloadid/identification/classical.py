"""The classical family: least-squares identifiers (TS, GP, PD) that fit one loaded run
(and an unloaded one of the same trajectory) through the robot's dynamics model."""

from __future__ import annotations

import numpy as np

from payloadid.dynamics.params import from_vector, is_physical
from payloadid.errors import PayloadIDError
from payloadid.identification.base import PayloadEstimator, uncertain_mass_warning
from payloadid.identification.calibration import Calibration, drive_prior, nominal_gain_terms
from payloadid.identification.design import COULOMB_WIDTH, as_spec
from payloadid.identification.solve import Fit
from payloadid.recording.record import Recording


def _summary(p: np.ndarray) -> np.ndarray:
    """10-vector -> [m, cx, cy, cz, Ixx, Iyy, Izz, Ixy, Ixz, Iyz] (inertia about the COM)."""
    m, c, i = from_vector(p)
    return np.array([m, *c, i[0, 0], i[1, 1], i[2, 2], i[0, 1], i[0, 2], i[1, 2]])


def _summary_jacobian(p: np.ndarray) -> np.ndarray:
    """(10, 10) derivative of _summary at p: c = h / m and, about the COM,
    I_c = I_o + (h h^T - |h|^2 1) / m, with h the first moment (m c)."""
    m, h = p[0], p[1:4]
    jac = np.zeros((10, 10))
    jac[0, 0] = 1.0
    jac[1:4, 0] = -h / m**2
    jac[1:4, 1:4] = np.eye(3) / m
    pairs = [(0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2)]  # the summary's inertia order
    vec = {(0, 0): 4, (0, 1): 5, (1, 1): 6, (0, 2): 7, (1, 2): 8, (2, 2): 9}  # the 10-vector's
    hh = np.outer(h, h) - (h @ h) * np.eye(3)
    for row, (a, b) in enumerate(pairs, start=4):
        jac[row, vec[(a, b)]] = 1.0
        jac[row, 0] = -hh[a, b] / m**2
        for k in range(3):  # d(h_a h_b - |h|^2 delta_ab) / d h_k, over m
            jac[row, 1 + k] = ((a == k) * h[b] + (b == k) * h[a] - 2 * (a == b) * h[k]) / m
    return jac


def _summary_cov(p: np.ndarray, cov: np.ndarray, identified: list[int]) -> np.ndarray:
    """Covariance of _summary by the delta method, NaN where unknown."""
    q = np.where(np.isnan(p), 0.0, p)
    jac = _summary_jacobian(q)
    known = np.zeros(10, bool)
    known[identified] = True
    jac[:, ~known] = 0.0
    c = np.where(np.isnan(cov), 0.0, cov)
    out = jac @ c @ jac.T
    if len(identified) < 10:
        out[4:, :] = np.nan
        out[:, 4:] = np.nan
    return out


def load_calibration(calibration) -> Calibration | None:
    if calibration is None or isinstance(calibration, Calibration):
        return calibration
    return Calibration.read(calibration)


def resolve_gains(spec, gains, cal: Calibration | None, warnings: list[str]) -> np.ndarray:
    if cal is not None:
        cal.check_robot(spec.name)
        return cal.gains
    if gains is not None:
        g = np.asarray(gains, float)
        if g.shape != (spec.dof,) or not np.all(np.isfinite(g) & (g > 0)):
            raise PayloadIDError(f"gains must be {spec.dof} positive torques per ampere, got {gains!r}.")
        return g
    if spec.extra.get("drive") == "assumed":
        warnings.append(f"torque per ampere is assumed ({spec.name} comes from a robot description, which has no "
                        f"drive figures: placeholders of {spec.torque_per_amp()[0]:.3g} N.m/A); give the real ones "
                        "(--drive FILE) or calibrate with a reference mass (payloadid calibrate).")
    else:
        warnings.append(f"torque per ampere is the catalog's nominal value (taken as known to "
                        f"{drive_prior(spec):.0%} per joint in the std); calibrate with a reference mass "
                        "(payloadid calibrate) for an accurate mass.")
    return spec.torque_per_amp()


def recording_warnings(spec, *recs: Recording) -> list[str]:
    """Reader problems, interpolated gaps, and motion the robot cannot make (a recording of
    another robot than the one named)."""
    out = []
    lim = spec.limits()
    for r in recs:
        src = r.meta.get("source", "a recording")
        q, qd = r.signals.get("q"), r.signals.get("qd")
        if q is not None and q.shape[1] == spec.dof:
            qt = np.ascontiguousarray(q.T)  # reductions along contiguous rows: several times faster
            over = np.maximum(lim["lower"] - qt.min(1), qt.max(1) - lim["upper"])
            fast = np.abs(np.ascontiguousarray(qd.T)).max(1) / lim["velocity"] if qd is not None else np.zeros(spec.dof)
            bad = [j for j in range(spec.dof) if over[j] > 0.05 or fast[j] > 1.2]
            if bad:
                j = bad[0]
                why = (f"{over[j]:.2f} rad beyond its position range" if over[j] > 0.05
                       else f"{fast[j]:.1f} x its velocity limit")
                out.append(f"{src} moves joint {j + 1} {why} on {spec.name}: is it a recording of this robot "
                           "(--robot)?")
        if r.problems:
            out.append(f"{src}: {len(r.problems)} reader problem(s), first: {r.problems[0]}")
        dt = np.diff(r.t)
        gaps = int(np.sum(dt > 1.5 * np.median(dt))) if dt.size else 0  # one sample: the fit says it is too few
        if gaps > 0.01 * len(dt):
            out.append(f"{src}: {gaps} gaps longer than 1.5 sample periods were interpolated.")
    return out


# The measured torque of the joint the model loads most, as a multiple of the model's along the
# unloaded run, outside which TS warns of another robot. Drive and link errors keep it near 1 on
# the right robot (0.95-1.12 on the unloaded runs of the mismatch suite's members, 0.87-0.89 on
# the real UR10e's); a UR10e read as a UR5 gives 2.2-2.9x, a UR5 read as a UR10e 0.36-0.42x.
ARM_SCALE = (0.5, 2.0)


def arm_scale_warning(spec, tau_model, torque, qd, src: str) -> list[str]:
    """The run's measured torque against the model's on the joint the model loads most (N, nv
    arrays along the unloaded motion), with a Coulomb and a viscous term: another robot's arm
    (same joint ranges, other sizes) shows up as a scale far from 1. Skipped where the drive
    figures are placeholders."""
    if spec.extra.get("drive") == "assumed":
        return []
    j = int(np.argmax(np.sqrt(np.mean(tau_model**2, axis=0))))
    a = np.stack([tau_model[:, j], np.tanh(qd[:, j] / COULOMB_WIDTH), qd[:, j]], axis=1)
    scale = float(np.linalg.lstsq(a, torque[:, j], rcond=None)[0][0])
    if ARM_SCALE[0] <= scale <= ARM_SCALE[1]:
        return []
    return [f"{src}: joint {j + 1}'s measured torque is {scale:.2g}x what the model of {spec.name} needs for this "
            f"motion (expected {ARM_SCALE[0]:g}-{ARM_SCALE[1]:g}x on the right robot): is it a recording of this robot "
            "(--robot)?"]


class ClassicalEstimator(PayloadEstimator):
    """What TS, GP and PD share: checked settings, the robot, reader warnings, the gains;
    fit(loaded, unloaded=None) stores a least-squares Fit."""

    needs_unloaded = True
    fitted_attr = "params_"

    def _start(self, loaded: Recording, unloaded: Recording | None):
        """(spec, warnings, gains, calibration or None, its scale error terms)."""
        if self.weighting not in ("ols", "wls"):
            raise PayloadIDError(f"weighting must be 'ols' or 'wls', not {self.weighting!r}.")
        if self.inertia not in ("auto", "full", "mass_com"):
            raise PayloadIDError(f"inertia must be 'auto', 'full' or 'mass_com', not {self.inertia!r}.")
        if self.needs_unloaded and unloaded is None:
            raise PayloadIDError(f"{type(self).__name__} needs an unloaded run of the same trajectory.")
        spec = as_spec(self.robot)
        warnings = recording_warnings(spec, *(r for r in (unloaded, loaded) if r is not None))
        cal = load_calibration(self.calibration)  # read once: gains and error terms come from it
        gains = resolve_gains(spec, self.gains, cal, warnings)
        if cal is not None:
            terms = cal.drive_terms()
        elif self.gains is None:  # the drive figures' own uncertainty: the std says what a calibration would fix
            terms = nominal_gain_terms(spec)
        else:  # gains the user gives are taken as exact
            terms = []
        return spec, warnings, gains, cal, terms

    def _store(self, fit: Fit, robot: str, warnings: list[str], allow_empty: bool = False) -> None:
        p = fit.params
        if not p[0] > 0 and allow_empty:  # nothing carried: the mass is all there is to say
            self.fit_, self.robot_, self.params_, self.cov_, self.identified_ = fit, robot, p, fit.cov, fit.identified
            self.mass_, self.mass_std_ = float(p[0]), float(np.sqrt(fit.cov[0, 0]))
            self.com_ = self.com_std_ = self.inertia_ = self.inertia_std_ = None
            self.physical_ = False
            self.warnings_ = list(fit.warnings) + list(warnings) + [
                f"the identified mass {p[0]:.3g} kg is not positive: no payload to speak of, and no centre of mass."]
            return
        if not p[0] > 0:
            std = float(np.sqrt(fit.cov[0, 0]))
            raise PayloadIDError(
                f"the loaded run is not heavier than the unloaded one: identified mass {p[0]:.4g} kg "
                f"(standard error {std:.2g} kg); check that the files are not swapped.")
        self.fit_ = fit
        self.robot_ = robot
        self.params_ = p
        self.cov_ = fit.cov
        self.identified_ = fit.identified
        s = _summary(np.where(np.isnan(p), 0.0, p))
        sc = _summary_cov(p, fit.cov, fit.identified)
        sd = np.sqrt(np.clip(np.diag(sc), 0, None))
        self.mass_, self.mass_std_ = float(s[0]), float(sd[0])
        self.com_, self.com_std_ = s[1:4], sd[1:4]
        if fit.full:
            self.inertia_, self.inertia_std_ = s[4:], sd[4:]
            self.physical_ = bool(is_physical(p))
        else:
            self.inertia_, self.inertia_std_ = None, None
            self.physical_ = True
        self.warnings_ = list(fit.warnings) + list(warnings)
        self.warnings_ += uncertain_mass_warning(self.mass_, self.mass_std_)

    def result(self) -> dict:
        """What `payloadid identify --json` prints."""
        self._check_fitted()
        if hasattr(self, "_saved_result"):
            return dict(self._saved_result)
        f = lambda a: None if a is None else [float(x) for x in a]  # noqa: E731
        return {
            "robot": self.robot_, "method": self.method,
            "mass_kg": self.mass_, "mass_std_kg": self.mass_std_,
            "com_m": f(self.com_), "com_std_m": f(self.com_std_),
            "inertia_kgm2": f(self.inertia_), "inertia_std_kgm2": f(self.inertia_std_),
            "inertia_order": "Ixx, Iyy, Izz, Ixy, Ixz, Iyz about the centre of mass, flange axes",
            "frame": "flange (tool0 with a zero TCP)",
            "physically_consistent": bool(self.physical_),
            "condition_number": self.fit_.cond_full,
            "residual_std_nm": f(self.fit_.residual_std),
            "warnings": list(self.warnings_),
            **({"goodness_of_fit": self.goodness_} if hasattr(self, "goodness_") else {}),
        }
