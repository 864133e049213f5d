"""Rigid-body dynamics, regressors, base parameters and inertial-parameter conversions."""

from payloadid.dynamics.base import BaseParameters, base_parameters, full_regressor, random_states
from payloadid.dynamics.model import Dynamics, build_pinocchio, stack
from payloadid.dynamics.params import (
    check_physical,
    from_vector,
    is_physical,
    pseudo_inertia,
    to_vector,
    transform_matrix,
)

__all__ = [
    "BaseParameters", "Dynamics", "base_parameters", "build_pinocchio", "check_physical", "from_vector",
    "full_regressor", "is_physical", "pseudo_inertia", "random_states", "stack", "to_vector", "transform_matrix",
]
