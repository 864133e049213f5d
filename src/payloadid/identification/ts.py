"""TS, the torque solution (seed 1): torque difference loaded minus unloaded along one
trajectory, regressed on the payload regressor with per-joint friction-difference terms."""

from __future__ import annotations

import time

import numpy as np

from payloadid.errors import PayloadIDError
from payloadid.identification.base import PayloadEstimator
from payloadid.identification.calibration import Calibration
from payloadid.identification.design import as_spec, difference_design, dynamics_for
from payloadid.identification.solve import equilibrated_cond, solve_payload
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
    warnings.append("torque per ampere is the catalog's nominal value; calibrate with a reference mass "
                    "(payloadid calibrate) for an accurate mass.")
    return spec.torque_per_amp()


def recording_warnings(*recs: Recording) -> list[str]:
    out = []
    for r in recs:
        src = r.meta.get("source", "a recording")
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
        warnings = recording_warnings(*(r for r in (unloaded, loaded) if r is not None))
        cal = load_calibration(self.calibration)  # read once: gains and error terms come from it
        gains = resolve_gains(spec, self.gains, cal, warnings)
        return spec, warnings, gains, cal, (cal.scale_terms() if cal is not None else [])


class TorqueSolution(ClassicalEstimator):
    method = "ts"

    def __init__(self, robot="ur5", weighting: str = "wls", inertia: str = "auto", physical: bool = True,
                 friction: bool = True, tracking_correction: bool = True, signal: SignalConfig | None = None,
                 gains=None, calibration=None, cond_limit: float = 300.0, min_excitation: float = 1e4,
                 load_friction: bool = True):
        self.robot, self.weighting, self.inertia, self.physical = robot, weighting, inertia, physical
        self.load_friction = load_friction
        self.friction, self.tracking_correction, self.signal = friction, tracking_correction, signal
        self.gains, self.calibration, self.cond_limit, self.min_excitation = gains, calibration, cond_limit, min_excitation

    def fit(self, loaded: Recording, unloaded: Recording | None = None) -> "TorqueSolution":
        t0 = time.perf_counter()
        spec, warnings, gains, cal, _ = self._start(loaded, unloaded)
        u, lo, self.alignment_ = prepare_pair(unloaded, loaded, self.signal)
        if self.alignment_["position_rms_rad"] > 0.01:
            warnings.append(f"the loaded run tracks the trajectory differently ({self.alignment_['position_rms_rad']:.3f} "
                            "rad RMS from the unloaded one); TS corrects for it with the nominal model.")
        dyn = dynamics_for(spec)
        y_pay, y_nuis, b = difference_design(dyn, u, lo, gains, self.friction, self.tracking_correction,
                                             self.load_friction)
        check_excitation(y_pay, self.min_excitation)
        fit = solve_payload(y_pay, y_nuis, b, inertia=self.inertia, weighting=self.weighting,
                            physical=self.physical, cond_limit=self.cond_limit,
                            b_uncertainty=gain_uncertainty(cal, u, lo, gains))
        self.gains_ = gains
        self._store(fit, spec.name, warnings)
        self.fit_time_s_ = time.perf_counter() - t0
        return self


def gain_uncertainty(cal: Calibration | None, u, lo, gains) -> list:
    """Right-hand-side sensitivities (d b, variance) to the calibration's errors."""
    if cal is None:
        return []
    db = lo.torque(gains) - u.torque(gains)
    return [(db * f, var) for f, var in cal.scale_terms()]


def check_excitation(y_pay, limit: float) -> None:
    """Too little excitation: mass and centre of mass cannot be told apart."""
    a = y_pay[:, :, :4].reshape(-1, 4)
    cond = equilibrated_cond(a)
    if not cond < limit:
        raise PayloadIDError(f"too little excitation: the mass and centre-of-mass columns of the payload regressor "
                             f"have condition number {cond:.3g} (limit {limit:g}); run an excitation trajectory "
                             "(payloadid excite) rather than a slow or single-joint motion.")
