"""Classical payload identification: TS, GP and PD least squares, physical consistency,
reference-mass calibration and the Cramer-Rao bound."""

from payloadid.identification.base import REGISTRY, NotFittedError, PayloadEstimator, get_estimator, register
from payloadid.identification.classical import ClassicalEstimator
from payloadid.identification.basefit import BaseFit, identify_base
from payloadid.identification.calibration import Calibration
from payloadid.identification.gp import GlobalParameters
from payloadid.identification.pd import ParameterDifference
from payloadid.identification.reference import calibrate
from payloadid.identification.ts import TorqueSolution

METHODS = {"ts": TorqueSolution, "gp": GlobalParameters, "pd": ParameterDifference}  # the classical family

__all__ = [
    "METHODS", "REGISTRY", "BaseFit", "Calibration", "ClassicalEstimator", "get_estimator", "register", "GlobalParameters", "NotFittedError", "ParameterDifference",
    "PayloadEstimator", "TorqueSolution", "calibrate", "identify_base",
]
