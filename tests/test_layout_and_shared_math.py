"""Named layouts pack and unpack by name; the shared compiled math equals its defining formulas."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim_core import quaternion
from sim_core.controllers.common import OUTER, attitude_from_force, outer_loop_block, position_loop
from sim_core.layout import REFERENCE, STATE, Layout
from sim_core.mixer import inputs_from_speeds, rotor_speeds_to_inputs
from sim_core.rigid_body import body_z_axis, rate_cross_momentum, rotation_matrix
from sim_core.vehicle import PRESETS, V_INERTIA, VEHICLE, VEHICLE_VECTOR_SIZE

OS4 = PRESETS["os4"]
unit = st.floats(-1.0, 1.0, allow_nan=False)


def test_layout_offsets_pack_and_unpack():
    lay = Layout(("a", 3), ("flag", 1), ("b", 2))
    assert (lay.offset("a"), lay.offset("flag"), lay.offset("b"), lay.size) == (0, 3, 4, 6)
    v = lay.pack(a=(1, 2, 3), flag=True, b=np.array([5.0, 6.0]))
    np.testing.assert_array_equal(v, [1, 2, 3, 1, 5, 6])
    back = lay.unpack(v)
    assert back["flag"] == 1.0 and back["b"].tolist() == [5.0, 6.0]
    with pytest.raises(ValueError):
        lay.pack(a=(1, 2))
    with pytest.raises(KeyError):
        lay.pack(c=1)
    with pytest.raises(ValueError):
        Layout(("a", 1), ("a", 2))


def test_state_reference_and_vehicle_layouts():
    assert STATE.size == 17 and REFERENCE.size == 15 and VEHICLE.size == VEHICLE_VECTOR_SIZE
    v = OS4.to_vector()
    parts = VEHICLE.unpack(v)
    assert parts["mass"] == OS4.mass_kg and parts["arm_length"] == OS4.arm_length_m
    np.testing.assert_array_equal(parts["inertia"], OS4.inertia.ravel())
    np.testing.assert_allclose(parts["inertia_inverse"].reshape(3, 3) @ OS4.inertia, np.eye(3), atol=1e-12)


@settings(max_examples=50, deadline=None)
@given(st.tuples(unit, unit, unit, unit).filter(lambda q: sum(c * c for c in q) > 1e-3))
def test_rotation_matrix_is_the_quaternion_module_s(q):
    q = np.asarray(q) / np.linalg.norm(q)
    r = np.array(rotation_matrix(*q)).reshape(3, 3)
    np.testing.assert_allclose(r, quaternion.to_rotation_matrix(q), atol=1e-14)
    np.testing.assert_allclose(body_z_axis(*q), r[:, 2], atol=1e-15)


@settings(max_examples=50, deadline=None)
@given(st.tuples(unit, unit, unit))
def test_rate_cross_momentum_is_omega_cross_j_omega(w):
    vehicle = OS4.to_vector()
    vehicle[V_INERTIA:V_INERTIA + 9] = np.array([[3.0, 0.2, 0.1], [0.2, 2.0, 0.3], [0.1, 0.3, 4.0]]).ravel()
    j = vehicle[V_INERTIA:V_INERTIA + 9].reshape(3, 3)
    np.testing.assert_allclose(rate_cross_momentum(*w, vehicle), np.cross(w, j @ np.asarray(w)), atol=1e-12)


def test_forward_mixer_is_the_mixing_matrix():
    omega = np.array([300.0, 310.0, 290.0, 305.0])
    out = np.zeros(4)
    inputs_from_speeds(omega, OS4.thrust_coefficient, OS4.drag_coefficient, OS4.arm_length_m, out)
    np.testing.assert_allclose(out, rotor_speeds_to_inputs(omega, OS4), rtol=1e-14)


def test_position_loop_closed_form():
    """Diagonal gains, no tilt limit acting: f = m (kp e_p + kd e_v + a_ref + g e3), U1 = f · b3."""
    kp, kd = np.array([2.0, 3.0, 4.0]), np.array([1.0, 1.5, 2.0])
    outer = outer_loop_block(kp, kd, math.radians(60), True, True, reference_tilt_feedforward=False)
    assert outer.size == OUTER.size
    x = np.zeros(17)
    x[0:3] = (0.1, -0.2, 0.05)
    x[3:6] = (0.01, 0.02, -0.03)
    x[6:10] = quaternion.from_euler_zyx(0.3, 0.02, -0.01)
    ref = np.zeros(15)
    ref[0:3] = (0.2, 0.1, 0.0)
    ref[3:6] = (0.1, 0.0, 0.05)
    ref[6:9] = (0.2, -0.1, 0.3)
    ref[9] = 0.4
    ref[11] = 1.0
    q_des = np.empty(4)
    force = np.empty(3)
    thrust, limited = position_loop(x, ref, OS4.mass_kg, outer, 0.0, 0.0, 0.0, q_des, force)
    f = OS4.mass_kg * (kp * (ref[0:3] - x[0:3]) + kd * (ref[3:6] - x[3:6]) + ref[6:9] + [0, 0, 9.81])
    np.testing.assert_allclose(force, f, rtol=1e-12)  # the force is left in the scratch it was given
    assert limited == 0
    assert thrust == pytest.approx(f @ quaternion.to_rotation_matrix(x[6:10])[:, 2], rel=1e-12)
    # q_des points body z along f with the reference heading.
    np.testing.assert_allclose(quaternion.to_rotation_matrix(q_des)[:, 2], f / np.linalg.norm(f), atol=1e-12)
    q_check = np.empty(4)
    attitude_from_force(f, ref[9], q_check)
    np.testing.assert_allclose(q_des, q_check, atol=1e-15)
