import os

import numpy as np
import pytest

# Starlette's TestClient sends "Host: testserver"; the server answers loopback names only by default
# (DNS-rebinding check), so the tests' in-process clients are allowed by name here.
os.environ.setdefault("QUADSAT_ALLOWED_HOSTS", "localhost,127.0.0.1,::1,testserver")

from sim_core.vehicle import PRESETS


@pytest.fixture
def os4():
    return PRESETS["os4"]


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
