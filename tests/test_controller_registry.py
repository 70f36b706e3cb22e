"""The controller registry: the one list, unique kernel kinds, every kind dispatched, capabilities as data."""
from __future__ import annotations

import dataclasses
import importlib
import json

import numpy as np
import pytest

from sim_core.controllers import CONTROLLER_TYPES, registry
from sim_core.controllers.kernel import SCRATCH_SIZE, control_law
from sim_core.errors import ParameterError
from sim_core.vehicle import PRESETS

NOMINAL = PRESETS["os4"]


def _hover_inputs():
    x = np.zeros(17)
    x[6] = 1.0
    x[13:] = NOMINAL.hover_rotor_speed_rad_s
    ref = np.zeros(15)
    ref[11] = 1.0
    return x, ref


def test_kinds_are_unique_and_the_check_refuses_a_duplicate():
    kinds = [e.kind for e in registry.REGISTRY.values()]
    assert len(set(kinds)) == len(kinds)
    lqr = registry.REGISTRY["lqr"]
    clash = dataclasses.replace(registry.REGISTRY["fuzzy"], kind=lqr.kind)
    with pytest.raises(RuntimeError, match="share kernel kind"):
        registry._check((lqr, clash))


def test_the_scenario_union_is_the_registry():
    assert CONTROLLER_TYPES == tuple(e.settings_model for e in registry.REGISTRY.values())
    assert set(registry.REGISTRY) == {"open_loop", "pd", "lqr", "integral_lqr", "fuzzy", "geometric"}


@pytest.mark.parametrize("name", list(registry.REGISTRY))
def test_every_registered_kind_is_dispatched_to_its_own_law(name):
    entry = registry.REGISTRY[name]
    controller = entry.default_settings().build(NOMINAL)
    assert controller.kind == entry.kind
    x, ref = _hover_inputs()
    nominal = NOMINAL.to_vector()
    u_kernel = np.zeros(4)
    control_law(entry.kind, 0.0, x, ref, nominal, controller.parameters, controller.initial_memory(), 0.01, u_kernel)
    # At hover every controller asks for the weight; the kernel's unknown-kind branch commands zero.
    assert u_kernel[0] == pytest.approx(NOMINAL.weight_n, rel=1e-6)
    u_unknown = np.ones(4)
    control_law(max(e.kind for e in registry.REGISTRY.values()) + 1, 0.0, x, ref, nominal, controller.parameters,
                controller.initial_memory(), 0.01, u_unknown)
    assert np.all(u_unknown == 0.0)
    # The branch runs this controller's own law, not another one.
    module = importlib.import_module(entry.settings_model.__module__)
    assert module.KIND == entry.kind
    u_law = np.zeros(4)
    x2 = x.copy()
    x2[7] = 0.05          # a tilted state, so that the laws differ from each other
    x2[:3] = (0.3, -0.2, 0.1)
    x2[6:10] /= np.linalg.norm(x2[6:10])
    control_law(entry.kind, 0.0, x2, ref, nominal, controller.parameters, controller.initial_memory(), 0.01, u_kernel)
    module.law(0.0, x2, ref, nominal, controller.parameters, controller.initial_memory(), 0.01, u_law,
               np.empty(SCRATCH_SIZE))
    np.testing.assert_array_equal(u_kernel, u_law)


def test_resolve_accepts_names_dicts_and_models_and_names_bad_fields():
    assert registry.resolve("lqr").type == "lqr"
    model = registry.resolve({"type": "fuzzy", "outer_loop": "pd"})
    assert model.outer_loop == "pd"
    assert registry.resolve(model) is model
    with pytest.raises(ParameterError) as info:
        registry.resolve("nonsense", "controllers[1]")
    assert info.value.field == "controllers[1]" and "lqr" in info.value.reason
    with pytest.raises(ParameterError) as info:
        registry.resolve({"outer_loop": "pd"})
    assert info.value.field == "controller.type"
    with pytest.raises(ParameterError) as info:
        registry.resolve({"type": "pd", "tilt_max_deg": 100})
    assert info.value.field == "controller.tilt_max_deg"


def test_describe_is_json_and_its_defaults_validate_back():
    rows = json.loads(json.dumps(registry.describe()))
    assert [r["type"] for r in rows] == list(registry.REGISTRY)
    for row in rows:
        assert set(row["capabilities"]) == {f.name for f in dataclasses.fields(registry.Capabilities)}
        assert registry.resolve(row["default_settings"]) == registry.REGISTRY[row["type"]].default_settings()
    caps = {r["type"]: r["capabilities"] for r in rows}
    assert caps["integral_lqr"]["integral_action"] and not caps["lqr"]["integral_action"]
    assert not caps["open_loop"]["satellite_emulation"]


def test_emulation_settings_follow_the_declared_capability():
    for name in registry.with_capability("satellite_emulation"):
        settings = registry.emulation_settings(name, 7.5)
        assert settings.tilt_max_deg == 7.5
        for field in registry.REGISTRY[name].feedforward_fields:
            assert getattr(settings, field) is True
    off = registry.emulation_settings({"type": "lqr", "acceleration_feedforward": False, "body_rate_max_rad_s": 2.0}, 5.0)
    assert off.acceleration_feedforward is True and off.body_rate_max_rad_s == 2.0
    with pytest.raises(ParameterError) as info:
        registry.emulation_settings("open_loop", 7.5)
    assert info.value.field == "controller" and "tilt_max_deg" in info.value.reason


def test_firmware_and_compare_read_the_registry():
    from sim_core.compare import DEFAULT_CONTROLLERS, KNOWN_TYPES
    from sim_core.firmware import SUPPORTED_CONTROLLERS

    assert set(SUPPORTED_CONTROLLERS) == {t for t, e in registry.REGISTRY.items() if e.capabilities.firmware_export}
    assert KNOWN_TYPES == tuple(registry.REGISTRY)
    assert DEFAULT_CONTROLLERS == tuple(t for t, e in registry.REGISTRY.items() if e.compared_by_default)


def test_presets_publish_the_registry():
    from server.routers.presets import presets

    rows = [c.model_dump() for c in presets().controllers]
    assert [r["type"] for r in rows] == list(registry.REGISTRY)
    for row, described in zip(rows, registry.describe()):
        for key in ("type", "label", "kind", "capabilities", "default_settings"):
            assert row[key] == described[key]
        assert "properties" in row["json_schema"]
