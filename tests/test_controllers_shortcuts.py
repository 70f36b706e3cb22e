"""Shortcuts of the shared control math give the results of the full computation, bit for bit."""
from __future__ import annotations

import math

import numpy as np
import pytest

from sim_core.controllers.common import TAN_BOUND_MAX, TAN_BOUND_MIN, limit_tilt


def _limit_tilt_full(f, tilt_max_rad):
    """limit_tilt as it was before the tangent shortcut (always computes tan)."""
    changed = 0
    if f[2] < 1e-9:
        f[2] = 1e-9
        changed = 1
    h = math.sqrt(f[0] * f[0] + f[1] * f[1])
    h_max = f[2] * math.tan(tilt_max_rad)
    if h > h_max:
        scale = h_max / h
        f[0] *= scale
        f[1] *= scale
        changed = 1
    return changed


@pytest.mark.parametrize("tilt_deg", [0.01, 0.0573, 0.06, 5.0, 30.0, 45.0, 60.0, 85.0, 89.9])
def test_limit_tilt_equals_the_full_computation(tilt_deg):
    """Forces in, at and just outside the cone of slope t (where the shortcut decides) and of slope tan t."""
    t = math.radians(tilt_deg)
    rng = np.random.default_rng(int(tilt_deg * 1000))
    fz = np.concatenate([rng.uniform(0.1, 30.0, 400), [1e-12, 0.0, -1.0, 1.0, np.inf, np.nan]])
    for z in fz:
        for slope in (0.0, 0.5 * t, t, math.nextafter(t, 0.0), math.nextafter(t, 1.0), 0.5 * (t + math.tan(t)),
                      math.tan(t), math.nextafter(math.tan(t), 2.0), 2.0 * math.tan(t), np.inf, np.nan):
            angle = rng.uniform(0.0, 2.0 * math.pi)
            h = max(z, 1e-9) * slope if math.isfinite(z) else slope
            f = np.array([h * math.cos(angle), h * math.sin(angle), z])
            g = f.copy()
            assert limit_tilt(f, t) == _limit_tilt_full(g, t)
            np.testing.assert_array_equal(f, g)


def test_the_shortcut_applies_on_its_range_only():
    """Outside [TAN_BOUND_MIN, TAN_BOUND_MAX] (and for a NaN limit) limit_tilt takes the full path."""
    for t in (0.0, 0.5 * TAN_BOUND_MIN, math.nextafter(TAN_BOUND_MAX, 2.0), 1.56, -0.3, np.nan):
        for slope in (0.0, 0.5, 1e-4, 20.0):
            f = np.array([slope * 2.0, 0.0, 2.0])
            g = f.copy()
            assert limit_tilt(f, t) == _limit_tilt_full(g, t)
            np.testing.assert_array_equal(f, g)


@pytest.mark.parametrize("controller", ["pd", "lqr", "integral_lqr", "fuzzy"])
def test_kept_heading_trig_follows_a_changing_yaw(controller):
    """One scratch carried across calls (as the kernels carry it) gives what a fresh scratch gives at every
    call, while the reference heading stays, changes, flips the sign of zero or is NaN: a stale kept
    cos/sin of the heading would show in U."""
    from sim_core.controllers.kernel import SCRATCH_SIZE, clear_scratch, control_law_into
    from sim_core.layout import R_YAW
    from sim_core.scenario import Scenario
    from sim_core.simulate import build_controller, pack_batch

    scenario = Scenario(controller={"type": controller}, initial_state={"position_m": (0.4, -0.2, 0.1)})
    packed = pack_batch([scenario], [build_controller(scenario)])
    x = packed.state[0].copy()
    x[6:10] = (0.98, 0.05, -0.1, 0.15)
    x[6:10] /= np.linalg.norm(x[6:10])
    ref = packed.sample_reference(np.array([0.0]))[0, 0].copy()
    params = packed.parameters[packed.parameter_index[0]]
    carried = np.empty(SCRATCH_SIZE)
    clear_scratch(carried)
    memory = packed.memory[0].copy()
    fresh_memory = memory.copy()
    for yaw in (0.4, 0.4, 0.0, -0.0, -0.0, 0.0, 1.3, -2.0, -2.0, np.nan, 0.4, 0.4):
        ref[R_YAW] = yaw
        u = np.zeros(4)
        c = control_law_into(packed.kinds[0], 0.0, x, ref, packed.nominal[0], params, memory, 0.01, u, carried)
        fresh = np.full(SCRATCH_SIZE, -7.0)
        clear_scratch(fresh)
        u_fresh = np.zeros(4)
        c_fresh = control_law_into(packed.kinds[0], 0.0, x, ref, packed.nominal[0], params, fresh_memory, 0.01,
                                   u_fresh, fresh)
        assert c == c_fresh
        np.testing.assert_array_equal(u, u_fresh, err_msg=f"yaw {yaw}")
        np.testing.assert_array_equal(memory, fresh_memory)
        if controller == "pd" and np.isfinite(yaw) and yaw != 0.0:
            assert np.any(u[1:] != 0.0)


def test_yaw_trig_is_the_library_trig():
    from sim_core.controllers.common import YAW_TRIG_SIZE, yaw_trig
    cache = np.full(YAW_TRIG_SIZE, np.nan)
    for yaw in (0.3, 0.3, -0.0, 0.0, 0.0, -0.0, 2.5, np.nan, 2.5):
        got = yaw_trig(yaw, cache)
        want = (math.cos(yaw), math.sin(yaw), math.cos(0.5 * yaw), math.sin(0.5 * yaw))
        for g, w in zip(got, want):
            assert (math.isnan(g) and math.isnan(w)) or (g == w and math.copysign(1.0, g) == math.copysign(1.0, w))
