"""TS, the torque solution (seed 1): torque difference loaded minus unloaded along one
trajectory, regressed on the payload regressor with per-joint friction-difference terms."""

from __future__ import annotations

import time

import numpy as np

from payloadid.errors import PayloadIDError
from payloadid.identification.base import PayloadEstimator
from payloadid.identification.calibration import Calibration, drive_prior, nominal_gain_terms
from payloadid.identification.design import as_spec, difference_design, dynamics_for
from payloadid.identification.choice import NUISANCE, fit_difference
from payloadid.identification.solve import equilibrated_cond
from payloadid.recording.record import Recording
from payloadid.signal.prepare import SignalConfig, prepare_pair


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
        if g.shape != (spec.dof,) or np.any(g <= 0):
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
            over = np.maximum(lim["lower"] - q.min(0), q.max(0) - lim["upper"])
            fast = np.abs(qd).max(0) / lim["velocity"] if qd is not None else np.zeros(spec.dof)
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
        gaps = int(np.sum(dt > 1.5 * np.median(dt)))
        if gaps > 0.01 * len(dt):
            out.append(f"{src}: {gaps} gaps longer than 1.5 sample periods were interpolated.")
    return out


class ClassicalEstimator(PayloadEstimator):
    """What TS, GP and PD share: checked settings, the robot, reader warnings, the gains."""

    needs_unloaded = True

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
            terms = cal.scale_terms()
        elif self.gains is None:  # the drive figures' own uncertainty: the std says what a calibration would fix
            terms = nominal_gain_terms(spec)
        else:  # gains the user gives are taken as exact
            terms = []
        return spec, warnings, gains, cal, terms


class TorqueSolution(ClassicalEstimator):
    """nuisance: 'auto' (chosen per fit by cross-validation over time blocks, see
    identification.choice), or one of 'none', 'load', 'offset', 'offset+load'.
    uncertainty: include the jackknife and model-spread parts in the stated std."""

    method = "ts"

    def __init__(self, robot="ur5", weighting: str = "wls", inertia: str = "auto", physical: bool = True,
                 nuisance: str = "auto", tracking_correction: bool = True, signal: SignalConfig | None = None,
                 gains=None, calibration=None, cond_limit: float = 300.0, min_excitation: float = 1e4,
                 uncertainty: bool = True):
        self.robot, self.weighting, self.inertia, self.physical = robot, weighting, inertia, physical
        self.nuisance, self.uncertainty = nuisance, uncertainty
        self.tracking_correction, self.signal = tracking_correction, signal
        self.gains, self.calibration, self.cond_limit, self.min_excitation = gains, calibration, cond_limit, min_excitation

    def fit(self, loaded: Recording, unloaded: Recording | None = None) -> "TorqueSolution":
        t0 = time.perf_counter()
        if self.nuisance not in NUISANCE:
            raise PayloadIDError(f"nuisance must be one of {', '.join(NUISANCE)}, not {self.nuisance!r}.")
        spec, warnings, gains, cal, terms = self._start(loaded, unloaded)
        signal = self.signal or (cal.signal_config() if cal is not None else None)
        u, lo, self.alignment_ = prepare_pair(unloaded, loaded, signal)
        if self.alignment_["position_rms_rad"] > 0.01:
            warnings.append(f"the loaded run tracks the trajectory differently ({self.alignment_['position_rms_rad']:.3f} "
                            "rad RMS from the unloaded one); TS corrects for it with the nominal model.")
        dyn = dynamics_for(spec)
        design = difference_design(dyn, u, lo, gains, self.tracking_correction)
        check_excitation(design.y_pay, self.min_excitation)
        fit, self.choice_ = fit_difference(design, weighting=self.weighting, inertia=self.inertia,
                                           physical=self.physical, cond_limit=self.cond_limit,
                                           nuisance=self.nuisance, gain_terms=terms, uncertainty=self.uncertainty,
                                           load=None if cal is None else cal.load_friction)
        self.gains_ = gains
        # what a plot of the fit shows: the aligned runs, the torque difference and the model's part of it
        self.samples_ = {"t": u.t, "q_unloaded": u.q, "q_loaded": lo.q, "torque_difference": design.b,
                         "model": design.b - fit.residual}
        self.goodness_ = goodness(fit.residual_std, design.b, gains, u, lo)
        warnings += goodness_warnings(self.goodness_)
        self._store(fit, spec.name, warnings)
        self.fit_time_s_ = time.perf_counter() - t0
        return self

    def result(self) -> dict:
        out = super().result()
        out["nuisance"] = {"chosen": self.choice_.chosen, "candidates": self.choice_.table}
        out["mass_std_parts_kg"] = self.choice_.std_parts
        return out


# Share of the torque difference's variance the model may leave unexplained before TS warns.
# It is large where the payload's torque is small against friction and noise: on the matching
# pairs of the model-mismatch suite up to 18 % (0.7 kg on a GP7 with asymmetric friction;
# median 0.05 %, benchmarks/bench_robust.py prints it), so this catches only gross mismatch.
# A recording from another robot is caught by its joint ranges (recording_warnings).
POOR_FIT = 0.30


def goodness(residual_std, b, gains, *motions) -> dict:
    """How well the model explains the torque difference b (N, nv): per joint the residual
    std (N.m), the current noise of the runs moved to torque (what a perfect model would
    leave) and their ratio, and the share of b's variance explained, per joint and over all
    joints together."""
    noise = np.sqrt(sum(m.noise**2 for m in motions)) * np.asarray(gains, float)
    res = np.asarray(residual_std)
    ratio = res / np.maximum(noise, 1e-12)
    var_b = np.var(b, axis=0)
    explained = 1 - res**2 / np.maximum(var_b, 1e-30)
    total = 1 - float(np.sum(res**2) / max(np.sum(var_b), 1e-30))
    return {"residual_std_nm": [float(x) for x in res], "noise_std_nm": [float(x) for x in noise],
            "ratio": [float(x) for x in ratio], "explained": [float(x) for x in explained], "explained_total": total}


def goodness_warnings(g: dict) -> list[str]:
    unexplained = 1 - g["explained_total"]
    if unexplained <= POOR_FIT:
        return []
    worst = int(np.argmin(g["explained"]))
    return [f"the model explains the torque difference badly: {unexplained:.1%} of its variance is left unexplained "
            f"(at most {POOR_FIT:.0%} on matching pairs; joint {worst + 1} worst, residual "
            f"{g['residual_std_nm'][worst]:.3g} N.m); check --robot, that both runs follow the same trajectory, "
            "and the alignment."]


def check_excitation(y_pay, limit: float) -> None:
    """Too little excitation: mass and centre of mass cannot be told apart."""
    a = y_pay[:, :, :4].reshape(-1, 4)
    cond = equilibrated_cond(a)
    if not cond < limit:
        raise PayloadIDError(f"too little excitation: the mass and centre-of-mass columns of the payload regressor "
                             f"have condition number {cond:.3g} (limit {limit:g}); run an excitation trajectory "
                             "(payloadid excite) rather than a slow or single-joint motion.")
