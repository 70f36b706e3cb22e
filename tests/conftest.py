import numpy as np
import pytest

from sim_core.vehicle import PRESETS


@pytest.fixture
def os4():
    return PRESETS["os4"]


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
