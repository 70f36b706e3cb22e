"""Quaternion algebra: properties checked with hypothesis, and agreement with scipy."""
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation

from sim_core import quaternion as quat

finite = st.floats(-1.0, 1.0, allow_nan=False)
raw_quaternions = arrays(np.float64, 4, elements=finite).filter(lambda q: np.linalg.norm(q) > 1e-3)
vectors = arrays(np.float64, 3, elements=st.floats(-10, 10, allow_nan=False))
angles = st.floats(-np.pi, np.pi, allow_nan=False)


def unit(q):
    return quat.normalize(q)


@given(raw_quaternions, raw_quaternions)
def test_product_of_unit_quaternions_is_unit(a, b):
    assert np.linalg.norm(quat.multiply(unit(a), unit(b))) == pytest.approx(1.0, abs=1e-12)


@given(raw_quaternions, raw_quaternions)
def test_rotation_matrix_of_product_is_product_of_matrices(a, b):
    a, b = unit(a), unit(b)
    np.testing.assert_allclose(quat.to_rotation_matrix(quat.multiply(a, b)),
                               quat.to_rotation_matrix(a) @ quat.to_rotation_matrix(b), atol=1e-12)


@given(raw_quaternions)
def test_matrix_round_trip(q):
    q = quat.canonical(unit(q))
    back = quat.from_rotation_matrix(quat.to_rotation_matrix(q))
    # q and -q are the same rotation; canonical form fixes q0 >= 0 (up to q0 == 0 ties).
    assert min(np.abs(back - q).max(), np.abs(back + q).max()) < 1e-9


@given(angles, st.floats(-1.5, 1.5), angles)
def test_euler_round_trip(yaw, pitch, roll):
    q = quat.from_euler_zyx(yaw, pitch, roll)
    y2, p2, r2 = quat.to_euler_zyx(q)
    np.testing.assert_allclose(quat.to_rotation_matrix(quat.from_euler_zyx(y2, p2, r2)),
                               quat.to_rotation_matrix(q), atol=1e-9)
    assert p2 == pytest.approx(pitch, abs=1e-9)


@given(raw_quaternions, vectors)
def test_rotate_equals_matrix_and_sandwich(q, v):
    q = unit(q)
    expected = quat.to_rotation_matrix(q) @ v
    np.testing.assert_allclose(quat.rotate(q, v), expected, atol=1e-9)
    sandwich = quat.multiply(quat.multiply(q, np.concatenate([[0.0], v])), quat.conjugate(q))
    np.testing.assert_allclose(sandwich[1:], expected, atol=1e-9)


@given(raw_quaternions, vectors)
def test_agrees_with_scipy(q, v):
    q = unit(q)
    r = Rotation.from_quat(quat.to_scipy(q))  # scalar-last at the boundary
    np.testing.assert_allclose(r.as_matrix(), quat.to_rotation_matrix(q), atol=1e-12)
    np.testing.assert_allclose(r.apply(v), quat.rotate(q, v), atol=1e-9)
    ypr = r.as_euler("ZYX")
    np.testing.assert_allclose(quat.to_rotation_matrix(quat.from_euler_zyx(*ypr)), r.as_matrix(), atol=1e-9)
    np.testing.assert_allclose(quat.from_scipy(quat.to_scipy(q)), q)


@given(raw_quaternions, raw_quaternions)
def test_error_quaternion_composes_back(q, q_ref):
    q, q_ref = unit(q), unit(q_ref)
    e = quat.error(q, q_ref)
    assert e[0] >= 0.0
    back = quat.multiply(q_ref, e)
    assert min(np.abs(back - q).max(), np.abs(back + q).max()) < 1e-9
    assert quat.angle(e) == pytest.approx(quat.angle(quat.multiply(quat.conjugate(q_ref), q)), abs=1e-9)


def test_vectorised_over_leading_axes(rng):
    q = quat.normalize(rng.normal(size=(5, 7, 4)))
    v = rng.normal(size=(5, 7, 3))
    assert quat.rotate(q, v).shape == (5, 7, 3)
    assert quat.to_rotation_matrix(q).shape == (5, 7, 3, 3)
    np.testing.assert_allclose(quat.rotate(q[2, 3], v[2, 3]), quat.rotate(q, v)[2, 3])


def test_known_rotation():
    q = quat.from_euler_zyx(np.pi / 2, 0.0, 0.0)  # yaw 90°: body x points along inertial y
    np.testing.assert_allclose(quat.rotate(q, [1.0, 0.0, 0.0]), [0.0, 1.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(q, quat.from_yaw(np.pi / 2))


def test_normalize_rejects_zero():
    with pytest.raises(ValueError):
        quat.normalize([0.0, 0.0, 0.0, 0.0])
