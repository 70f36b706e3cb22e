"""The paper's controller configurations, checked by their defining properties (issue 12)."""
from __future__ import annotations

import numpy as np
import pytest

from sim_core.controllers.integral_lqr import IntegralLqrSettings
from sim_core.scenario import Scenario
from sim_core.simulate import simulate
from sim_core.vehicle import IDEAL_OVERRIDES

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


ROLL_10 = [float(np.cos(np.radians(5.0))), float(np.sin(np.radians(5.0))), 0.0, 0.0]


@pytest.mark.parametrize("controller", ["lqr", "integral_lqr", "fuzzy"])
def test_attitude_only_mode_tracks_a_roll_step(controller):
    """A 10° roll step on an attitude_step reference (attitude_mode auto): 90 % within 1 s, settled
    within 2 % of 10°, and the height held; with the position loop on (attitude_mode position)
    the vehicle levels out instead, never reaching 90 %."""
    # The paper's (ideal) OS4: with the preset's motor lag the position loop levels the vehicle only
    # after the roll has passed 90 % (issue 24).
    base = {"duration_s": 4.0, "initial_state": {"position_m": [0, 0, 1]}, "vehicle": {"preset": "os4", **IDEAL_OVERRIDES},
            "reference": {"type": "attitude_step", "position_m": [0, 0, 1], "at_s": 0.5, "quaternion": ROLL_10}}
    run = simulate(Scenario.model_validate({**base, "controller": {"type": controller}}))
    step = run.metrics["attitude_step"]
    assert step["step_deg"] == pytest.approx(10.0, rel=1e-9)
    assert step["rise_time_s"] is not None and step["rise_time_s"] < 1.0
    assert step["settling_time_s"] is not None and step["settling_time_s"] < run.scenario.duration_s - 0.5
    assert abs(step["final_deg"] - 10.0) < 0.2
    # The response itself, from the states: within 2 % of 10° over the last second, height within 5 mm.
    q = run.states[:, 6:10]
    roll = np.degrees(2 * np.arctan2(q[:, 1], q[:, 0]))
    assert np.all(np.abs(roll[run.time_s > 3.0] - 10.0) < 0.2)
    assert np.max(np.abs(run.states[:, 2] - 1.0)) < 5e-3
    held = simulate(Scenario.model_validate({**base, "controller": {"type": controller, "attitude_mode": "position"}}))
    assert held.metrics["attitude_step"]["rise_time_s"] is None


def test_fuzzy_with_the_integral_outer_loop_removes_the_mass_offset():
    """+20 % mass at hover: fuzzy on the LQR outer loop keeps a z offset; on the integral LQR
    outer loop (integral_axes z, the default) it ends within 1 mm of the reference height."""
    hover = {"plant": {"mass_scale": 1.2}, "duration_s": 20.0, "initial_state": {"position_m": [0, 0, 1]},
             "reference": {"type": "hover", "position_m": [0, 0, 1]}}
    plain = simulate(Scenario.model_validate({**hover, "controller": {"type": "fuzzy"}})).states
    integral = simulate(Scenario.model_validate({**hover, "controller": {"type": "fuzzy", "outer_loop": "integral_lqr"}}))
    assert abs(plain[-1, 2] - 1.0) > 0.05
    assert abs(integral.states[-1, 2] - 1.0) < 1e-3
    assert integral.controller.info["outer_loop"]["integral_axes"] == ["z"]


def test_fuzzy_integral_axes_exclude_yaw():
    from pydantic import ValidationError

    with pytest.raises(ValidationError, match="integral_axes"):
        Scenario.model_validate({"controller": {"type": "fuzzy", "outer_loop": "integral_lqr", "integral_axes": ["yaw"]}})
