"""Polling for the API tests that wait on a background job or a server process."""
from __future__ import annotations

import time


def wait_for(predicate, timeout_s: float = 120.0, period_s: float = 0.02):
    """Call ``predicate`` until it answers something true and return that; fail after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(period_s)
    raise AssertionError("condition not met in time")
