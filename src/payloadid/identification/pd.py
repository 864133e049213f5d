"""PD, the parameter-difference solution (seed 1): identify the arm's base parameters on
the unloaded and on the loaded run separately; the payload is their difference, mapped
back through the regrouping of the last link's parameters."""

from __future__ import annotations

import time

from payloadid.identification.basefit import identify_base, payload_from_delta
from payloadid.identification.base import register
from payloadid.identification.classical import ClassicalEstimator
from payloadid.identification.solve import one_blas_thread
from payloadid.identification.ts import goodness
from payloadid.recording.record import Recording
from payloadid.signal.prepare import SignalConfig, prepare


@register("pd", "classical")
class ParameterDifference(ClassicalEstimator):

    def __init__(self, robot="ur5", weighting: str = "wls", inertia: str = "auto", physical: bool = True,
                 signal: SignalConfig | None = None, gains=None, calibration=None, cond_limit: float = 300.0,
                 load_friction: bool = True):
        self.robot, self.weighting, self.inertia, self.physical = robot, weighting, inertia, physical
        self.load_friction = load_friction
        self.signal, self.gains, self.calibration, self.cond_limit = signal, gains, calibration, cond_limit

    @one_blas_thread
    def fit(self, loaded: Recording, unloaded: Recording | None = None) -> "ParameterDifference":
        """The two runs need not follow the same trajectory: each is identified on its own."""
        t0 = time.perf_counter()
        spec, warnings, gains, cal, terms = self._start(loaded, unloaded)
        braking = None if cal is None else cal.braking
        mu, ml = prepare(unloaded, self.signal), prepare(loaded, self.signal)
        fu = identify_base(spec, mu, gains, self.weighting, terms, self.load_friction, braking)
        fl = identify_base(spec, ml, gains, self.weighting, terms, self.load_friction, braking)
        # one scale error moves both fits: its effect on the difference is the difference of effects
        dd = [(sl - su, var) for sl, su, (_, var) in zip(fl.sens, fu.sens, terms)]
        fit = payload_from_delta(spec, fl.beta - fu.beta, fl.cov + fu.cov, inertia=self.inertia,
                                 physical=self.physical, cond_limit=self.cond_limit,
                                 residual_std=fl.residual_std, delta_uncertainty=dd, cov_weight=fl.cov_ls + fu.cov_ls)
        self.gains_, self.base_fits_ = gains, (fu, fl)
        self.goodness_ = goodness(fl.residual_std, ml.torque(gains, braking), gains, ml)  # the loaded run's whole-arm fit
        self._store(fit, spec.name, warnings)
        self.fit_time_s_ = time.perf_counter() - t0
        return self
