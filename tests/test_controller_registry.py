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


def test_the_scenario_union_is_the_registry_and_each_entry_names_its_own_module():
    assert CONTROLLER_TYPES == tuple(e.settings_model for e in registry.REGISTRY.values())
    assert len(registry.REGISTRY) >= 2
    for name, e in registry.REGISTRY.items():
        module = importlib.import_module(e.settings_model.__module__)
        assert e.settings_model.model_fields["type"].default == name
        assert (e.kind, e.law) == (module.KIND, module.law), f"{name}: the entry's kind or law is another module's"
        assert e.search_space == getattr(module, "SEARCH_SPACE", ()), name
        assert e.firmware is getattr(module, "FIRMWARE", None), name


def test_the_check_refuses_entries_that_contradict_themselves():
    lqr, pd = registry.REGISTRY["lqr"], registry.REGISTRY["pd"]
    with pytest.raises(RuntimeError, match="firmware"):
        registry._check((dataclasses.replace(lqr, firmware=None),))
    with pytest.raises(RuntimeError, match="writes"):
        registry._check((dataclasses.replace(pd, search_space=lqr.search_space),))
    with pytest.raises(RuntimeError, match="names settings"):
        registry._check((dataclasses.replace(pd, type="other"),))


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


def test_firmware_tuning_and_compare_read_the_registry():
    from sim_core.compare import DEFAULT_CONTROLLERS, KNOWN_TYPES
    from sim_core.firmware.generator import SUPPORTED_CONTROLLERS

    assert set(SUPPORTED_CONTROLLERS) == {t for t, e in registry.REGISTRY.items() if e.firmware is not None}
    assert KNOWN_TYPES == tuple(registry.REGISTRY)
    assert DEFAULT_CONTROLLERS == tuple(t for t, e in registry.REGISTRY.items() if e.compared_by_default)
    for name, e in registry.REGISTRY.items():
        assert registry.search_space(name) == e.search_space
        assert [p["name"] for p in e.describe()["search_space"]] == [p.name for p in e.search_space]


@pytest.mark.parametrize("name", registry.with_capability("acceleration_command"))
def test_acceleration_command_capability_is_honoured(name):
    """With the entry's feed-forward switches on (as satellite emulation sets them), a reference
    acceleration changes the commanded thrust, as the capability says."""
    settings = registry.emulation_settings(name, 30.0)
    controller = settings.build(NOMINAL)
    x, ref = _hover_inputs()
    nominal = NOMINAL.to_vector()
    u_still, u_pushed = np.zeros(4), np.zeros(4)
    control_law(controller.kind, 0.0, x, ref, nominal, controller.parameters, controller.initial_memory(), 0.01, u_still)
    pushed = ref.copy()
    pushed[8] = 1.0  # 1 m/s² up
    control_law(controller.kind, 0.0, x, pushed, nominal, controller.parameters, controller.initial_memory(), 0.01,
                u_pushed)
    assert u_pushed[0] == pytest.approx(u_still[0] + NOMINAL.mass_kg * 1.0, rel=1e-6)


@pytest.mark.parametrize("name", registry.with_capability("integral_action"))
def test_integral_action_capability_is_honoured(name):
    """A height error held for ten control steps moves the integral state and with it the thrust."""
    e = registry.REGISTRY[name]
    settings = e.settings_model.model_validate({"type": name, "integral_axes": ["z"], "anti_windup": False,
                                                **({"outer_loop": "integral_lqr"} if "outer_loop" in e.settings_model.model_fields else {})})
    controller = settings.build(NOMINAL)
    assert controller.memory_size > 0
    x, ref = _hover_inputs()
    ref[2] = 0.02  # 2 cm above the vehicle: no command saturates
    nominal = NOMINAL.to_vector()
    memory = controller.initial_memory()
    thrust = []
    for _ in range(10):
        u = np.zeros(4)
        control_law(controller.kind, 0.0, x, ref, nominal, controller.parameters, memory, 0.01, u)
        thrust.append(u[0])
    assert np.any(memory != 0.0)
    assert thrust[-1] > thrust[0]


@pytest.mark.parametrize("name", registry.with_capability("reference_feedforward"))
def test_reference_feedforward_capability_names_boolean_switches(name):
    e = registry.REGISTRY[name]
    assert e.feedforward_fields
    for field in e.feedforward_fields:
        assert e.settings_model.model_fields[field].annotation is bool


def test_the_template_controller_passes_the_registry_checks():
    """The commented template (sim_core/controllers/template.py) is the shape of a new controller: an
    entry made from it passes every check an entry must pass (it is not registered)."""
    from sim_core.controllers import template

    entry = registry.ControllerEntry("template", template.TemplateSettings, template.KIND, template.law,
                                     "Template", registry.Capabilities(), search_space=template.SEARCH_SPACE)
    registry._check((*registry.REGISTRY.values(), dataclasses.replace(
        entry, kind=max(e.kind for e in registry.REGISTRY.values()) + 1)))
    controller = template.TemplateSettings().build(NOMINAL)
    assert controller.name == "template" and controller.parameters.size == template.PARAMETERS.size


def test_presets_publish_the_registry():
    from server.routers.presets import presets

    rows = [c.model_dump() for c in presets().controllers]
    assert [r["type"] for r in rows] == list(registry.REGISTRY)
    for row, described in zip(rows, registry.describe()):
        for key in ("type", "label", "kind", "capabilities", "default_settings"):
            assert row[key] == described[key]
        assert "properties" in row["json_schema"]
