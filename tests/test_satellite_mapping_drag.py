"""The mapping's quadrotor checks with the vehicle's aerodynamics (issue 24, docs/DESIGN.md §12).

At each sample of the planned lab trajectory the rotors must produce ``m a + m g e3 + D(v)``, with
``D`` the drag of the planned motion through still air (rotor drag, induced inflow, parasitic and
body drag): the checks take ``f = a + g e3 + D(v)/m``, and the smallest time scale is solved on
that combined demand. The references here are the plant's own aerodynamic force
(``aerodynamic_wrench``) on the controllers' attitude (``attitude_from_force``), closed forms of a
constant-velocity flight, and today's figures of a vehicle without aerodynamics.
"""
from __future__ import annotations

import functools
import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from sim_core import quaternion
from sim_core.controllers.common import attitude_from_force
from sim_core.rigid_body import aerodynamic_wrench
from sim_core.satellite.mapping import (_DRAG_LIMITS, _Demands, drag_specific_force, map_satellite,
                                        quadrotor_capability, specific_thrust_with_drag)
from sim_core.satellite.request import MappingRequest
from sim_core.satellite.similarity import satellite_samples, similarity_map
from sim_core.vehicle import GRAVITY_M_S2, IDEAL_OVERRIDES, PRESETS, VehicleParameters, vehicle_from_preset

ROOT = Path(__file__).resolve().parents[1]
G = GRAVITY_M_S2
OS4 = PRESETS["os4"]
# Every coefficient set and different per axis, so that the attitude matters.
ANISOTROPIC = vehicle_from_preset("os4", {"body_drag_n_s_m": (0.02, 0.03, 0.05),
                                          "parasitic_drag_n_s2_m2": (0.01, 0.015, 0.02)})
# Rotor drag = inflow and the same frame drag on every axis: the drag is along the velocity whatever the attitude.
ISOTROPIC = vehicle_from_preset("os4", {"inflow_coefficient_kg_rad": OS4.rotor_drag_coefficient_kg_rad,
                                        "body_drag_n_s_m": (0.03, 0.03, 0.03),
                                        "parasitic_drag_n_s2_m2": (0.01, 0.01, 0.01)})
IDEAL = {"preset": "os4", **IDEAL_OVERRIDES}


def _plant_drag(vehicle: VehicleParameters, v: np.ndarray, f: np.ndarray, yaw: float) -> np.ndarray:
    """``−F/m`` of the plant's aerodynamics at the controllers' attitude for ``f``, four rotors sharing ``m |f|``."""
    q = np.empty(4)
    attitude_from_force.py_func(f, yaw, q)
    r = quaternion.to_rotation_matrix(q)
    u = r.T @ v
    omega = math.sqrt(vehicle.mass_kg * float(np.linalg.norm(f)) / (4.0 * vehicle.thrust_coefficient))
    fx, fy, fz, *_ = aerodynamic_wrench.py_func(
        u[0], u[1], u[2], 0.0, 0.0, 0.0, omega, omega, omega, omega, vehicle.arm_length_m,
        vehicle.rotor_drag_coefficient_kg_rad, vehicle.inflow_coefficient_kg_rad, *vehicle.body_drag_n_s_m,
        *vehicle.parasitic_drag_n_s2_m2)
    return -(r @ np.array([fx, fy, fz])) / vehicle.mass_kg


def _plant_specific_thrust(vehicle: VehicleParameters, a: np.ndarray, v: np.ndarray, yaw: float) -> np.ndarray:
    """``f = a + g e3 + D(v, f)/m`` per sample by plain fixed-point iteration on the plant's force."""
    out = np.empty_like(a)
    for k in range(len(a)):
        base = a[k] + [0.0, 0.0, G]
        f = base.copy()
        for _ in range(60):
            f_next = base + _plant_drag(vehicle, v[k], f, yaw)
            if np.abs(f_next - f).max() < 1e-14 * np.abs(f_next).max():
                f = f_next
                break
            f = f_next
        out[k] = f
    return out


# --- the drag model ------------------------------------------------------------------------------

vectors = st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3).map(np.array)


@settings(max_examples=60, deadline=None)
@given(v=vectors, a=vectors, yaw=st.floats(-math.pi, math.pi))
def test_drag_is_the_plants_aerodynamic_force_at_the_controllers_attitude(v, a, yaw):
    f = a + [0.0, 0.0, G]
    got = drag_specific_force(ANISOTROPIC, v[None], f[None], yaw)[0]
    np.testing.assert_allclose(got, _plant_drag(ANISOTROPIC, v, f, yaw), rtol=1e-12, atol=1e-15)


@settings(max_examples=30, deadline=None)
@given(v=vectors, a=vectors, yaw=st.floats(-math.pi, math.pi))
def test_specific_thrust_is_the_fixed_point_of_the_plants_force(v, a, yaw):
    f, drag = specific_thrust_with_drag(ANISOTROPIC, a[None], v[None], yaw)
    np.testing.assert_allclose(f[0], a + [0.0, 0.0, G] + _plant_drag(ANISOTROPIC, v, f[0], yaw), rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(drag[0], f[0] - a - [0.0, 0.0, G], atol=1e-13)


# --- closed forms: flight at constant velocity ----------------------------------------------------

def _constant_velocity(velocity_lab: tuple[float, float, float], duration_s: float = 10.0, samples: int = 101):
    t = np.linspace(0.0, duration_s, samples)
    v = np.broadcast_to(np.asarray(velocity_lab, dtype=float), (samples, 3)).copy()
    return {"time_s": t, "velocity_m_s": v, "acceleration_m_s2": np.zeros((samples, 3)),
            "position_m": t[:, None] * v}


@pytest.mark.parametrize("speed", [0.3, 1.0, 2.5])
@pytest.mark.parametrize("time_scale", [0.5, 1.0, 2.0])
def test_constant_velocity_demand_is_the_drag_alone(speed, time_scale):
    """No acceleration planned: the horizontal demand is ``D(V)/m`` at ``V = v/λ_T``, with the rotors carrying ``m |f|``."""
    demands = _Demands(_constant_velocity((speed, 0.0, 0.0)), 1.0, np.eye(3), 10.0, ISOTROPIC.mass_kg, ISOTROPIC)
    m, lab_speed = ISOTROPIC.mass_kg, speed / time_scale
    d = demands.value("horizontal_acceleration", time_scale)
    thrust = m * math.hypot(G, d)
    assert m * d == pytest.approx(ISOTROPIC.horizontal_drag_n(lab_speed, thrust_n=thrust), rel=1e-12)
    assert d > 0.0 and demands.drag_share("horizontal_acceleration", time_scale) == d  # all of it is drag
    assert demands.value("thrust", time_scale) == pytest.approx(thrust, rel=1e-12)
    assert demands.value("tilt", time_scale) == pytest.approx(math.degrees(math.atan2(d, G)), rel=1e-12)
    assert demands.value("climb_acceleration", time_scale) == 0.0
    assert demands.value("angular_acceleration", time_scale) == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize("climb_m_s", [0.5, -0.5, 2.0])
def test_constant_climb_demand_is_the_inflow_and_frame_drag(climb_m_s):
    """Climbing at W: the rotors lose ``4 k_z Ω W`` (inflow) and the frame ``c_z W + c_D,z W |W|``; descending gains them."""
    demands = _Demands(_constant_velocity((0.0, 0.0, climb_m_s)), 1.0, np.eye(3), 10.0, OS4.mass_kg, OS4)
    m, w = OS4.mass_kg, climb_m_s
    up = demands.value("climb_acceleration", 1.0) - demands.value("descent_acceleration", 1.0)  # D_z/m, signed
    omega = math.sqrt(m * (G + up) / (4.0 * OS4.thrust_coefficient))
    expected = (4.0 * OS4.inflow_coefficient_kg_rad * omega + OS4.body_drag_n_s_m[2]) * w \
        + OS4.parasitic_drag_n_s2_m2[2] * w * abs(w)
    assert m * up == pytest.approx(expected, rel=1e-12)
    assert math.copysign(1.0, up) == math.copysign(1.0, w)
    assert demands.value("thrust", 1.0) == pytest.approx(m * (G + up), rel=1e-12)
    assert demands.value("horizontal_acceleration", 1.0) == 0.0


# --- no aerodynamics: today's figures --------------------------------------------------------------

# The quadrotor checks' ``required`` and λ_T minimum of the mapping before the drag entered it
# (main at a289e48), for the OS4 without aerodynamics.
TODAY_WITHOUT_DRAG = {
    "circumnavigation_3u": {"minimum": 0.0013627441712336093, "horizontal_acceleration": 0.08052048869215339,
                            "climb_acceleration": 0.039478417604357434, "descent_acceleration": 0.039478417604357434,
                            "thrust": 6.402160971442833, "tilt": 0.4702768729336031, "speed": 0.3844570138659383,
                            "angular_acceleration": 0.0003600536198012116},
    "circumnavigation_3u_rushed": {"minimum": 0.0013627441712336093, "horizontal_acceleration": 2.8987375929175228,
                                   "climb_acceleration": 1.4212230337568679, "descent_acceleration": 1.4212230337568679,
                                   "thrust": 7.300294971941965, "tilt": 16.627653478031576, "speed": 2.30674208319563,
                                   "angular_acceleration": 0.49917033347666834},
    "v_bar_approach_6u": {"minimum": 0.0015787862439150667, "horizontal_acceleration": 0.027047470543412173,
                          "climb_acceleration": 0.0, "descent_acceleration": 0.0, "thrust": 6.37652423632911,
                          "tilt": 0.15797165971634297, "speed": 0.23625000000000002,
                          "angular_acceleration": 0.00034250294091749063},
    "r_bar_approach_smallsat": {"minimum": 0.00079734375, "horizontal_acceleration": 0.0,
                                "climb_acceleration": 0.01825704261680321, "descent_acceleration": 0.01825704261680321,
                                "thrust": 6.388367077700923, "tilt": 0.0, "speed": 0.15946875, "angular_acceleration": 0.0},
}


def _example(name: str) -> dict:
    return json.loads((ROOT / "examples" / "satellite" / f"{name}.json").read_text())


@pytest.mark.parametrize("name", sorted(TODAY_WITHOUT_DRAG))
def test_a_vehicle_without_aerodynamics_gives_todays_figures_bit_for_bit(name):
    result = map_satellite(MappingRequest.model_validate({**_example(name), "vehicle": IDEAL}))
    expected = TODAY_WITHOUT_DRAG[name]
    assert result.time_scale_range.minimum == expected["minimum"]
    for limit, required in expected.items():
        if limit != "minimum":
            assert result.quadrotor[limit].required == required, limit
            assert result.quadrotor[limit].drag is None


@pytest.mark.parametrize("name", sorted(TODAY_WITHOUT_DRAG))
def test_the_drag_raises_the_demand_by_what_it_reports(name):
    real = map_satellite(MappingRequest.model_validate(_example(name)))
    ideal = map_satellite(MappingRequest.model_validate({**_example(name), "vehicle": IDEAL}))
    assert real.quadrotor["speed"].drag is None and real.quadrotor["speed"].required == ideal.quadrotor["speed"].required
    for limit in _DRAG_LIMITS:
        check = real.quadrotor[limit]
        assert check.required - check.drag == pytest.approx(ideal.quadrotor[limit].required, rel=1e-12, abs=1e-15)
        assert "drag" in check.description
    moving = ideal.quadrotor["horizontal_acceleration"].required > 0
    assert not moving or real.quadrotor["horizontal_acceleration"].drag > 0  # the motion's own drag always costs


# --- drag decides: infeasible at the budget, feasible at the reported minimum -----------------------

# V-bar over 100 m in a 5 s flight: 1.08 m/s² planned (within 0.7 g tan 10° = 1.21), 1.58 m/s peak speed,
# whose drag (≈ 0.29 V m/s² of rotor drag on OS4) takes the horizontal demand to 1.35 m/s².
RUSHED_V_BAR = {"satellite": {"maneuver": {"type": "v_bar_approach", "start_along_track_m": -100, "end_along_track_m": 0}},
                "lab": {"flight_time_budget_s": 5.0, "max_speed_m_s": 5}}


def test_drag_makes_a_maneuver_infeasible_and_the_reported_time_scale_makes_it_feasible():
    ideal = map_satellite(MappingRequest.model_validate({**RUSHED_V_BAR, "vehicle": IDEAL}))
    assert ideal.feasible, [r.message for r in ideal.reasons]
    real = map_satellite(MappingRequest.model_validate(RUSHED_V_BAR))
    assert [r.limit for r in real.reasons] == ["horizontal_acceleration"]
    check = real.quadrotor["horizontal_acceleration"]
    assert check.required > check.available >= ideal.quadrotor["horizontal_acceleration"].required
    assert check.drag > check.required - check.available  # the drag is what tips it over
    lam_min = real.time_scale_range.minimum
    assert lam_min > real.time_scale > ideal.time_scale_range.minimum
    assert f"λ_T ≥ {lam_min:.4g}" in real.reasons[0].message

    # The demand at λ_min, evaluated independently on the same samples with the plant's force: within.
    request = MappingRequest.model_validate({**RUSHED_V_BAR, "lab": {**RUSHED_V_BAR["lab"], "time_scale": lam_min,
                                                                     "flight_time_budget_s": 600}})
    at_min = map_satellite(request, samples=len(satellite_samples(request.satellite)["time_s"]))
    assert at_min.feasible, [r.message for r in at_min.reasons]
    a = np.array(at_min.trajectory.acceleration_m_s2)
    v = np.array(at_min.trajectory.velocity_m_s)
    f = _plant_specific_thrust(OS4, a, v, at_min.trajectory.yaw_rad)
    horizontal = float(np.hypot(f[:, 0], f[:, 1]).max())
    assert horizontal == pytest.approx(at_min.quadrotor["horizontal_acceleration"].required, rel=1e-9)
    assert horizontal <= quadrotor_capability(OS4, request.lab)["horizontal_acceleration"] * (1 + 1e-9)
    assert OS4.mass_kg * np.linalg.norm(f, axis=1).max() == pytest.approx(at_min.quadrotor["thrust"].required, rel=1e-9)
    tilt = math.degrees(float(np.arccos(f[:, 2] / np.linalg.norm(f, axis=1)).max()))
    assert tilt == pytest.approx(at_min.quadrotor["tilt"].required, rel=1e-9)
    # ... and it is the smallest: 1e-5 faster, the drag takes it over again.
    faster = map_satellite(MappingRequest.model_validate(
        {**RUSHED_V_BAR, "lab": {**RUSHED_V_BAR["lab"], "time_scale": lam_min * (1 - 1e-5), "flight_time_budget_s": 600}}))
    assert [r.limit for r in faster.reasons] == ["horizontal_acceleration"]


# --- the time-scale solver on the combined demand --------------------------------------------------

EXAMPLES = ("circumnavigation_3u", "cross_track_oscillation_3u", "v_bar_approach_6u", "r_bar_approach_smallsat")


@functools.lru_cache(maxsize=None)
def _demands(name: str, vehicle: str) -> tuple[_Demands, float]:
    request = MappingRequest.model_validate(_example(name))
    sat, lab = request.satellite, request.lab
    fine = satellite_samples(sat)
    sm = similarity_map(sat, lab, fine, request.satellite_controller)
    veh = PRESETS[vehicle]
    return _Demands(fine, sm.length_scale, sm.lab_from_lvlh, sat.maneuver_duration_s, veh.mass_kg, veh,
                    sm.held_yaw_rad), sm.time_scale


log_factors = st.floats(math.log(1 / 8), math.log(8))


@settings(max_examples=40, deadline=None)
@given(name=st.sampled_from(EXAMPLES), vehicle=st.sampled_from(["os4", "crazyflie"]), limit=st.sampled_from(_DRAG_LIMITS),
       x1=log_factors, x2=log_factors)
def test_combined_demand_grows_as_time_is_compressed(name, vehicle, limit, x1, x2):
    """Between an eighth and eight times the budget's λ_T (below a twentieth the peak tilt stops growing, DESIGN §12).

    To 1e-9: each λ_T's fixed point starts from the nearest one solved before, and the tilt's
    angular acceleration (second differences of the thrust axis) carries that 1e-13 to 1e-10.
    """
    assume(abs(x1 - x2) > 1e-3)
    demands, budget = _demands(name, vehicle)
    slow, fast = budget * math.exp(max(x1, x2)), budget * math.exp(min(x1, x2))
    assert demands.value(limit, fast) >= demands.value(limit, slow) * (1 - 1e-9)


@settings(max_examples=40, deadline=None)
@given(name=st.sampled_from(EXAMPLES), vehicle=st.sampled_from(["os4", "crazyflie"]), limit=st.sampled_from(_DRAG_LIMITS),
       x=st.floats(math.log(0.05), math.log(20.0)))
def test_smallest_time_scale_meets_the_capability_and_no_smaller_one_does(name, vehicle, limit, x):
    demands, budget = _demands(name, vehicle)
    need = demands.value(limit, budget)
    if limit in ("tilt", "thrust"):  # offsets of 0° and m g: give room above them
        floor = 0.0 if limit == "tilt" else demands.value("thrust", 1e6)
        available = floor + (need - floor) * math.exp(x)
    else:
        available = need * math.exp(x)
    if available <= 0.0:
        return
    lam = demands.smallest_time_scale(limit, available, budget)
    assert 0.0 < lam < math.inf
    assert demands.value(limit, lam) <= available * (1 + 1e-9)  # 1e-9: see the monotonicity test
    assert demands.value(limit, lam * (1 - 2e-7)) > available
    # The drag is in it: where it is a noticeable share, the drag-free demand does not bind at that λ_T
    # (it is below the capability where the drag costs, above it where the drag helps, as in braking).
    share = demands.drag_share(limit, lam)
    if abs(share) > 1e-3 * available:
        assert abs(demands.value(limit, lam, drag=False) - available) > 1e-4 * available


@pytest.mark.parametrize("name", EXAMPLES + ("circumnavigation_3u_rushed", "v_bar_approach_6u_weak_thrusters"))
def test_time_scale_minimum_is_the_largest_of_every_limits_own(name):
    """The mapping solves only the limits that can raise the minimum; it is still the largest of all of them."""
    request = MappingRequest.model_validate(_example(name))
    result = map_satellite(request)
    fresh, _ = _demands(name, "os4") if name in EXAMPLES else (None, None)
    if fresh is None:
        sat = request.satellite
        fine = satellite_samples(sat)
        sm = similarity_map(sat, request.lab, fine, request.satellite_controller)
        fresh = _Demands(fine, sm.length_scale, sm.lab_from_lvlh, sat.maneuver_duration_s, OS4.mass_kg, OS4, sm.held_yaw_rad)
    capability = quadrotor_capability(OS4, request.lab)
    every = max(fresh.smallest_time_scale(limit, capability[limit], result.time_scale) for limit in capability)
    assert result.time_scale_range.minimum == pytest.approx(every, rel=2e-7)


@pytest.mark.parametrize("climb_m_s", [1.5, -1.5])
def test_a_demand_below_free_fall_has_finite_figures(climb_m_s):
    """a_z = −2g: the thrust would point down (the shortest tilt is singular there); the drag stays the closed form."""
    fine = _constant_velocity((0.0, 0.0, climb_m_s))
    fine["acceleration_m_s2"][:, 2] = -2.0 * G
    demands = _Demands(fine, 1.0, np.eye(3), 10.0, OS4.mass_kg, OS4)
    with np.errstate(all="raise"):
        f, drag = demands.specific_thrust(1.0)
    m, w = OS4.mass_kg, climb_m_s
    omega = np.sqrt(m * np.linalg.norm(f, axis=1) / (4.0 * OS4.thrust_coefficient))
    expected = ((4.0 * OS4.inflow_coefficient_kg_rad * omega + OS4.body_drag_n_s_m[2]) * w
                + OS4.parasitic_drag_n_s2_m2[2] * w * abs(w)) / m
    np.testing.assert_allclose(drag[:, 2], expected, rtol=1e-12)
    np.testing.assert_allclose(drag[:, :2], 0.0, atol=1e-15)
    assert demands.value("descent_acceleration", 1.0) == pytest.approx(2.0 * G - expected[0], rel=1e-12)
    assert demands.value("tilt", 1.0) == pytest.approx(180.0)


def test_a_compressed_circumnavigation_maps_without_overflow():
    """λ_L = 1e-3 leaves the speed's minimum λ_T so small that the maneuver falls faster than g there."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        result = map_satellite(MappingRequest.model_validate({"lab": {"length_scale": 1e-3},
                                                              "satellite_controller": {"feedback": False}}))
    assert result.feasible
    assert all(math.isfinite(c.required) for c in result.quadrotor.values())


def test_a_limit_no_time_scale_meets_does_not_crash_the_solver():
    """A limit that fits at no λ_T (here the thrust, below hover) has an infinite minimum; the limits
    solved after it must not take the log of λ_T / ∞ (a math domain error that schemathesis turned into
    a 500 on POST /api/mapping)."""
    from sim_core.satellite import mapping
    from sim_core.satellite.request import MappingRequest
    from sim_core.satellite.similarity import satellite_samples, similarity_map

    request = MappingRequest.model_validate({"satellite": {"preset": "cubesat_3u"}, "vehicle": "os4"})
    sat, lab, vehicle = request.satellite, request.lab, request.quadrotor()
    sm = similarity_map(sat, lab, satellite_controller=request.satellite_controller)
    fine = satellite_samples(sat)
    demands = mapping._Demands(fine, sm.length_scale, sm.lab_from_lvlh, sat.maneuver_duration_s, vehicle.mass_kg,
                               vehicle, sm.held_yaw_rad)
    capability = dict(mapping.quadrotor_capability(vehicle, lab))
    capability["thrust"] = 0.5 * vehicle.mass_kg * 9.81  # no λ_T lifts it
    checks = mapping._Checks()
    minimum = mapping._check_quadrotor(checks, demands, capability, sm.time_scale, sat.maneuver_duration_s, lab)
    assert minimum is None  # no λ_T meets every limit
    assert not checks.checks["thrust"].ok
    assert all(math.isfinite(c.required) for c in checks.checks.values())


def test_a_limit_exceeded_past_the_float_range_is_reported_without_a_warning():
    """A capability margin of 5e-324 leaves a subnormal capability: required / available overflows
    numpy's scalar division (a RuntimeWarning, which schemathesis turned into a 500 on
    POST /api/mapping under the tests' warning filter). The reasons still say what fails."""
    import warnings

    from sim_core.satellite.mapping import map_satellite
    from sim_core.satellite.request import MappingRequest

    request = MappingRequest.model_validate({"satellite": {"preset": "cubesat_3u"}, "vehicle": "os4",
                                             "lab": {"capability_margin": 5e-324}})
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        result = map_satellite(request, samples=2)
    assert not result.feasible
    assert any(r.limit == "horizontal_acceleration" and "inf % over" in r.message for r in result.reasons)
