"""The paper's controller configurations, checked by their defining properties (issue 12)."""
from __future__ import annotations

import numpy as np
import pytest

from sim_core.controllers.integral_lqr import IntegralLqrSettings
from sim_core.scenario import Scenario
from sim_core.simulate import simulate

HEAVY_X_STEP = {"plant": {"mass_scale": 1.2}, "duration_s": 15.0,
                "reference": {"type": "step", "to_m": [1.0, 0.0, 0.0], "at_s": 0.0}}


def _fly(controller: dict, **scenario):
    run = simulate(Scenario.model_validate({**HEAVY_X_STEP, **scenario, "controller": controller}))
    return run.states


def test_integral_lqr_integrates_z_only_by_default():
    assert IntegralLqrSettings().integral_axes == ("z",)


def test_default_integral_lqr_removes_the_mass_offset_without_x_overshoot():
    """+20 % mass, 1 m x step: the default (paper) integral LQR ends on the reference height with
    under 10 % x overshoot; plain LQR keeps a z offset, the all-axes variant overshoots in x."""
    paper = _fly({"type": "integral_lqr"})
    assert abs(paper[-1, 2]) < 1e-3
    assert paper[:, 0].max() - 1.0 < 0.10
    assert abs(paper[-1, 0] - 1.0) < 1e-3
    plain = _fly({"type": "lqr"})
    assert abs(plain[-1, 2]) > 0.05          # the offset the integral removes
    all_axes = _fly({"type": "integral_lqr", "integral_axes": ["x", "y", "z", "yaw"]})
    assert all_axes[:, 0].max() - 1.0 > 0.10  # why the paper integrates z only
