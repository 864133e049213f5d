from pathlib import Path

import numpy as np
import pytest

from payloadid.dynamics import Dynamics
from payloadid.excitation import ExcitationConfig, design_excitation
from payloadid.robots import get_robot
from payloadid.sim import Twin, TwinConfig, payload_link

REPO = Path(__file__).resolve().parents[1]
UR10E_DATA = REPO.parent / "shared" / "data" / "ur10e"


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


@pytest.fixture(scope="session")
def ur10e_data():
    if not UR10E_DATA.is_dir():
        pytest.skip("real UR10e data folder is absent")
    return UR10E_DATA


@pytest.fixture(scope="session")
def twin_runs():
    """Twin runs (MuJoCo, default effects: drive gains 2 % off the catalog) of one excitation,
    three masses twice: for the networks' drive calibration (test_neural, test_live_network)."""
    return make_twin_runs([0.0, 1.0, 2.0, 0.0, 1.0, 2.0])


def make_twin_runs(masses):
    """twin_runs' twin and excitation, runs of these masses (kg)."""
    spec = get_robot("ur5")
    traj = design_excitation(Dynamics(spec), ExcitationConfig(maxiter=5, duration=8.0)).trajectory
    twin = Twin(spec, TwinConfig(), seed=5)
    recs = [twin.run(traj, payload_link(m, (0.0, 0.0, 0.05)) if m else None, run=k) for k, m in enumerate(masses)]
    return recs, list(masses)
