"""The batch loop laid out across members (structure of arrays), compiled and parallel over blocks.

:func:`run_batch_vectorised` computes what :func:`sim_core.integrate.run_batch` (the reference
loop, kept as it is) computes, with the same arguments and the same results bit for bit, in
another order: members are taken in blocks of up to :data:`LANES` lanes that advance in lockstep,
one block per thread (docs/DESIGN.md §7.3).

- **Physics across lanes.** RK4 (§7), the accumulators and the divergence checks run as loops over
  the lanes on flat per-block arrays ``a[row * LANES + lane]``. ``LANES`` is a compile-time
  constant, so the compiler can prove that rows do not overlap and turns the loops into vector
  instructions (with a run-time row stride it cannot, and keeps them scalar).
- **Control lane by lane.** Sensor noise, the satellite's GNC (§13), the control law, the mixer
  and gusts run per lane through the very compiled functions the reference loop calls, on
  block-local copies (no reference counts shared between threads); equal neighbouring parameter
  vectors share one copy, so a Monte Carlo block keeps one fuzzy lookup surface in cache.
- **Random draws without re-seeding** (:func:`_mt_words`, :func:`_lane_normals`): the same numbers
  numba's generator gives after the reference's per-control-step seed, at a fraction of the cost.

Every lane performs the reference's floating-point operations in the reference's order (no fused
or reordered arithmetic), so only speed depends on the kernel; the tests compare every output
bit for bit, for every controller, with and without noise, gusts and satellite-in-the-loop.
"""
from __future__ import annotations

import math

import numba
import numpy as np

from sim_core.controllers.kernel import SCRATCH_SIZE, control_law_into
from sim_core.integrate import (A_ENERGY, A_MAX_ATTITUDE_ERROR, A_MAX_ERROR, A_MAX_ROTOR_SPEED, A_SAT_CONTROL_STEPS,
                                A_SAT_DELTA_V, A_SAT_SATURATED_STEPS, A_SATURATED_STEPS, A_SSE, A_SSE_ATTITUDE,
                                A_STEPS, ACCUMULATOR_SIZE, DIVERGED_FLY_AWAY, DIVERGED_NONE, DIVERGED_NOT_FINITE,
                                DIVERGED_OVER_SPIN, BatchArrays, ChunkArrays, _control_step_seed, _fill_nan,
                                measure_with)
from sim_core.layout import (D_FORCE, D_GUST_STD, D_GUST_TIME, D_NOISE_ATTITUDE, D_NOISE_POSITION, D_NOISE_RATE,
                             D_NOISE_VELOCITY, D_TORQUE, D_WIND, R_POSITION, R_QUATERNION, STATE_SIZE, X_BODY_RATE,
                             X_POSITION, X_QUATERNION, X_ROTOR_SPEED, X_VELOCITY)
from sim_core.mixer import inputs_of_speeds, speeds_from_inputs
from sim_core.rigid_body import rotation_matrix
from sim_core.satellite.in_the_loop import E_MODE, satellite_command
from sim_core.vehicle import (GRAVITY_M_S2, V_ARM, V_BODY_DRAG, V_DRAG_COEFF, V_INERTIA, V_INERTIA_INV, V_MASS,
                              V_MOTOR_TAU, V_ROTOR_INERTIA, V_SPEED_MAX, V_SPEED_MIN, V_THRUST_COEFF,
                              VEHICLE_VECTOR_SIZE)

LANES = 64  # members a block advances together at most (its arrays stay in the core's caches)

# Rows of the per-lane inputs of the physics, held over a control step.
IN_COMMAND = 0   # rotor speed commands (4)
IN_WIND = 4      # wind = constant + gust (3)
IN_FORCE = 7     # external force (3)
IN_TORQUE = 10   # external torque (3)
IN_SIZE = 13

# Rows of the reference samples the checks read at each physics step.
RB_POSITION = 0  # p_ref (3)
RB_QUATERNION = 3  # q_ref (4)
RB_SIZE = 7


# Random draws of a control step without re-seeding numba's generator: the reference loop calls
# ``np.random.seed(s)`` (numba's Mersenne Twister, MT19937 seeded by Knuth's recurrence, then one
# full 624-word twist on the first draw) at every control step of a noisy or gusty member, which
# costs more than the physics of ten steps. A control step needs few words, and output word i
# (i < 227) of the first twist depends only on the seeded words i, i + 1 and i + 397, so the block
# computes just those, for all of its lanes at once; the normals follow from the words exactly as
# numba's ``np.random.standard_normal`` makes them (polar method, the second of a pair first).
MT_WORDS = 64            # words computed per lane and control step (16 polar attempts)
MT_SHIFT = 397           # MT19937's M: word i of the first twist reads seeded word i + M
NORMALS_MAX = 15         # 12 sensor-noise draws, then 3 gust draws


@numba.njit(cache=True, error_model="numpy")
def _mt_words(seed, low, words, lanes):
    """The first :data:`MT_WORDS` tempered outputs of MT19937 seeded with ``seed[m]`` for every lane ``m``.

    ``words[i * LANES + m]``; ``low`` is scratch for the seeded words ``0 .. MT_WORDS``. The loops run
    across the lanes (vector code); lanes that draw nothing this step are computed and ignored.
    """
    state = np.empty(LANES, dtype=np.int64)
    for m in range(lanes):
        state[m] = seed[m] & 0xFFFFFFFF
    for pos in range(MT_SHIFT + MT_WORDS):
        if pos <= MT_WORDS:
            for m in range(lanes):
                low[pos * LANES + m] = state[m]
        if pos >= MT_SHIFT:
            i = pos - MT_SHIFT
            for m in range(lanes):
                y = (low[i * LANES + m] & 0x80000000) | (low[(i + 1) * LANES + m] & 0x7FFFFFFF)
                v = state[m] ^ (y >> 1) ^ ((y & 1) * 0x9908B0DF)
                v ^= v >> 11
                v ^= (v << 7) & 0x9D2C5680
                v ^= (v << 15) & 0xEFC60000
                v ^= v >> 18
                words[i * LANES + m] = v
        for m in range(lanes):
            s = state[m]
            state[m] = (1812433253 * (s ^ (s >> 30)) + pos + 1) & 0xFFFFFFFF


@numba.njit(cache=True, error_model="numpy")
def _lane_normals(words, m, count, out):
    """``count`` standard normals of lane ``m`` from its words, as numba's generator draws them after a seed.

    Returns False when the words ran out (then the caller draws them from numba's generator).
    """
    word = 0
    drawn = 0
    while drawn < count:
        while True:
            if word + 4 > MT_WORDS:
                return False
            a = words[word * LANES + m] >> 5
            b = words[(word + 1) * LANES + m] >> 6
            r1 = (b + a * 67108864.0) / 9007199254740992.0
            a = words[(word + 2) * LANES + m] >> 5
            b = words[(word + 3) * LANES + m] >> 6
            r2 = (b + a * 67108864.0) / 9007199254740992.0
            word += 4
            x1 = 2.0 * r1 - 1.0
            x2 = 2.0 * r2 - 1.0
            radius2 = x1 * x1 + x2 * x2
            if radius2 < 1.0 and radius2 != 0.0:
                break
        f = math.sqrt(-2.0 * math.log(radius2) / radius2)
        out[drawn] = 0.0 + 1.0 * (f * x2)
        drawn += 1
        if drawn < count:
            out[drawn] = 0.0 + 1.0 * (f * x1)
            drawn += 1
    return True


@numba.njit(cache=True, error_model="numpy")
def _stage_lanes(x, kp, h, staged, k, veh, inp, lanes):
    """``k[:, m] = f(x[:, m] + h kp[:, m])`` (``f(x[:, m])`` unless ``staged``) for lanes ``m < lanes``.

    :func:`sim_core.dynamics.derivative` lane-wise, without the motor-lag rows (see
    :func:`_motor_lag_lanes`), fused with the RK4 stage point ``x + h k`` of
    :func:`sim_core.integrate.rk4_step`: the same operations in the same order (the tests hold the
    results equal bit for bit), as a loop over contiguous lanes that compiles to vector code.
    """
    q = X_QUATERNION
    w = X_BODY_RATE
    o = X_ROTOR_SPEED
    v = X_VELOCITY
    p = X_POSITION
    jm = V_INERTIA
    ji = V_INERTIA_INV
    c = V_BODY_DRAG
    for m in range(lanes):
        if staged:
            vx = x[v * LANES + m] + h * kp[v * LANES + m]
            vy = x[(v + 1) * LANES + m] + h * kp[(v + 1) * LANES + m]
            vz = x[(v + 2) * LANES + m] + h * kp[(v + 2) * LANES + m]
            q0 = x[q * LANES + m] + h * kp[q * LANES + m]
            q1 = x[(q + 1) * LANES + m] + h * kp[(q + 1) * LANES + m]
            q2 = x[(q + 2) * LANES + m] + h * kp[(q + 2) * LANES + m]
            q3 = x[(q + 3) * LANES + m] + h * kp[(q + 3) * LANES + m]
            wx = x[w * LANES + m] + h * kp[w * LANES + m]
            wy = x[(w + 1) * LANES + m] + h * kp[(w + 1) * LANES + m]
            wz = x[(w + 2) * LANES + m] + h * kp[(w + 2) * LANES + m]
            o1 = x[o * LANES + m] + h * kp[o * LANES + m]
            o2 = x[(o + 1) * LANES + m] + h * kp[(o + 1) * LANES + m]
            o3 = x[(o + 2) * LANES + m] + h * kp[(o + 2) * LANES + m]
            o4 = x[(o + 3) * LANES + m] + h * kp[(o + 3) * LANES + m]
        else:
            vx = x[v * LANES + m]
            vy = x[(v + 1) * LANES + m]
            vz = x[(v + 2) * LANES + m]
            q0 = x[q * LANES + m]
            q1 = x[(q + 1) * LANES + m]
            q2 = x[(q + 2) * LANES + m]
            q3 = x[(q + 3) * LANES + m]
            wx = x[w * LANES + m]
            wy = x[(w + 1) * LANES + m]
            wz = x[(w + 2) * LANES + m]
            o1 = x[o * LANES + m]
            o2 = x[(o + 1) * LANES + m]
            o3 = x[(o + 2) * LANES + m]
            o4 = x[(o + 3) * LANES + m]
        mass = veh[V_MASS * LANES + m]
        jr = veh[V_ROTOR_INERTIA * LANES + m]
        u1, u2, u3, u4 = inputs_of_speeds(o1, o2, o3, o4, veh[V_THRUST_COEFF * LANES + m],
                                          veh[V_DRAG_COEFF * LANES + m], veh[V_ARM * LANES + m])
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = rotation_matrix(q0, q1, q2, q3)
        ax = vx - inp[IN_WIND * LANES + m]
        ay = vy - inp[(IN_WIND + 1) * LANES + m]
        az = vz - inp[(IN_WIND + 2) * LANES + m]
        bx = (r00 * ax + r10 * ay + r20 * az) * veh[c * LANES + m]
        by = (r01 * ax + r11 * ay + r21 * az) * veh[(c + 1) * LANES + m]
        bz = (r02 * ax + r12 * ay + r22 * az) * veh[(c + 2) * LANES + m]
        fdx = r00 * bx + r01 * by + r02 * bz
        fdy = r10 * bx + r11 * by + r12 * bz
        fdz = r20 * bx + r21 * by + r22 * bz
        k[p * LANES + m] = vx
        k[(p + 1) * LANES + m] = vy
        k[(p + 2) * LANES + m] = vz
        k[v * LANES + m] = (u1 * r02 + inp[IN_FORCE * LANES + m] - fdx) / mass
        k[(v + 1) * LANES + m] = (u1 * r12 + inp[(IN_FORCE + 1) * LANES + m] - fdy) / mass
        k[(v + 2) * LANES + m] = (u1 * r22 + inp[(IN_FORCE + 2) * LANES + m] - fdz) / mass - GRAVITY_M_S2
        k[q * LANES + m] = 0.5 * (-q1 * wx - q2 * wy - q3 * wz)
        k[(q + 1) * LANES + m] = 0.5 * (q0 * wx + q2 * wz - q3 * wy)
        k[(q + 2) * LANES + m] = 0.5 * (q0 * wy - q1 * wz + q3 * wx)
        k[(q + 3) * LANES + m] = 0.5 * (q0 * wz + q1 * wy - q2 * wx)
        # ω × Jω (sim_core.rigid_body.rate_cross_momentum)
        h0 = veh[jm * LANES + m] * wx + veh[(jm + 1) * LANES + m] * wy + veh[(jm + 2) * LANES + m] * wz
        h1 = veh[(jm + 3) * LANES + m] * wx + veh[(jm + 4) * LANES + m] * wy + veh[(jm + 5) * LANES + m] * wz
        h2 = veh[(jm + 6) * LANES + m] * wx + veh[(jm + 7) * LANES + m] * wy + veh[(jm + 8) * LANES + m] * wz
        gx = wy * h2 - wz * h1
        gy = wz * h0 - wx * h2
        gz = wx * h1 - wy * h0
        omega_r = o2 + o4 - o1 - o3
        tx = -gx - jr * omega_r * wy + u2 + inp[IN_TORQUE * LANES + m]
        ty = -gy + jr * omega_r * wx + u3 + inp[(IN_TORQUE + 1) * LANES + m]
        tz = -gz + u4 + inp[(IN_TORQUE + 2) * LANES + m]
        k[w * LANES + m] = veh[ji * LANES + m] * tx + veh[(ji + 1) * LANES + m] * ty + veh[(ji + 2) * LANES + m] * tz
        k[(w + 1) * LANES + m] = (veh[(ji + 3) * LANES + m] * tx + veh[(ji + 4) * LANES + m] * ty
                                  + veh[(ji + 5) * LANES + m] * tz)
        k[(w + 2) * LANES + m] = (veh[(ji + 6) * LANES + m] * tx + veh[(ji + 7) * LANES + m] * ty
                                  + veh[(ji + 8) * LANES + m] * tz)


@numba.njit(cache=True, error_model="numpy")
def _motor_lag_lanes(x, kp, h, staged, k, veh, inp, lanes):
    """Rotor rows of the derivative at the stage point: ``(Ω_cmd - Ω) / τ_motor`` with a lag, else 0.

    Only called for blocks with a lagged lane; otherwise those rows of ``k`` stay 0.
    """
    o = X_ROTOR_SPEED
    for m in range(lanes):
        tau_m = veh[V_MOTOR_TAU * LANES + m]
        lagged = tau_m > 0.0
        for j in range(4):
            r = (o + j) * LANES + m
            s = x[r] + h * kp[r] if staged else x[r]
            k[r] = (inp[(IN_COMMAND + j) * LANES + m] - s) / tau_m if lagged else 0.0


@numba.njit(cache=True, error_model="numpy")
def _rk4_lanes(x, veh, inp, dt, k1, k2, k3, k4, lagged, lanes):
    """One RK4 step of every lane in place, then quaternion renormalisation (as :func:`sim_core.integrate.rk4_step`).

    ``k1 .. k4`` hold zeros in their rotor rows unless ``lagged`` (some lane has a motor lag).
    """
    half = 0.5 * dt
    _stage_lanes(x, k1, 0.0, False, k1, veh, inp, lanes)
    if lagged:
        _motor_lag_lanes(x, k1, 0.0, False, k1, veh, inp, lanes)
    _stage_lanes(x, k1, half, True, k2, veh, inp, lanes)
    if lagged:
        _motor_lag_lanes(x, k1, half, True, k2, veh, inp, lanes)
    _stage_lanes(x, k2, half, True, k3, veh, inp, lanes)
    if lagged:
        _motor_lag_lanes(x, k2, half, True, k3, veh, inp, lanes)
    _stage_lanes(x, k3, dt, True, k4, veh, inp, lanes)
    if lagged:
        _motor_lag_lanes(x, k3, dt, True, k4, veh, inp, lanes)
    sixth = dt / 6.0
    for j in range(STATE_SIZE):
        for m in range(lanes):
            x[j * LANES + m] += sixth * (k1[j * LANES + m] + 2.0 * k2[j * LANES + m] + 2.0 * k3[j * LANES + m]
                                         + k4[j * LANES + m])
    q = X_QUATERNION
    for m in range(lanes):
        qn = math.sqrt(x[q * LANES + m] * x[q * LANES + m] + x[(q + 1) * LANES + m] * x[(q + 1) * LANES + m]
                       + x[(q + 2) * LANES + m] * x[(q + 2) * LANES + m]
                       + x[(q + 3) * LANES + m] * x[(q + 3) * LANES + m])
        x[q * LANES + m] /= qn
        x[(q + 1) * LANES + m] /= qn
        x[(q + 2) * LANES + m] /= qn
        x[(q + 3) * LANES + m] /= qn


@numba.njit(cache=True, error_model="numpy")
def _power_lanes(x, veh, acc, power, lanes):
    """Shaft power of every lane at the start of a physics step, and the peak rotor speed so far."""
    o = X_ROTOR_SPEED
    for m in range(lanes):
        drag = veh[V_DRAG_COEFF * LANES + m]
        peak = acc[A_MAX_ROTOR_SPEED * LANES + m]
        total = 0.0
        for j in range(4):
            w = x[(o + j) * LANES + m]
            total += drag * w * w * w
            peak = w if w > peak else peak
        power[m] = total
        acc[A_MAX_ROTOR_SPEED * LANES + m] = peak


@numba.njit(cache=True, error_model="numpy")
def _check_lanes(x, refb, acc, power, clipped, dt, max_distance, max_rate, dot_out, code_out, lanes):
    """Accumulators and divergence code of every lane after a physics step (the reference's order per lane).

    ``dot_out`` gets ``min(1, |q · q_ref|)`` for the attitude error angle, which the caller turns into
    an angle with the scalar ``math.acos`` (a library call the vector loop cannot hold).
    """
    p = X_POSITION
    q = X_QUATERNION
    w = X_BODY_RATE
    rq = RB_QUATERNION
    limit2 = max_distance * max_distance
    for m in range(lanes):
        acc[A_ENERGY * LANES + m] += power[m] * dt
        acc[A_SATURATED_STEPS * LANES + m] += clipped[m]
        # x * 0 is ±0 for a finite x and NaN otherwise: the sum is 0 exactly when every entry is finite.
        zero = 0.0
        for j in range(STATE_SIZE):
            zero += x[j * LANES + m] * 0.0
        finite = zero == 0.0
        e0 = x[p * LANES + m] - refb[RB_POSITION * LANES + m]
        e1 = x[(p + 1) * LANES + m] - refb[(RB_POSITION + 1) * LANES + m]
        e2 = x[(p + 2) * LANES + m] - refb[(RB_POSITION + 2) * LANES + m]
        dist2 = 0.0
        dist2 += e0 * e0
        dist2 += e1 * e1
        dist2 += e2 * e2
        s0 = acc[A_SSE * LANES + m] + e0 * e0
        s1 = acc[(A_SSE + 1) * LANES + m] + e1 * e1
        s2 = acc[(A_SSE + 2) * LANES + m] + e2 * e2
        acc[A_SSE * LANES + m] = s0 if finite else acc[A_SSE * LANES + m]
        acc[(A_SSE + 1) * LANES + m] = s1 if finite else acc[(A_SSE + 1) * LANES + m]
        acc[(A_SSE + 2) * LANES + m] = s2 if finite else acc[(A_SSE + 2) * LANES + m]
        a0 = abs(e0)
        a1 = abs(e1)
        a2 = abs(e2)
        m0 = acc[A_MAX_ERROR * LANES + m]
        m1 = acc[(A_MAX_ERROR + 1) * LANES + m]
        m2 = acc[(A_MAX_ERROR + 2) * LANES + m]
        acc[A_MAX_ERROR * LANES + m] = a0 if finite and a0 > m0 else m0
        acc[(A_MAX_ERROR + 1) * LANES + m] = a1 if finite and a1 > m1 else m1
        acc[(A_MAX_ERROR + 2) * LANES + m] = a2 if finite and a2 > m2 else m2
        dot = abs(x[q * LANES + m] * refb[rq * LANES + m] + x[(q + 1) * LANES + m] * refb[(rq + 1) * LANES + m]
                  + x[(q + 2) * LANES + m] * refb[(rq + 2) * LANES + m]
                  + x[(q + 3) * LANES + m] * refb[(rq + 3) * LANES + m])
        dot_out[m] = 1.0 if dot > 1.0 else dot
        spin = (abs(x[w * LANES + m]) > max_rate or abs(x[(w + 1) * LANES + m]) > max_rate
                or abs(x[(w + 2) * LANES + m]) > max_rate)
        code = DIVERGED_NONE
        if not finite:
            code = DIVERGED_NOT_FINITE
        elif dist2 > limit2:
            code = DIVERGED_FLY_AWAY
        elif spin:
            code = DIVERGED_OVER_SPIN
        code_out[m] = code
        acc[A_STEPS * LANES + m] += 1.0


@numba.njit(cache=True, error_model="numpy")
def _advance_block(i0, i1, batch, chunk):
    """Advance members ``i0 .. i1 - 1`` together (one block); see :func:`run_batch_vectorised`."""
    state, plant, nominal, dist, seeds, kinds, params, memory, gust_state, emulation, emulation_memory, acc, status = (
        batch)
    ref, rec, sat_rec, dt, substeps, first_control_step, n_control, record_every, limits = chunk
    lanes = i1 - i0
    shared_ref = ref.shape[0] == 1
    step0 = first_control_step * substeps
    dt_control = dt * substeps
    # Per-lane copies (this thread's own memory: no other thread touches their reference counts).
    x = np.empty(STATE_SIZE * LANES)
    veh = np.empty(VEHICLE_VECTOR_SIZE * LANES)
    inp = np.zeros(IN_SIZE * LANES)
    ac = np.zeros(ACCUMULATOR_SIZE * LANES)
    k1 = np.zeros(STATE_SIZE * LANES)  # rotor rows stay 0 without a motor lag
    k2 = np.zeros(STATE_SIZE * LANES)  # rotor rows stay 0 without a motor lag
    k3 = np.zeros(STATE_SIZE * LANES)  # rotor rows stay 0 without a motor lag
    k4 = np.zeros(STATE_SIZE * LANES)  # rotor rows stay 0 without a motor lag
    refb = np.empty(RB_SIZE * LANES)
    power = np.zeros(LANES)
    clipped = np.zeros(LANES)
    dot = np.ones(LANES)
    code = np.zeros(LANES, dtype=np.int64)
    active = np.zeros(lanes, dtype=np.bool_)
    stop_step = np.full(lanes, -1, dtype=np.int64)  # step at which a lane diverged in this call
    nom = nominal[i0:i1].copy()
    # Parameter vectors: one copy per run of equal neighbours (a Monte Carlo block shares one), so a
    # large one (the fuzzy controller's lookup surface) stays in cache while the lanes take turns.
    prm_index = np.zeros(lanes, dtype=np.int64)
    n_unique = 0
    for m in range(lanes):
        same = m > 0
        if same:
            for j in range(params.shape[1]):
                if params[i0 + m, j] != params[i0 + m - 1, j]:
                    same = False
                    break
        if same:
            prm_index[m] = prm_index[m - 1]
        else:
            prm_index[m] = n_unique
            n_unique += 1
    prm = np.empty((n_unique, params.shape[1]))
    for m in range(lanes):
        if m == 0 or prm_index[m] != prm_index[m - 1]:
            for j in range(params.shape[1]):
                prm[prm_index[m], j] = params[i0 + m, j]
    mem = memory[i0:i1].copy()
    dis = dist[i0:i1].copy()
    gust = gust_state[i0:i1].copy()
    emu = emulation[i0:i1].copy()
    emem = emulation_memory[i0:i1].copy()
    u = np.zeros((lanes, 4))
    sat_thrust = np.zeros((lanes, 3))
    noisy = np.zeros(lanes, dtype=np.bool_)
    gusty = np.zeros(lanes, dtype=np.bool_)
    lagged = np.zeros(lanes, dtype=np.bool_)
    emulating = np.zeros(lanes, dtype=np.bool_)
    a_gust = np.zeros(lanes)
    seen = np.empty(STATE_SIZE)
    x_lane = np.empty(STATE_SIZE)
    ref_lane = np.empty(ref.shape[2])
    ref_cmd = np.empty(ref.shape[2])
    sat_applied = np.zeros(3)
    omega_cmd = np.empty(4)
    scratch = np.empty(SCRATCH_SIZE)  # the control laws' working space, shared by the lanes in turn
    mt_seed = np.zeros(LANES, dtype=np.int64)
    mt_low = np.zeros((MT_WORDS + 1) * LANES, dtype=np.int64)
    words = np.zeros(MT_WORDS * LANES, dtype=np.int64)
    normals = np.zeros(NORMALS_MAX)
    n_active = 0
    any_lagged = False
    any_random = False
    for m in range(lanes):
        i = i0 + m
        if first_control_step == 0:
            for j in range(ACCUMULATOR_SIZE):
                acc[i, j] = 0.0
            status[i, 0] = DIVERGED_NONE
            status[i, 1] = np.nan
        elif status[i, 0] != DIVERGED_NONE:
            _fill_nan(rec[i], sat_rec[i], 1)
            continue
        active[m] = True
        n_active += 1
        for j in range(STATE_SIZE):
            x[j * LANES + m] = state[i, j]
        for j in range(VEHICLE_VECTOR_SIZE):
            veh[j * LANES + m] = plant[i, j]
        for j in range(ACCUMULATOR_SIZE):
            ac[j * LANES + m] = acc[i, j]
        for j in range(3):
            inp[(IN_FORCE + j) * LANES + m] = dis[m, D_FORCE + j]
            inp[(IN_TORQUE + j) * LANES + m] = dis[m, D_TORQUE + j]
        d = dis[m]
        noisy[m] = d[D_NOISE_POSITION] > 0 or d[D_NOISE_VELOCITY] > 0 or d[D_NOISE_ATTITUDE] > 0 or d[D_NOISE_RATE] > 0
        gusty[m] = d[D_GUST_STD] > 0 and d[D_GUST_TIME] > 0
        a_gust[m] = math.exp(-dt * substeps / d[D_GUST_TIME]) if gusty[m] else 0.0
        lagged[m] = plant[i, V_MOTOR_TAU] > 0.0
        any_lagged = any_lagged or lagged[m]
        any_random = any_random or noisy[m] or gusty[m]
        emulating[m] = emu[m, E_MODE] > 0.5
    step = 0
    for k in range(n_control):
        if n_active == 0:
            break
        t = (step0 + step) * dt
        if any_random:
            for m in range(lanes):
                mt_seed[m] = _control_step_seed(seeds[i0 + m], first_control_step + k)
            _mt_words(mt_seed, mt_low, words, lanes)
        # Control step, lane by lane, through the reference loop's own functions.
        for m in range(lanes):
            if not active[m]:
                continue
            i = i0 + m
            r_i = 0 if shared_ref else i
            for j in range(STATE_SIZE):
                x_lane[j] = x[j * LANES + m]
            for j in range(ref.shape[2]):
                ref_lane[j] = ref[r_i, step, j]
            drawn = 0
            if noisy[m] or gusty[m]:
                drawn = (12 if noisy[m] else 0) + (3 if gusty[m] else 0)
                if not _lane_normals(words, m, drawn, normals):
                    np.random.seed(mt_seed[m])
                    for j in range(drawn):
                        normals[j] = np.random.standard_normal()
            measure_with(x_lane, dis[m], noisy[m], normals, seen)
            if emulating[m]:
                ac[A_SAT_SATURATED_STEPS * LANES + m] += satellite_command(seen, ref_lane, emu[m], emem[m], dt_control,
                                                                  ref_cmd, sat_thrust[m], sat_applied)
                ac[A_SAT_CONTROL_STEPS * LANES + m] += 1.0
                ac[A_SAT_DELTA_V * LANES + m] += math.sqrt(sat_applied[0] ** 2 + sat_applied[1] ** 2
                                                           + sat_applied[2] ** 2)
                c = control_law_into(kinds[i], t, seen, ref_cmd, nom[m], prm[prm_index[m]], mem[m], dt_control, u[m],
                                     scratch)
            else:
                c = control_law_into(kinds[i], t, seen, ref_lane, nom[m], prm[prm_index[m]], mem[m], dt_control, u[m],
                                     scratch)
            c |= speeds_from_inputs(u[m], nom[m, V_THRUST_COEFF], nom[m, V_DRAG_COEFF], nom[m, V_ARM],
                                    veh[V_SPEED_MIN * LANES + m], veh[V_SPEED_MAX * LANES + m], omega_cmd)
            clipped[m] = c
            if gusty[m]:
                s = dis[m, D_GUST_STD] * math.sqrt(1.0 - a_gust[m] * a_gust[m])
                for j in range(3):
                    gust[m, j] = a_gust[m] * gust[m, j] + s * normals[drawn - 3 + j]
            for j in range(3):
                inp[(IN_WIND + j) * LANES + m] = dis[m, D_WIND + j] + gust[m, j]
            for j in range(4):
                inp[(IN_COMMAND + j) * LANES + m] = omega_cmd[j]
            if not lagged[m]:
                for j in range(4):
                    x[(X_ROTOR_SPEED + j) * LANES + m] = omega_cmd[j]
            if step == 0 and first_control_step == 0:
                for j in range(STATE_SIZE):
                    rec[i, 0, j] = x[j * LANES + m]
                for j in range(4):
                    rec[i, 0, STATE_SIZE + j] = u[m, j]
                for j in range(3):
                    sat_rec[i, 0, j] = sat_thrust[m, j]
            elif step % record_every == 0:
                # A row's U is the command in effect from its time on (zero-order-hold sample).
                row = step // record_every
                for j in range(4):
                    rec[i, row, STATE_SIZE + j] = u[m, j]
                for j in range(3):
                    sat_rec[i, row, j] = sat_thrust[m, j]
        # Physics: every lane together.
        for _ in range(substeps):
            _power_lanes(x, veh, ac, power, lanes)
            _rk4_lanes(x, veh, inp, dt, k1, k2, k3, k4, any_lagged, lanes)
            step += 1
            if shared_ref:
                for j in range(3):
                    value = ref[0, step, R_POSITION + j]
                    for m in range(lanes):
                        refb[(RB_POSITION + j) * LANES + m] = value
                for j in range(4):
                    value = ref[0, step, R_QUATERNION + j]
                    for m in range(lanes):
                        refb[(RB_QUATERNION + j) * LANES + m] = value
            else:
                for m in range(lanes):
                    for j in range(3):
                        refb[(RB_POSITION + j) * LANES + m] = ref[i0 + m, step, R_POSITION + j]
                    for j in range(4):
                        refb[(RB_QUATERNION + j) * LANES + m] = ref[i0 + m, step, R_QUATERNION + j]
            _check_lanes(x, refb, ac, power, clipped, dt, limits[0], limits[1], dot, code, lanes)
            for m in range(lanes):
                if active[m] and code[m] != DIVERGED_NOT_FINITE:
                    angle = 2.0 * math.acos(dot[m])
                    ac[A_SSE_ATTITUDE * LANES + m] += angle * angle
                    if angle > ac[A_MAX_ATTITUDE_ERROR * LANES + m]:
                        ac[A_MAX_ATTITUDE_ERROR * LANES + m] = angle
            if step % record_every == 0:
                row = step // record_every
                for m in range(lanes):
                    if active[m]:
                        i = i0 + m
                        for j in range(STATE_SIZE):
                            rec[i, row, j] = x[j * LANES + m]
                        for j in range(4):
                            rec[i, row, STATE_SIZE + j] = u[m, j]
                        for j in range(3):
                            sat_rec[i, row, j] = sat_thrust[m, j]
            for m in range(lanes):
                if active[m] and code[m] != DIVERGED_NONE:
                    # The lane stops here: its results are final (the arrays keep computing garbage for it).
                    i = i0 + m
                    status[i, 0] = code[m]
                    status[i, 1] = (step0 + step) * dt
                    active[m] = False
                    n_active -= 1
                    stop_step[m] = step
                    _store_lane(m, i, x, ac, gust, mem, emem, state, acc, gust_state, memory, emulation_memory)
            if n_active == 0:
                break
    for m in range(lanes):
        i = i0 + m
        if active[m]:
            _store_lane(m, i, x, ac, gust, mem, emem, state, acc, gust_state, memory, emulation_memory)
        elif stop_step[m] >= 0:
            _fill_nan(rec[i], sat_rec[i], stop_step[m] // record_every + 1)


@numba.njit(cache=True, error_model="numpy")
def _store_lane(m, i, x, ac, gust, mem, emem, state, acc, gust_state, memory, emulation_memory):
    """Write lane ``m``'s carried state back to member ``i`` of the batch arrays."""
    for j in range(STATE_SIZE):
        state[i, j] = x[j * LANES + m]
    for j in range(ACCUMULATOR_SIZE):
        acc[i, j] = ac[j * LANES + m]
    for j in range(3):
        gust_state[i, j] = gust[m, j]
    for j in range(memory.shape[1]):
        memory[i, j] = mem[m, j]
    for j in range(emulation_memory.shape[1]):
        emulation_memory[i, j] = emem[m, j]


@numba.njit(cache=True, parallel=True, error_model="numpy")
def run_blocks(batch, chunk, lanes):
    """The compiled loop: :func:`run_batch_vectorised` with the block size ``lanes`` (1 .. :data:`LANES`) given.

    Results do not depend on ``lanes`` (every lane computes alone); it only shares the work out.
    """
    n_members = batch.state.shape[0]
    n_blocks = (n_members + lanes - 1) // lanes
    for b in numba.prange(n_blocks):
        i0 = b * lanes
        i1 = min(n_members, i0 + lanes)
        _advance_block(i0, i1, batch, chunk)


def run_batch_vectorised(batch: BatchArrays, chunk: ChunkArrays) -> None:
    """:func:`sim_core.integrate.run_batch` (same arguments, same results bit for bit), laid out across members.

    Members are cut into blocks of at most :data:`LANES` (about the batch divided by the threads,
    so that every thread gets work); each block advances its members in lockstep, with the physics
    vectorised across them. Resumable exactly as the reference loop.
    """
    n_members = batch.state.shape[0]
    threads = numba.get_num_threads()
    lanes = min(LANES, max(1, -(-n_members // threads)))
    run_blocks(batch, chunk, lanes)
