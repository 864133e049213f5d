"""GP, the global-parameter solution (seed 1): identify every base parameter of the arm
(plus armature and friction) on the loaded run; the payload is the change from a reference
model, the nominal description unless a better one is given."""

from __future__ import annotations

import time

import numpy as np

from payloadid.errors import PayloadIDError
from payloadid.identification.basefit import BaseFit, identify_base, payload_from_delta
from payloadid.identification.design import base_for, reference_variance, reference_vector
from payloadid.identification.base import register
from payloadid.identification.classical import ClassicalEstimator
from payloadid.identification.solve import one_blas_thread
from payloadid.identification.ts import goodness
from payloadid.recording.record import Recording
from payloadid.robots.spec import RobotSpec
from payloadid.signal.prepare import SignalConfig, prepare


@register("gp", "classical")
class GlobalParameters(ClassicalEstimator):
    needs_unloaded = False

    def __init__(self, robot="ur5", reference=None, weighting: str = "wls", inertia: str = "auto",
                 physical: bool = True, signal: SignalConfig | None = None, gains=None, calibration=None,
                 cond_limit: float = 300.0, load_friction: bool = True):
        """reference: None (the nominal description), a RobotSpec with better link parameters,
        or a BaseFit identified earlier on the unloaded arm."""
        self.robot, self.reference, self.weighting, self.inertia = robot, reference, weighting, inertia
        self.physical, self.signal, self.gains, self.calibration = physical, signal, gains, calibration
        self.cond_limit, self.load_friction = cond_limit, load_friction

    @one_blas_thread
    def fit(self, loaded: Recording, unloaded: Recording | None = None) -> "GlobalParameters":
        """The unloaded run, if given, is not used: GP compares the loaded arm with a model."""
        t0 = time.perf_counter()
        spec, warnings, gains, cal, terms = self._start(loaded, None)
        braking = None if cal is None else cal.braking
        lo = prepare(loaded, self.signal)
        fit_l = identify_base(spec, lo, gains, self.weighting, terms, self.load_friction, braking)
        dd = [(d, var) for d, (_, var) in zip(fit_l.sens, terms)]
        ref = self.reference
        if isinstance(ref, BaseFit):
            if len(ref.beta) != len(fit_l.beta):
                raise PayloadIDError("the GP reference fit was identified with a different friction model "
                                     "(load_friction); identify both alike.")
            beta_ref, cov_ref = ref.beta, ref.cov
            cov_ref_ls = ref.cov_ls if ref.cov_ls is not None else ref.cov
            if len(ref.sens) == len(terms):  # identified with the same calibration: its errors are shared
                dd = [(d - r, var) for (d, var), r in zip(dd, ref.sens)]
        elif ref is None or isinstance(ref, RobotSpec):
            if isinstance(ref, RobotSpec) and ref.dof != spec.dof:
                raise PayloadIDError(f"reference robot {ref.name} has {ref.dof} joints, {spec.name} has {spec.dof}.")
            bp = base_for(spec)
            beta_ref = bp.from_standard(reference_vector(spec, ref))
            extra = len(fit_l.beta) - len(beta_ref)  # friction: not compared
            beta_ref = np.concatenate([beta_ref, np.zeros(extra)])
            cov_ref = cov_ref_ls = np.zeros_like(fit_l.cov)
            # the description's own errors (reference_variance), each standard parameter's through
            # the base parameters, as errors shared by every row: not in the rows' weights (the
            # estimate stays the fit's own) nor raised with the fit's chi-square, which the same
            # errors make
            dd += [(np.concatenate([bp.K[:, k], np.zeros(extra)]), v)
                   for k, v in enumerate(reference_variance(spec, ref)) if v > 0]
            if ref is None:
                warnings.append("GP compares the loaded arm with the nominal description, so any error of the "
                                "nominal link parameters shows up in the payload.")
        else:
            raise PayloadIDError("GP reference must be None, a RobotSpec or a BaseFit.")
        if unloaded is not None:
            warnings.append("GP does not use the unloaded run; PD compares it with the loaded run.")
        fit = payload_from_delta(spec, fit_l.beta - beta_ref, fit_l.cov + cov_ref, inertia=self.inertia,
                                 cov_weight=fit_l.cov_ls + cov_ref_ls,
                                 physical=self.physical, cond_limit=self.cond_limit,
                                 residual_std=fit_l.residual_std, delta_uncertainty=dd)
        self.gains_, self.base_fit_ = gains, fit_l
        self.goodness_ = goodness(fit_l.residual_std, lo.torque(gains, braking), gains, lo)  # the loaded run's whole-arm fit
        self._store(fit, spec.name, warnings)
        self.fit_time_s_ = time.perf_counter() - t0
        return self
