"""A batch given as a list of scenarios designs each distinct controller once (sim_core.simulate.build_controllers)."""
from __future__ import annotations

import numpy as np
import pytest

from sim_core.controllers.lqr import LqrSettings
from sim_core.scenario import Scenario
from sim_core.simulate import build_controller, build_controllers, simulate_batch


@pytest.fixture
def counted_builds(monkeypatch):
    calls = []
    original = LqrSettings.build

    def build(self, nominal, context=None):
        calls.append((nominal.mass_kg, context))
        return original(self, nominal, context) if context is not None else original(self, nominal)

    monkeypatch.setattr(LqrSettings, "build", build)
    return calls


def _member(i: int, **changes) -> Scenario:
    # Validated one by one, as a JSON list of scenarios is: no sub-model is shared between members.
    data = {"controller": {"type": "lqr"}, "plant": {"mass_scale": 1.0 + 0.01 * i}, "seed": i,
            "initial_state": {"position_m": [0.1 * i, 0.0, 0.0]}, "duration_s": 0.05}
    data.update(changes)
    return Scenario.model_validate(data)


def test_members_sharing_vehicle_settings_and_context_share_one_design(counted_builds):
    scenarios = [_member(i) for i in range(20)]
    controllers = build_controllers(scenarios)
    assert len(counted_builds) == 1
    assert all(c is controllers[0] for c in controllers)
    # The one design is the design each member would get on its own.
    np.testing.assert_array_equal(controllers[0].parameters, build_controller(scenarios[7]).parameters)


def test_members_with_another_nominal_vehicle_settings_or_heading_get_their_own_design(counted_builds):
    heavy = {"preset": "os4", "mass_kg": 0.6}
    scenarios = [_member(0), _member(1, vehicle=heavy), _member(2), _member(3, vehicle=heavy),
                 _member(4, controller={"type": "lqr", "tilt_max_deg": 20.0}),
                 _member(5, reference={"type": "hover", "position_m": [0, 0, 1], "yaw_rad": 0.5})]
    controllers = build_controllers(scenarios)
    assert len(counted_builds) == 4
    assert controllers[0] is controllers[2] and controllers[1] is controllers[3]
    assert len({id(c) for c in controllers}) == 4
    assert controllers[1].nominal.mass_kg == 0.6 and controllers[0].nominal.mass_kg != 0.6
    assert not np.array_equal(controllers[0].parameters, controllers[1].parameters)
    assert counted_builds[3][1].initial_yaw_rad == 0.5
    for s, c in zip(scenarios, controllers):
        np.testing.assert_array_equal(c.parameters, build_controller(s).parameters)


def test_a_member_whose_controller_cannot_be_built_is_reported_at_its_field():
    from sim_core.errors import ParameterError

    scenarios = [_member(0), _member(1, controller={"type": "lqr", "zeta_max": {"zz": 1.0}})]
    with pytest.raises(ParameterError) as info:
        build_controllers(scenarios)
    assert info.value.location[0] == "controller"


def test_simulate_batch_of_a_list_flies_the_shared_design(counted_builds):
    scenarios = [_member(i) for i in range(3)]
    result = simulate_batch(scenarios)
    assert len(counted_builds) == 1
    assert result.controllers[0] is result.controllers[2]
