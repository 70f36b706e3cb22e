import os

import numpy as np
import pytest
from hypothesis import settings

# Starlette's TestClient sends "Host: testserver"; the server answers loopback names only by default
# (DNS-rebinding check), so the tests' in-process clients are allowed by name here.
os.environ.setdefault("QUADSAT_ALLOWED_HOSTS", "localhost,127.0.0.1,::1,testserver")

from sim_core.vehicle import PRESETS

# CI (CI=true) draws hypothesis examples from a fixed seed, so a run on a submission is repeatable;
# on a developer's machine every run explores new examples (and a failure found there is a real bug).
settings.register_profile("ci", derandomize=True, database=None, print_blob=True)
if os.environ.get("CI"):
    settings.load_profile("ci")


@pytest.fixture
def os4():
    return PRESETS["os4"]


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
