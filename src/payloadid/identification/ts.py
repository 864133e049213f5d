"""TS, the torque solution (seed 1): torque difference loaded minus unloaded along one
trajectory, regressed on the payload regressor with per-joint friction-difference terms."""

from __future__ import annotations

import time

import numpy as np

from payloadid.errors import PayloadIDError
from payloadid.identification.base import register
from payloadid.identification.classical import ClassicalEstimator, arm_scale_warning
from payloadid.identification.design import difference_design, dynamics_for
from payloadid.identification.choice import FRICTION_CHANGE, NUISANCE, fit_difference
from payloadid.identification.solve import equilibrated_cond, one_blas_thread
from payloadid.recording.record import Recording
from payloadid.signal.prepare import SignalConfig, prepare_pair


@register("ts", "classical")
class TorqueSolution(ClassicalEstimator):
    """nuisance: 'auto' (with a calibration, the nuisance model it chose where the mass was
    known; without one, chosen per fit by cross-validation over time blocks; see
    identification.choice), or one of 'none', 'load', 'offset', 'offset+load'.
    uncertainty: include the jackknife, model-spread and friction-change parts in the stated std.
    friction_change: run-to-run change of torque-dependent friction the std allows for, as a
    share of each joint's torque (identification.choice).
    allow_empty: the loaded run may carry nothing (the monitor's windows): a mass that is not
    positive is reported, with no centre of mass, instead of refused (use physical=False)."""


    def __init__(self, robot="ur5", weighting: str = "wls", inertia: str = "auto", physical: bool = True,
                 nuisance: str = "auto", tracking_correction: bool = True, signal: SignalConfig | None = None,
                 gains=None, calibration=None, cond_limit: float = 300.0, min_excitation: float = 1e4,
                 uncertainty: bool = True, friction_change: float = FRICTION_CHANGE, allow_empty: bool = False):
        self.robot, self.weighting, self.inertia, self.physical = robot, weighting, inertia, physical
        self.nuisance, self.uncertainty, self.friction_change = nuisance, uncertainty, friction_change
        self.allow_empty = allow_empty
        self.tracking_correction, self.signal = tracking_correction, signal
        self.gains, self.calibration, self.cond_limit, self.min_excitation = gains, calibration, cond_limit, min_excitation

    @one_blas_thread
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
        design = difference_design(dyn, u, lo, gains, self.tracking_correction, None if cal is None else cal.braking)
        check_excitation(design.y_pay, self.min_excitation)
        warnings += arm_scale_warning(spec, design.tau_u, design.torque_u, u.qd,
                                      unloaded.meta.get("source", "the unloaded run"))
        fit, self.choice_ = fit_difference(design, weighting=self.weighting, inertia=self.inertia,
                                           physical=self.physical, cond_limit=self.cond_limit,
                                           nuisance=self.nuisance, gain_terms=terms, uncertainty=self.uncertainty,
                                           calibrated=None if cal is None else cal.candidate,
                                           friction_change=self.friction_change)
        self.gains_ = gains
        # what a plot of the fit shows: the aligned runs, the torque difference and the model's part of it
        self.samples_ = {"t": u.t, "q_unloaded": u.q, "q_loaded": lo.q, "torque_difference": design.b,
                         "model": design.b - fit.residual}
        self.goodness_ = goodness(fit.residual_std, design.b, gains, u, lo)
        warnings += goodness_warnings(self.goodness_)
        self._store(fit, spec.name, warnings, self.allow_empty)
        self.fit_time_s_ = time.perf_counter() - t0
        return self

    def result(self) -> dict:
        out = super().result()
        if hasattr(self, "_saved_result"):  # loaded from a file: the result as it was saved
            return out
        out["nuisance"] = {"chosen": self.choice_.chosen, "candidates": self.choice_.table}
        out["mass_std_parts_kg"] = self.choice_.std_parts
        return out


# Share of the torque difference's variance the model may leave unexplained before TS warns.
# It is large where the payload's torque is small against friction and noise: on the matching
# pairs of the model-mismatch suite up to 18 % (0.7 kg on a GP7 with asymmetric friction;
# median 0.05 %, benchmarks/bench_robust.py prints it), so this catches only gross mismatch.
# A recording from another robot is caught by its joint ranges (recording_warnings) and its arm's
# torque against the model's (arm_scale_warning).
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
