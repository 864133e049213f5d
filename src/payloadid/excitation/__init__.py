"""Excitation trajectories: Fourier series, optimal design under limits, CSV and URScript export."""

from payloadid.excitation.design import (
    ExcitationConfig,
    ExcitationResult,
    check_limits,
    check_workspace,
    design_excitation,
    initial_guess,
)
from payloadid.excitation.export import urscript, write_csv, write_urscript
from payloadid.excitation.fourier import FourierTrajectory
from payloadid.excitation.workspace import Workspace

__all__ = [
    "ExcitationConfig", "ExcitationResult", "FourierTrajectory", "Workspace", "check_limits", "check_workspace",
    "design_excitation",
    "initial_guess", "urscript", "write_csv", "write_urscript",
]
