"""Reference trajectories: derivatives are consistent, shapes are the documented ones, the schema parses them."""
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim_core import quaternion
from sim_core.scenario import load_scenario
from sim_core.trajectories import REFERENCE_TYPES
from sim_core.trajectories.attitude_step import AttitudeStepReference
from sim_core.trajectories.base import REF_ACCELERATION, REF_POSITION, REF_QUATERNION, REF_VELOCITY, REF_YAW, REF_YAW_RATE
from sim_core.trajectories.circle import CircleReference
from sim_core.trajectories.figure_eight import FigureEightReference
from sim_core.trajectories.helix import HelixReference
from sim_core.trajectories.step import StepReference
from sim_core.trajectories.waypoints import WaypointsReference

coordinate = st.floats(-5, 5)
point = st.tuples(coordinate, coordinate, coordinate)


def assert_derivatives_consistent(reference, t_end, exclude=()):
    """v and a equal central differences of p and v (away from the times in ``exclude``)."""
    h = 1e-5
    t = np.linspace(0.0, t_end, 401)
    keep = np.all([np.abs(t - e) > 1e-3 for e in exclude], axis=0) if exclude else np.ones_like(t, bool)
    t = t[keep]
    ahead, behind = reference.sample(t + h), reference.sample(t - h)
    now = reference.sample(t)
    scale_v = max(1.0, np.abs(now[:, REF_VELOCITY]).max())
    scale_a = max(1.0, np.abs(now[:, REF_ACCELERATION]).max())
    dp = (ahead[:, REF_POSITION] - behind[:, REF_POSITION]) / (2 * h)
    dv = (ahead[:, REF_VELOCITY] - behind[:, REF_VELOCITY]) / (2 * h)
    dyaw = (ahead[:, REF_YAW] - behind[:, REF_YAW]) / (2 * h)
    np.testing.assert_allclose(now[:, REF_VELOCITY], dp, atol=1e-5 * scale_v)
    np.testing.assert_allclose(now[:, REF_ACCELERATION], dv, atol=1e-4 * scale_a)
    np.testing.assert_allclose(now[:, REF_YAW_RATE], dyaw, atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(now[:, REF_QUATERNION], axis=1), 1.0, atol=1e-12)


@settings(max_examples=15, deadline=None)
@given(center=point, radius=st.floats(0.1, 5), period=st.floats(2, 30), yaw=st.floats(-3, 3))
def test_circle_derivatives_and_shape(center, radius, period, yaw):
    ref = CircleReference(center_m=center, radius_m=radius, period_s=period, yaw_rad=yaw)
    assert_derivatives_consistent(ref, 2 * period)
    s = ref.sample(np.linspace(0, period, 200))
    np.testing.assert_allclose(np.linalg.norm(s[:, 0:2] - np.array(center[:2]), axis=1), radius, rtol=1e-12)
    np.testing.assert_allclose(s[:, 2], center[2])
    np.testing.assert_allclose(s[:, REF_YAW], yaw)
    np.testing.assert_allclose(s[:, REF_QUATERNION], np.broadcast_to(quaternion.from_yaw(yaw), (200, 4)), atol=1e-15)


@settings(max_examples=15, deadline=None)
@given(center=point, radius=st.floats(0.1, 5), period=st.floats(2, 30), climb=st.floats(-1, 1))
def test_helix_derivatives_and_climb(center, radius, period, climb):
    ref = HelixReference(center_m=center, radius_m=radius, period_s=period, climb_rate_m_s=climb)
    assert_derivatives_consistent(ref, 2 * period)
    s = ref.sample(np.array([0.0, period]))
    np.testing.assert_allclose(s[1, :3] - s[0, :3], [0, 0, climb * period], atol=1e-9 * max(1, radius))


@settings(max_examples=15, deadline=None)
@given(center=point, size=st.floats(0.1, 10), period=st.floats(2, 30))
def test_figure_eight_derivatives_and_size(center, size, period):
    ref = FigureEightReference(center_m=center, size_m=size, period_s=period)
    assert_derivatives_consistent(ref, period)
    s = ref.sample(np.linspace(0, period, 4001))
    assert np.ptp(s[:, 0]) == pytest.approx(size, rel=1e-5)
    assert np.ptp(s[:, 1]) == pytest.approx(size / 2, rel=1e-5)
    np.testing.assert_allclose(s[0, :3], center, atol=1e-12)   # crosses itself at the centre
    np.testing.assert_allclose(s[-1, :3], center, atol=1e-9 * max(1.0, size))


@settings(max_examples=20, deadline=None)
@given(points=st.lists(point, min_size=2, max_size=5), speed=st.floats(0.2, 3), start=st.floats(0, 2))
def test_waypoints_are_minimum_jerk_segments(points, speed, start):
    ref = WaypointsReference(points_m=points, speed_m_s=speed, start_s=start)
    starts, delta, times = ref.segments()
    # The jerk jumps at the waypoints (a central difference of a is off by h × jerk there); the
    # values at the waypoints themselves are checked below.
    assert_derivatives_consistent(ref, ref.end_s + 1.0, exclude=tuple(times))
    s = ref.sample(times)
    # At every waypoint the reference is at rest on the point.
    np.testing.assert_allclose(s[:, REF_POSITION], np.vstack([starts, starts[-1:] + delta[-1:]]) if len(delta) else
                               np.array(points[:1]), atol=1e-9)
    np.testing.assert_allclose(s[:, REF_VELOCITY], 0.0, atol=1e-9)
    np.testing.assert_allclose(s[:, REF_ACCELERATION], 0.0, atol=1e-9)
    for k in range(len(delta)):
        # Mean speed over a segment is speed_m_s; the peak is 15/8 of it at the midpoint.
        duration = times[k + 1] - times[k]
        assert np.linalg.norm(delta[k]) / duration == pytest.approx(speed)
        mid = ref.sample(np.array([0.5 * (times[k] + times[k + 1])]))[0]
        assert np.linalg.norm(mid[REF_VELOCITY]) == pytest.approx(15 / 8 * speed, rel=1e-9)
    after = ref.sample(np.array([ref.end_s + 5.0]))[0]
    np.testing.assert_allclose(after[REF_POSITION], points[-1], atol=1e-12)


def test_waypoints_skip_repeated_points_and_hold_a_single_one():
    ref = WaypointsReference(points_m=[(0, 0, 0), (0, 0, 0), (1, 0, 0)], speed_m_s=1.0)
    assert len(ref.segments()[1]) == 1 and ref.end_s == pytest.approx(1.0)
    single = WaypointsReference(points_m=[(1, 2, 3)])
    np.testing.assert_allclose(single.sample(np.array([0.0, 10.0]))[:, :3], [[1, 2, 3], [1, 2, 3]])


@settings(max_examples=15, deadline=None)
@given(a=point, b=point, at=st.floats(0.1, 5), yaw=st.floats(-3, 3))
def test_step_jumps_once_and_is_still_elsewhere(a, b, at, yaw):
    ref = StepReference(from_m=a, to_m=b, at_s=at, yaw_rad=yaw)
    assert_derivatives_consistent(ref, 2 * at + 1, exclude=(at,))
    s = ref.sample(np.array([at - 1e-9, at, 10.0]))
    np.testing.assert_allclose(s[0, :3], a)
    np.testing.assert_allclose(s[1:, :3], [b, b])
    np.testing.assert_allclose(ref.commanded_step_m(), np.subtract(b, a))


def test_attitude_step_steps_the_quaternion_and_its_heading():
    q = quaternion.from_euler_zyx(0.6, 0.1, -0.2)
    ref = AttitudeStepReference(position_m=(0, 0, 1), at_s=2.0, quaternion=tuple(-2.0 * q))  # any scale or sign
    s = ref.sample(np.array([1.0, 2.0, 5.0]))
    np.testing.assert_allclose(s[0, REF_QUATERNION], [1, 0, 0, 0])
    np.testing.assert_allclose(s[1:, REF_QUATERNION], [q, q], atol=1e-12)
    np.testing.assert_allclose(s[:, REF_YAW], [0.0, 0.6, 0.6], atol=1e-12)
    np.testing.assert_allclose(s[:, :3], [[0, 0, 1]] * 3)
    assert_derivatives_consistent(ref, 5.0, exclude=(2.0,))


def test_field_names_are_the_documented_ones_and_the_schema_parses_every_type():
    required = {
        "hover": {"position_m", "yaw_rad"},
        "step": {"from_m", "to_m", "at_s", "yaw_rad"},
        "attitude_step": {"position_m", "at_s", "quaternion"},
        "circle": {"center_m", "radius_m", "period_s"},
        "helix": {"center_m", "radius_m", "period_s", "climb_rate_m_s"},
        "figure_eight": {"center_m", "size_m", "period_s"},
        "waypoints": {"points_m", "speed_m_s"},
    }
    by_type = {model.model_fields["type"].default: model for model in REFERENCE_TYPES}
    assert required.keys() <= by_type.keys()
    for name, fields in required.items():
        assert fields <= set(by_type[name].model_fields), name
        scenario = load_scenario({"reference": {"type": name}, "duration_s": 1.0})
        assert type(scenario.reference) is by_type[name]
        samples = scenario.reference.sample(scenario.time_grid())
        assert samples.shape == (scenario.steps + 1, 15) and np.all(np.isfinite(samples))


def test_periodic_references_expose_their_period():
    for ref in (CircleReference(period_s=7.0), HelixReference(period_s=7.0), FigureEightReference(period_s=7.0)):
        assert ref.period_s == 7.0
        s = ref.sample(np.array([0.0, 7.0]))
        np.testing.assert_allclose(s[1, :2], s[0, :2], atol=1e-12)
    assert not hasattr(StepReference(), "period_s")
    assert math.isclose(WaypointsReference().end_s, (1 + 1 + 1) / 0.5)
