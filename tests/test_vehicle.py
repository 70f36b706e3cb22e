"""Vehicle parameters: derived quantities, presets, and one error type for impossible values."""
import dataclasses
import math

import numpy as np
import pytest

from sim_core.errors import ParameterError
from sim_core.mixer import inputs_to_rotor_speeds, rotor_speeds_to_inputs
from hypothesis import given, settings, strategies as st

from sim_core.scenario import SCALE_AT_ONCE_MIN
from sim_core.vehicle import PRESETS, VEHICLE, VehicleParameters, vehicle_from_preset


def test_os4_derived_limits_match_design(os4):
    # docs/DESIGN.md §6.1: U1max = 9.68 N, U2max = 0.556 N·m, U4max = 0.116 N·m, hover ≈ 225.7 rad/s.
    assert os4.thrust_max_n == pytest.approx(9.68, abs=0.005)
    assert os4.roll_torque_max_nm == pytest.approx(0.556, abs=0.001)
    assert os4.yaw_torque_max_nm == pytest.approx(0.116, abs=0.001)
    assert os4.hover_rotor_speed_rad_s == pytest.approx(225.7, abs=0.05)
    assert os4.thrust_to_weight == pytest.approx(9.676 / (0.65 * 9.81), rel=1e-3)


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_presets_hover_within_rotor_range(name):
    v = PRESETS[name]
    assert v.rotor_speed_min_rad_s < v.hover_rotor_speed_rad_s < v.rotor_speed_max_rad_s
    assert 4 * v.thrust_coefficient * v.hover_rotor_speed_rad_s**2 == pytest.approx(v.weight_n)


def test_parameters_are_immutable(os4):
    with pytest.raises(dataclasses.FrozenInstanceError):
        os4.mass_kg = 1.0


@pytest.mark.parametrize(
    "overrides, field",
    [
        ({"mass_kg": -0.1}, "mass_kg"),
        ({"mass_kg": 0.0}, "mass_kg"),
        ({"mass_kg": math.nan}, "mass_kg"),
        ({"arm_length_m": math.inf}, "arm_length_m"),
        ({"inertia_kgm2": (7.5e-3, -7.5e-3, 1.3e-2)}, "inertia_kgm2"),
        ({"inertia_kgm2": ((1e-2, 2e-2, 0), (2e-2, 1e-2, 0), (0, 0, 1e-2))}, "inertia_kgm2"),  # indefinite
        ({"inertia_kgm2": ((1e-2, 1e-3, 0), (0, 1e-2, 0), (0, 0, 1e-2))}, "inertia_kgm2"),  # not symmetric
        ({"inertia_kgm2": (1e-3, 1e-3, 1e-2)}, "inertia_kgm2"),  # triangle inequality
        ({"mass_kg": 1.0}, "mass_kg"),  # 9.68 N cannot lift 9.81 N: the changed field is named
        ({"rotor_speed_max_rad_s": 10.0}, "rotor_speed_max_rad_s"),  # the same rule, another field
        ({"thrust_coefficient": 1e-6}, "thrust_coefficient"),
        ({"rotor_speed_min_rad_s": 300.0}, "rotor_speed_min_rad_s"),  # above the maximum
        ({"thrust_coefficient": 0.0}, "thrust_coefficient"),
        ({"motor_time_constant_s": -0.01}, "motor_time_constant_s"),
        ({"rotor_inertia_kgm2": -1e-5}, "rotor_inertia_kgm2"),
    ],
)
def test_invalid_parameters_name_the_field(overrides, field):
    with pytest.raises(ParameterError) as info:
        vehicle_from_preset("os4", overrides)
    assert info.value.field == field
    assert field in str(info.value)


def test_unknown_preset_is_a_parameter_error():
    with pytest.raises(ParameterError, match="unknown vehicle preset"):
        vehicle_from_preset("nope")


def test_scaled_plant_keeps_inertia_positive_definite(os4):
    plant = os4.scaled(mass_scale=1.2, inertia_scale=(1.1, 0.9, 1.0), thrust_coefficient_scale=0.95)
    assert plant.mass_kg == pytest.approx(0.78)
    assert np.all(np.linalg.eigvalsh(plant.inertia) > 0)
    assert plant.inertia[0, 0] == pytest.approx(1.1 * os4.inertia[0, 0])
    assert plant.thrust_coefficient == pytest.approx(0.95 * os4.thrust_coefficient)


def test_mixer_round_trip(os4, rng):
    omega = rng.uniform(50.0, 270.0, size=(200, 4))
    u = rotor_speeds_to_inputs(omega, os4)
    back, saturated = inputs_to_rotor_speeds(u, os4)
    np.testing.assert_allclose(back, omega, rtol=1e-12)
    assert not saturated.any()


def test_mixer_saturates_and_reports(os4):
    u = np.array([[os4.thrust_max_n * 1.2, 0, 0, 0], [os4.weight_n, 0, 0, 0]])
    omega, saturated = inputs_to_rotor_speeds(u, os4)
    assert saturated.tolist() == [True, False]
    assert np.all(omega[0] == os4.rotor_speed_max_rad_s)
    np.testing.assert_allclose(omega[1], os4.hover_rotor_speed_rad_s)


def test_mixer_signs_follow_the_layout(os4):
    hover = os4.hover_rotor_speed_rad_s
    u = rotor_speeds_to_inputs([hover, hover + 10, hover, hover - 10], os4)
    assert u[1] > 0 and abs(u[2]) < 1e-12  # rotor 2 (+y) faster: positive roll torque
    u = rotor_speeds_to_inputs([hover + 10, hover, hover - 10, hover], os4)
    assert u[2] < 0  # rotor 1 (+x) faster: nose up is negative pitch torque about +y
    u = rotor_speeds_to_inputs([hover + 10, hover, hover + 10, hover], os4)
    assert u[3] > 0  # clockwise rotors 1, 3 faster: drag torque on the body about +z


def test_absurdly_large_values_are_a_parameter_error_not_an_overflow():
    with pytest.raises(ParameterError) as info:
        vehicle_from_preset("os4", {"thrust_coefficient": 1e300, "rotor_speed_max_rad_s": 1e200})
    assert "overflow" in info.value.reason


@given(scales=st.lists(st.tuples(st.floats(0.8, 1.2), st.floats(0.97, 1.03), st.floats(0.97, 1.03), st.floats(0.97, 1.03),
                                 st.floats(1.0, 1.5)), min_size=1, max_size=20))
def test_vectors_of_many_vehicles_equal_each_vehicles_own_vector_bit_for_bit(scales):
    """pack_batch packs the plants of a batch at once (one batched inverse); every row must be
    the vector the vehicle packs alone, to the bit (the two kernels and the pinned runs rely on it)."""
    base = PRESETS["os4"]
    vehicles = [base.scaled(mass, (ix, iy, iz), thrust) for mass, ix, iy, iz, thrust in scales]
    rows = VehicleParameters.to_vectors(vehicles)
    alone = np.stack([v.to_vector() for v in vehicles])
    assert rows.shape == alone.shape and np.array_equal(rows.view(np.int64), alone.view(np.int64))


def test_pack_rows_names_a_wrong_field_or_shape():
    with pytest.raises(KeyError, match="mass_kg"):
        VEHICLE.pack_rows(2, {"mass_kg": [1.0, 2.0]})
    with pytest.raises(ValueError, match="inertia"):
        VEHICLE.pack_rows(2, {"inertia": np.zeros((2, 3))})


_SCALE = st.floats(0.5, 1.4)


@settings(max_examples=60, deadline=None)
@given(preset=st.sampled_from(sorted(PRESETS)), near_limit=st.booleans(), impossible_at=st.none() | st.integers(0, 99),
       plants=st.lists(st.tuples(_SCALE, st.one_of(_SCALE, st.tuples(_SCALE, _SCALE, _SCALE)), st.floats(1.0, 1.5), _SCALE),
                       min_size=SCALE_AT_ONCE_MIN, max_size=2 * SCALE_AT_ONCE_MIN))
def test_plant_vectors_equal_each_plant_vehicle_or_raise_its_first_error(preset, near_limit, impossible_at, plants):
    """pack_batch scales the members' nominal vehicle at once; it must give every member's own
    plant_vehicle vector to the bit, and refuse a batch with an impossible plant with that plant's
    own error (thrust below weight, an inertia breaking the triangle inequality). ``near_limit``
    adds a member on the thrust-to-weight limit, which the scalar validation must decide;
    ``impossible_at`` puts a plant too heavy to lift among the others."""
    from sim_core.scenario import Scenario, plant_vectors

    nominal = PRESETS[preset]
    if near_limit:
        plants = [*plants, (nominal.thrust_to_weight, 1.0, 1.0, 1.0), (0.999999999 * nominal.thrust_to_weight, 1.0, 1.0, 1.0)]
    if impossible_at is not None:
        plants.insert(impossible_at % len(plants), (1.1 * nominal.thrust_to_weight, 1.0, 1.0, 1.0))
    base = Scenario(vehicle=preset)
    members = [base.model_copy(update={"plant": base.plant.model_copy(update={
        "mass_scale": m, "inertia_scale": i, "thrust_coefficient_scale": t, "drag_coefficient_scale": d})})
        for m, i, t, d in plants]
    first_error = None
    for member in members:
        try:
            member.plant_vehicle
        except ParameterError as exc:
            first_error = exc
            break
    fresh = [m.model_copy(update={"name": "fresh"}) for m in members]  # keeps nominal, derives the plant anew
    for m in fresh:
        m.__dict__.pop("plant_vehicle", None)
    if first_error is None:
        rows = plant_vectors(fresh)
        alone = VehicleParameters.to_vectors([m.plant_vehicle for m in members])
        assert np.array_equal(rows.view(np.int64), alone.view(np.int64))
    else:
        with pytest.raises(ParameterError) as info:
            plant_vectors(fresh)
        assert (info.value.location, info.value.message) == (first_error.location, first_error.message)


def test_plant_vectors_of_mixed_members_keep_each_members_row():
    """Members of several vehicle specifications, large and small groups, some with their plant
    vehicle already derived, interleaved: every row must still be that member's own."""
    from sim_core.scenario import Scenario, plant_vectors

    rng = np.random.default_rng(4)
    os4, crazyflie = Scenario(vehicle="os4"), Scenario(vehicle="crazyflie")
    members = []
    for i in range(3 * SCALE_AT_ONCE_MIN):
        base = crazyflie if i % 7 == 3 else os4
        member = base.model_copy(update={"plant": base.plant.model_copy(update={
            "mass_scale": float(rng.uniform(0.8, 1.2)), "inertia_scale": float(rng.uniform(0.8, 1.2))})})
        if i % 5 == 1:
            member.plant_vehicle  # noqa: B018 (derived before packing)
        members.append(member)
    expected = VehicleParameters.to_vectors([m.plant_vehicle for m in
                                             [m.model_copy(update={"name": "copy"}) for m in members]])
    assert np.array_equal(plant_vectors(members).view(np.int64), expected.view(np.int64))
