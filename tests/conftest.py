from pathlib import Path

import numpy as np
import pytest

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
