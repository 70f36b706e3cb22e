"""Fixed-step RK4 over a batch, with the controller at its own rate (zero-order hold).

The whole loop is compiled (numba) and parallel over batch members; each member runs its own
time loop, so a member that diverges stops without holding the others back, and a member's
result never depends on the batch it ran in (its random streams are seeded per member).
"""
from __future__ import annotations

import math
from collections import namedtuple

import numba
import numpy as np

from sim_core.compiled import allocation_free
from sim_core.controllers.kernel import SCRATCH_SIZE, clear_scratch, control_law_into
from sim_core.dynamics import FULL_STATE_SIZE, derivative
from sim_core.layout import (D_FORCE, D_GUST_STD, D_GUST_TIME, D_NOISE_ATTITUDE, D_NOISE_POSITION,  # noqa: F401
                             D_NOISE_RATE, D_NOISE_VELOCITY, D_TORQUE, D_WIND, DISTURBANCE_SIZE, DISTURBANCES,
                             R_POSITION, R_QUATERNION, X_BODY_RATE, X_POSITION, X_QUATERNION, X_ROTOR_SPEED,
                             X_VELOCITY, Layout)
from sim_core.mixer import speeds_from_inputs
from sim_core.satellite.in_the_loop import E_MODE, satellite_command
from sim_core.rigid_body import body_z_axis, shaft_power
from sim_core.vehicle import V_ARM, V_DRAG_COEFF, V_INFLOW, V_MOTOR_TAU, V_SPEED_MAX, V_SPEED_MIN, V_THRUST_COEFF

# Disturbance vector layout (per member): sim_core.layout.DISTURBANCES, D_* offsets.

# Accumulator layout (per member).
ACCUMULATORS = Layout(
    ("energy", 1),               # ∫ shaft power dt (J): Σ max(0, d Ω_i³ + T_i v_i), sim_core.rigid_body.shaft_power
    ("saturated_steps", 1),      # physics steps with a clipped command (controller or mixer)
    ("max_rotor_speed", 1),      # rad/s
    ("sse", 3),                  # Σ e_i² over physics steps, e = p - p_ref (m²)
    ("max_error", 3),            # max |e_i| (m)
    ("steps", 1),                # physics steps completed
    ("max_attitude_error", 1),   # max angle between q and q_ref (rad)
    ("sse_attitude", 1),         # Σ angle² (rad²)
    ("sat_delta_v", 1),          # in-the-loop emulation: ∫ |F_delivered| / M dt of the satellite (m/s, orbit)
    ("sat_saturated_steps", 1),  # control steps with the satellite's thrust saturated
    ("sat_control_steps", 1),    # control steps flown in the loop
)
A_ENERGY = ACCUMULATORS.offset("energy")
A_SATURATED_STEPS = ACCUMULATORS.offset("saturated_steps")
A_MAX_ROTOR_SPEED = ACCUMULATORS.offset("max_rotor_speed")
A_SSE = ACCUMULATORS.offset("sse")
A_MAX_ERROR = ACCUMULATORS.offset("max_error")
A_STEPS = ACCUMULATORS.offset("steps")
A_MAX_ATTITUDE_ERROR = ACCUMULATORS.offset("max_attitude_error")
A_SSE_ATTITUDE = ACCUMULATORS.offset("sse_attitude")
A_SAT_DELTA_V = ACCUMULATORS.offset("sat_delta_v")
A_SAT_SATURATED_STEPS = ACCUMULATORS.offset("sat_saturated_steps")
A_SAT_CONTROL_STEPS = ACCUMULATORS.offset("sat_control_steps")
ACCUMULATOR_SIZE = ACCUMULATORS.size

# What the compiled loops (run_batch here, integrate_vectorised.run_batch_vectorised) take: two
# records instead of ~20 positional arrays. numba passes namedtuples of arrays and scalars as njit
# arguments (and caches them); each loop unpacks the fields at its top.
BatchArrays = namedtuple("BatchArrays", [
    "state",             # (N, 17) states [p, v, q, ω, Ω], advanced in place
    "plant",             # (N, V) plant vehicle vectors
    "nominal",           # (N, V) vehicle vectors of the controllers' design
    "dist",              # (N, DISTURBANCE_SIZE) disturbances
    "seeds",             # (N,) int64 random seeds
    "kinds",             # (N,) int64 controller kinds
    "params",            # (C, P) the distinct controller parameter vectors
    "param_index",       # (N,) int64: member i's row of params
    "memory",            # (N, M) controller internal states, updated in place
    "gust_state",        # (N, 3) gust velocities (m/s), updated in place
    "emulation",         # (N, EMULATION_SIZE) satellite-in-the-loop vectors
    "emulation_memory",  # (N, EMULATION_MEMORY_SIZE), updated in place
    "acc",               # (N, ACCUMULATOR_SIZE) accumulators, updated in place
    "status",            # (N, 2) divergence code and time (s), updated in place
])

# ChunkArrays: one call's piece of a run (its time window, reference samples and record buffers).
ChunkArrays = namedtuple("ChunkArrays", [
    "ref",                 # (N or 1, S + 1, 15) reference at every physics step of this call
    "rec",                 # (N, S // record_every + 1, 21) recorded rows [x(17), U(4)] of this call
    "sat_rec",             # (N, S // record_every + 1, 3) commanded satellite thrust (N) at those rows
    "dt",                  # physics step (s)
    "substeps",            # physics steps per control step
    "first_control_step",  # index of this call's first control step in the whole run
    "n_control",           # control steps of this call
    "record_every",        # physics steps between recorded rows
    "limits",              # (2,) fly-away distance (m), body-rate limit (rad/s)
])

# Divergence codes.
DIVERGED_NONE = 0
DIVERGED_NOT_FINITE = 1
DIVERGED_FLY_AWAY = 2
DIVERGED_OVER_SPIN = 3
DIVERGENCE_REASONS = {
    DIVERGED_NONE: None,
    DIVERGED_NOT_FINITE: "state became non-finite (NaN or inf)",
    DIVERGED_FLY_AWAY: "fly-away: distance from the reference exceeded the limit",
    DIVERGED_OVER_SPIN: "over-spin: a body rate exceeded the limit",
}


@numba.njit(cache=True, error_model="numpy")
def rk4_step(x, omega_cmd, veh, force, torque, wind, dt, k1, k2, k3, k4, tmp):
    """One classical RK4 step of one vehicle in place, then quaternion renormalisation (compiled).

    The inputs (rotor command, disturbances, wind) are held constant over the step.

    Parameters
    ----------
    x : ndarray, shape (17,)
        State ``[p (m), v (m/s), q, ω (rad/s), Ω (rad/s)]`` (inertial p, v; q body -> inertial),
        advanced in place by ``dt``.
    omega_cmd : ndarray, shape (4,)
        Commanded rotor speeds, rad/s.
    veh : ndarray, shape (VEHICLE.size,)
        Plant vehicle vector.
    force : ndarray, shape (3,)
        External force, inertial frame, N.
    torque : ndarray, shape (3,)
        External torque, body frame, N·m.
    wind : ndarray, shape (3,)
        Wind velocity, inertial frame, m/s.
    dt : float
        Physics step, s.
    k1, k2, k3, k4, tmp : ndarray, shape (17,)
        Scratch buffers for the four stages and the intermediate state (overwritten).
    """
    n = x.shape[0]
    derivative(x, omega_cmd, veh, force, torque, wind, k1)
    for j in range(n):
        tmp[j] = x[j] + 0.5 * dt * k1[j]
    derivative(tmp, omega_cmd, veh, force, torque, wind, k2)
    for j in range(n):
        tmp[j] = x[j] + 0.5 * dt * k2[j]
    derivative(tmp, omega_cmd, veh, force, torque, wind, k3)
    for j in range(n):
        tmp[j] = x[j] + dt * k3[j]
    derivative(tmp, omega_cmd, veh, force, torque, wind, k4)
    for j in range(n):
        x[j] += dt / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
    q = X_QUATERNION
    qn = math.sqrt(x[q] * x[q] + x[q + 1] * x[q + 1] + x[q + 2] * x[q + 2] + x[q + 3] * x[q + 3])
    for j in range(q, q + 4):
        x[j] /= qn


@allocation_free
def measure_with(x, dist, noisy, normals, out):
    """What the controller sees: the state plus sensor noise (when any is set) from the given draws.

    ``normals[0:12]``: position, velocity and rate draws per axis interleaved (``3 j``, ``3 j + 1``,
    ``3 j + 2``), then the three small-rotation draws. Both kernels use this; they differ only in
    where the draws come from. The attitude noise is the small rotation ``q ⊗ (1, δ/2)`` with
    ``δ`` in the body frame, renormalised.

    Parameters
    ----------
    x : ndarray, shape (17,)
        True state.
    dist : ndarray, shape (DISTURBANCE_SIZE,)
        The member's disturbance vector; its ``noise_*`` standard deviations scale the draws
        (position m, velocity m/s, attitude rad, body rate rad/s).
    noisy : bool
        Whether any noise is set; if not, ``out`` is a copy of ``x``.
    normals : ndarray, shape (12,)
        Standard normal draws.
    out : ndarray, shape (17,)
        Written with the measured state (rotor speeds are copied noiseless).
    """
    for j in range(x.shape[0]):
        out[j] = x[j]
    if not noisy:
        return
    for j in range(3):
        out[X_POSITION + j] += dist[D_NOISE_POSITION] * normals[3 * j]
        out[X_VELOCITY + j] += dist[D_NOISE_VELOCITY] * normals[3 * j + 1]
        out[X_BODY_RATE + j] += dist[D_NOISE_RATE] * normals[3 * j + 2]
    # Small rotation noise: q ⊗ (1, δ/2), renormalised.
    dx = 0.5 * dist[D_NOISE_ATTITUDE] * normals[9]
    dy = 0.5 * dist[D_NOISE_ATTITUDE] * normals[10]
    dz = 0.5 * dist[D_NOISE_ATTITUDE] * normals[11]
    q = X_QUATERNION
    q0, q1, q2, q3 = x[q], x[q + 1], x[q + 2], x[q + 3]
    out[q] = q0 - q1 * dx - q2 * dy - q3 * dz
    out[q + 1] = q1 + q0 * dx + q2 * dz - q3 * dy
    out[q + 2] = q2 + q0 * dy - q1 * dz + q3 * dx
    out[q + 3] = q3 + q0 * dz + q1 * dy - q2 * dx
    qn = math.sqrt(out[q] ** 2 + out[q + 1] ** 2 + out[q + 2] ** 2 + out[q + 3] ** 2)
    for j in range(q, q + 4):
        out[j] /= qn


@numba.njit(cache=True, error_model="numpy")
def _measure(x, dist, noisy, normals, out):
    """:func:`measure_with` drawing its normals from numba's generator (the reference kernel's stream)."""
    if noisy:
        for j in range(12):
            normals[j] = np.random.standard_normal()
    measure_with(x, dist, noisy, normals, out)


@numba.njit(cache=True, error_model="numpy")
def _record(rec, row, x, u):
    for j in range(FULL_STATE_SIZE):
        rec[row, j] = x[j]
    for j in range(4):
        rec[row, FULL_STATE_SIZE + j] = u[j]


@numba.njit(cache=True, error_model="numpy")
def _record_satellite(sat_rec, row, sat_thrust):
    for j in range(3):
        sat_rec[row, j] = sat_thrust[j]


@numba.njit(cache=True, error_model="numpy")
def _fill_nan(rec, sat_rec, first_row):
    """NaN in one member's rows ``first_row ..`` of ``rec`` and ``sat_rec`` (after a divergence)."""
    for row in range(first_row, rec.shape[0]):
        for j in range(rec.shape[1]):
            rec[row, j] = np.nan
        for j in range(3):
            sat_rec[row, j] = np.nan


@numba.njit(cache=True, error_model="numpy")
def start_member(i, first_control_step, acc, status, rec, sat_rec):
    """Begin member ``i``'s part of a call (compiled).

    A run's first call clears its accumulators and status; a later call of a member that already
    diverged NaNs its record rows 1.. (row 0 is left as it is).

    Parameters
    ----------
    i : int
        Member index.
    first_control_step : int
        Index of this call's first control step in the whole run (0: the run starts here).
    acc : ndarray, shape (N, ACCUMULATOR_SIZE)
        Accumulators, row ``i`` cleared on the first call.
    status : ndarray, shape (N, 2)
        Divergence code and time (s); row ``i`` reset to ``(DIVERGED_NONE, NaN)`` on the first call.
    rec : ndarray, shape (N, R, 21)
        This call's recorded rows ``[x(17), U(4)]``.
    sat_rec : ndarray, shape (N, R, 3)
        This call's commanded satellite thrust rows (N, LVLH).

    Returns
    -------
    bool
        Whether the member flies in this call (False once it has diverged).
    """
    if first_control_step == 0:
        for j in range(acc.shape[1]):
            acc[i, j] = 0.0
        status[i, 0] = DIVERGED_NONE
        status[i, 1] = np.nan
    elif status[i, 0] != DIVERGED_NONE:
        _fill_nan(rec[i], sat_rec[i], 1)
        return False
    return True


@numba.njit(cache=True, error_model="numpy")
def _rotor_power(x, veh, wind, acc):
    """Shaft power (W) of one member's rotors (:func:`sim_core.rigid_body.shaft_power`); raises its
    ``A_MAX_ROTOR_SPEED``."""
    q = X_QUATERNION
    o = X_ROTOR_SPEED
    v = X_VELOCITY
    for j in range(4):
        w = x[o + j]
        if w > acc[A_MAX_ROTOR_SPEED]:
            acc[A_MAX_ROTOR_SPEED] = w
    r02, r12, r22 = body_z_axis(x[q], x[q + 1], x[q + 2], x[q + 3])
    return shaft_power(r02, r12, r22, x[v] - wind[0], x[v + 1] - wind[1], x[v + 2] - wind[2], x[X_BODY_RATE],
                       x[X_BODY_RATE + 1], x[o], x[o + 1], x[o + 2], x[o + 3], veh[V_THRUST_COEFF], veh[V_DRAG_COEFF],
                       veh[V_ARM], veh[V_INFLOW])


@numba.njit(cache=True, error_model="numpy")
def _check_step(x, r, acc, limits):
    """One member's divergence code after a physics step; accumulates its tracking errors against ``r``."""
    for j in range(FULL_STATE_SIZE):
        if not math.isfinite(x[j]):
            return DIVERGED_NOT_FINITE
    e2 = 0.0
    for j in range(3):
        e = x[X_POSITION + j] - r[R_POSITION + j]
        e2 += e * e
        acc[A_SSE + j] += e * e
        if abs(e) > acc[A_MAX_ERROR + j]:
            acc[A_MAX_ERROR + j] = abs(e)
    q = X_QUATERNION
    rq = R_QUATERNION
    dot = abs(x[q] * r[rq] + x[q + 1] * r[rq + 1] + x[q + 2] * r[rq + 2] + x[q + 3] * r[rq + 3])
    angle = 2.0 * math.acos(min(1.0, dot))
    acc[A_SSE_ATTITUDE] += angle * angle
    if angle > acc[A_MAX_ATTITUDE_ERROR]:
        acc[A_MAX_ATTITUDE_ERROR] = angle
    if e2 > limits[0] * limits[0]:
        return DIVERGED_FLY_AWAY
    if abs(x[X_BODY_RATE]) > limits[1] or abs(x[X_BODY_RATE + 1]) > limits[1] or abs(x[X_BODY_RATE + 2]) > limits[1]:
        return DIVERGED_OVER_SPIN
    return DIVERGED_NONE


@numba.njit(cache=True, error_model="numpy")
def _control_step_seed(seed, control_step):
    """A seed per (member seed, control step), so chunked and one-shot runs draw alike.

    Lehmer-style mixing modulo the prime 2³¹ − 1 keeps every product inside int64.
    """
    m = 2147483647
    a = seed % m
    b = control_step % m
    h = (a * 48271 + b * 69621 + 12345) % m
    h = (h * 48271 + a) % m
    h = (h * 69621 + b) % m
    return h


@numba.njit(cache=True, parallel=True, nogil=True, error_model="numpy")  # releases the GIL: the API answers while a run computes
def run_batch(batch, chunk):
    """Advance every batch member by ``chunk.n_control`` control steps (``n_control * substeps`` physics steps).

    A run can be computed in one call or in consecutive chunks with identical results: the
    ``state``, ``memory``, ``gust_state``, ``emulation_memory``, ``acc`` and ``status`` of ``batch``
    carry everything from one call to the next, and the random streams are reseeded from
    (seed, control step) at every control step.

    Parameters
    ----------
    batch : BatchArrays
        The per-member arrays (see :data:`BatchArrays`): ``state`` (N, 17) ``[p, v, q, ω, Ω]``;
        ``plant``, ``nominal`` (N, VEHICLE.size = 34) vehicle vectors of the plant and of the controller's design;
        ``dist`` (N, DISTURBANCE_SIZE); ``seeds`` (N,) int64; ``kinds`` (N,) int64 controller kinds;
        ``params`` (C, P) distinct parameter vectors and ``param_index`` (N,) each member's row;
        ``memory`` (N, M); ``gust_state`` (N, 3) gust velocities (m/s);
        ``emulation`` (N, EMULATION_SIZE) satellite-in-the-loop vectors
        (:mod:`sim_core.satellite.in_the_loop`; ``E_MODE`` 0: the controller tracks ``ref`` itself);
        ``emulation_memory`` (N, EMULATION_MEMORY_SIZE); ``acc`` (N, ACCUMULATOR_SIZE)
        accumulators; ``status`` (N, 2) divergence code and time (s). Carried ones are updated in place.
    chunk : ChunkArrays
        This call (see :data:`ChunkArrays`): ``ref`` (N or 1, S + 1, 15) reference at every physics
        step of this call, S = n_control * substeps; ``rec`` (N, S // record_every + 1, 21) rows
        ``[x(17), U(4)]`` of this call, row 0 at its start, NaN after a divergence (row 0 is left as
        it is for members that diverged earlier); ``sat_rec`` (N, S // record_every + 1, 3)
        commanded satellite thrust in LVLH (N) at the rows of ``rec``; ``dt`` physics step (s);
        ``substeps`` physics steps per control step; ``first_control_step`` index of this call's
        first control step in the whole run (0: start, which resets ``acc`` and ``status``);
        ``n_control``; ``record_every`` physics steps between recorded rows (must divide
        ``substeps * first_control_step``); ``limits`` (2,) fly-away distance (m), body-rate limit (rad/s).
    """
    (state, plant, nominal, dist, seeds, kinds, params, param_index, memory, gust_state, emulation, emulation_memory, acc,
     status) = (
        batch)
    ref, rec, sat_rec, dt, substeps, first_control_step, n_control, record_every, limits = chunk
    n_members = state.shape[0]
    # Index arrays keep the member index int64 (prange's index may be unsigned).
    ref_rows = np.zeros(n_members, dtype=np.int64) if ref.shape[0] == 1 else np.arange(n_members)
    step0 = first_control_step * substeps
    for i in numba.prange(n_members):
        if not start_member(i, first_control_step, acc, status, rec, sat_rec):
            continue
        x = state[i]
        veh = plant[i]
        nom = nominal[i]
        d = dist[i]
        a_i = acc[i]
        r_i = ref_rows[i]
        noisy = d[D_NOISE_POSITION] > 0 or d[D_NOISE_VELOCITY] > 0 or d[D_NOISE_ATTITUDE] > 0 or d[D_NOISE_RATE] > 0
        gusty = d[D_GUST_STD] > 0 and d[D_GUST_TIME] > 0
        k1 = np.empty(FULL_STATE_SIZE)
        k2 = np.empty(FULL_STATE_SIZE)
        k3 = np.empty(FULL_STATE_SIZE)
        k4 = np.empty(FULL_STATE_SIZE)
        tmp = np.empty(FULL_STATE_SIZE)
        seen = np.empty(FULL_STATE_SIZE)
        normals = np.empty(12)  # one control step's sensor-noise draws
        emulating = emulation[i, E_MODE] > 0.5
        ref_cmd = np.empty(ref.shape[2])
        sat_thrust = np.zeros(3)
        sat_applied = np.zeros(3)
        u = np.zeros(4)
        scratch = np.empty(SCRATCH_SIZE)  # the control law's working space, once per member
        clear_scratch(scratch)
        omega_cmd = np.empty(4)
        wind = np.empty(3)
        gust = gust_state[i]
        force = d[D_FORCE:D_FORCE + 3]
        torque = d[D_TORQUE:D_TORQUE + 3]
        a_gust = math.exp(-dt * substeps / d[D_GUST_TIME]) if gusty else 0.0
        lagged = veh[V_MOTOR_TAU] > 0.0
        step = 0
        diverged = False
        for k in range(n_control):
            t = (step0 + step) * dt
            if noisy or gusty:
                np.random.seed(_control_step_seed(seeds[i], first_control_step + k))
            _measure(x, d, noisy, normals, seen)
            if emulating:
                a_i[A_SAT_SATURATED_STEPS] += satellite_command(seen, ref[r_i, step], emulation[i], emulation_memory[i],
                                                                dt * substeps, ref_cmd, sat_thrust, sat_applied)
                a_i[A_SAT_CONTROL_STEPS] += 1.0
                a_i[A_SAT_DELTA_V] += math.sqrt(sat_applied[0] ** 2 + sat_applied[1] ** 2 + sat_applied[2] ** 2)
                clipped = control_law_into(kinds[i], t, seen, ref_cmd, nom, params[param_index[i]], memory[i],
                                           dt * substeps, u, scratch)
            else:
                clipped = control_law_into(kinds[i], t, seen, ref[r_i, step], nom, params[param_index[i]], memory[i],
                                           dt * substeps, u, scratch)
            clipped |= speeds_from_inputs(u, nom[V_THRUST_COEFF], nom[V_DRAG_COEFF], nom[V_ARM], veh[V_SPEED_MIN],
                                          veh[V_SPEED_MAX], omega_cmd)
            if gusty:
                s = d[D_GUST_STD] * math.sqrt(1.0 - a_gust * a_gust)
                for j in range(3):
                    gust[j] = a_gust * gust[j] + s * np.random.standard_normal()
            for j in range(3):
                wind[j] = d[D_WIND + j] + gust[j]
            if not lagged:
                for j in range(4):
                    x[X_ROTOR_SPEED + j] = omega_cmd[j]
            if step == 0 and first_control_step == 0:
                _record(rec[i], 0, x, u)
                _record_satellite(sat_rec[i], 0, sat_thrust)
            elif step % record_every == 0:
                # A row's U is the command in effect from its time on (zero-order-hold sample).
                for j in range(4):
                    rec[i, step // record_every, FULL_STATE_SIZE + j] = u[j]
                _record_satellite(sat_rec[i], step // record_every, sat_thrust)
            for _ in range(substeps):
                power = _rotor_power(x, veh, wind, a_i)
                rk4_step(x, omega_cmd, veh, force, torque, wind, dt, k1, k2, k3, k4, tmp)
                step += 1
                a_i[A_ENERGY] += power * dt
                a_i[A_SATURATED_STEPS] += clipped
                code = _check_step(x, ref[r_i, step], a_i, limits)
                a_i[A_STEPS] += 1.0
                if step % record_every == 0:
                    _record(rec[i], step // record_every, x, u)
                    _record_satellite(sat_rec[i], step // record_every, sat_thrust)
                if code != DIVERGED_NONE:
                    status[i, 0] = code
                    status[i, 1] = (step0 + step) * dt
                    diverged = True
                    break
            if diverged:
                _fill_nan(rec[i], sat_rec[i], step // record_every + 1)
                break
