"""Classical payload identification: TS, GP and PD least squares, physical consistency,
reference-mass calibration and the Cramer-Rao bound."""

from payloadid.identification.base import NotFittedError, PayloadEstimator
from payloadid.identification.basefit import BaseFit, identify_base
from payloadid.identification.calibration import Calibration
from payloadid.identification.gp import GlobalParameters
from payloadid.identification.pd import ParameterDifference
from payloadid.identification.reference import calibrate
from payloadid.identification.ts import TorqueSolution

METHODS = {"ts": TorqueSolution, "gp": GlobalParameters, "pd": ParameterDifference}

__all__ = [
    "METHODS", "BaseFit", "Calibration", "GlobalParameters", "NotFittedError", "ParameterDifference",
    "PayloadEstimator", "TorqueSolution", "calibrate", "identify_base",
]
