"""The batch loop laid out across members (structure of arrays), compiled and parallel over blocks.

:func:`run_batch_vectorised` computes what :func:`sim_core.integrate.run_batch` (the reference
loop, kept as it is) computes, with the same arguments and the same results bit for bit, in
another order: members are taken in blocks of up to :data:`LANES` lanes that advance in lockstep,
one block per thread (docs/DESIGN.md §7.3).

- **Physics across lanes.** RK4 (§7), the accumulators and the divergence checks run as loops over
  the lanes on flat per-block arrays ``a[row * LANES + lane]``. ``LANES`` is a compile-time
  constant, so the compiler can prove that rows do not overlap and turns the loops into vector
  instructions (with a run-time row stride it cannot, and keeps them scalar). One loop holds a
  whole RK4 step of a lane on tuples (:func:`_rk4_lanes`): no array inside, so nothing in it stops
  the vectoriser, and the state is read and written once per step.
- **Control lane by lane.** Sensor noise, the satellite's GNC (§13), the control law and gusts
  run per lane through the very compiled functions the reference loop calls, on block-local
  copies of what a lane writes; the mixer (:func:`_mix_lanes`: U to rotor speed commands, both
  of its branches with their divisions and square roots) and the shaft power (inside the RK4
  loop) are plain arithmetic and run across the lanes. The control step's functions are
  :func:`sim_core.compiled.allocation_free` (no reference counting), so the lanes read the
  batch's shared parameter rows in place (a Monte Carlo batch has one: one fuzzy lookup surface
  in cache for every lane).
- **Random draws without re-seeding** (:func:`_mt_words`, :func:`_attempts_lanes`,
  :func:`_lane_pairs`, :func:`_normals_lanes`): the same numbers
  numba's generator gives after the reference's per-control-step seed, at a fraction of the cost.

Every lane performs the reference's floating-point operations in the reference's order (no fused
or reordered arithmetic), so only speed depends on the kernel; the tests compare every output
bit for bit, for every controller, with and without noise, gusts and satellite-in-the-loop.
"""
from __future__ import annotations

import math

import numba
import numpy as np
from llvmlite import ir
from numba.core import types
from numba.extending import intrinsic

from sim_core.compiled import allocation_free
from sim_core.controllers.kernel import SCRATCH_SIZE, clear_scratch, control_law_into
from sim_core.integrate import (A_ENERGY, A_MAX_ATTITUDE_ERROR, A_MAX_ERROR, A_MAX_ROTOR_SPEED, A_SAT_CONTROL_STEPS,
                                A_SAT_DELTA_V, A_SAT_SATURATED_STEPS, A_SATURATED_STEPS, A_SSE, A_SSE_ATTITUDE,
                                A_STEPS, ACCUMULATOR_SIZE, DIVERGED_FLY_AWAY, DIVERGED_NONE, DIVERGED_NOT_FINITE,
                                ACCUMULATORS, DIVERGED_OVER_SPIN, BatchArrays, ChunkArrays, _control_step_seed,
                                _fill_nan, measure_with, start_member)
from sim_core.layout import (D_FORCE, D_GUST_STD, D_GUST_TIME, D_NOISE_ATTITUDE, D_NOISE_POSITION, D_NOISE_RATE,
                             D_NOISE_VELOCITY, D_TORQUE, D_WIND, R_POSITION, R_QUATERNION, STATE, STATE_SIZE,
                             X_BODY_RATE, X_POSITION, X_QUATERNION, X_ROTOR_SPEED, X_VELOCITY, Layout)
from sim_core.mixer import inputs_of_speeds
from sim_core.rigid_body import aerodynamic_wrench, body_air_velocity, body_z_axis, rotation_matrix, shaft_power
from sim_core.satellite.in_the_loop import E_MODE, satellite_command
from sim_core.vehicle import (GRAVITY_M_S2, V_ARM, V_BODY_DRAG, V_DRAG_COEFF, V_INERTIA, V_INERTIA_INV, V_INFLOW,
                              V_MASS, V_MOTOR_TAU, V_PARASITIC_DRAG, V_ROTOR_DRAG, V_ROTOR_INERTIA, V_SPEED_MAX,
                              V_SPEED_MIN, V_THRUST_COEFF, VEHICLE_VECTOR_SIZE)

LANES = 64  # members a block advances together at most (its arrays stay in the core's caches)

# Rows of the per-lane inputs of the physics, held over a control step.
PHYSICS_INPUTS = Layout(("command", 4),   # rotor speed commands
                        ("wind", 3),      # wind = constant + gust (m/s)
                        ("force", 3),     # external force (N)
                        ("torque", 3))    # external torque (N·m)
IN_COMMAND = PHYSICS_INPUTS.offset("command")
IN_WIND = PHYSICS_INPUTS.offset("wind")
IN_FORCE = PHYSICS_INPUTS.offset("force")
IN_TORQUE = PHYSICS_INPUTS.offset("torque")
IN_SIZE = PHYSICS_INPUTS.size

# Rows of the reference samples the checks read at each physics step.
REFERENCE_CHECKED = Layout(("position", 3), ("quaternion", 4))  # p_ref, q_ref
RB_POSITION = REFERENCE_CHECKED.offset("position")
RB_QUATERNION = REFERENCE_CHECKED.offset("quaternion")
RB_SIZE = REFERENCE_CHECKED.size

# Rows of a block's accumulators: the members' (``A_*``), then the shaft power of the current physics step.
BLOCK_ACCUMULATORS = Layout(*((name, ACCUMULATORS.field_size(name)) for name in ACCUMULATORS.names), ("power", 1))
AC_POWER = BLOCK_ACCUMULATORS.offset("power")
AC_SIZE = BLOCK_ACCUMULATORS.size

# Rows of the mixer's per-lane arrays (:func:`_mix_lanes`): the laws' U, the lane's constants, the result.
MIXER_ROWS = Layout(("inputs", 4),               # U1..U4 the law commanded
                    ("thrust_coefficient", 1),   # nominal b
                    ("drag_coefficient", 1),     # nominal d
                    ("arm_thrust", 1),           # arm length times b
                    ("speed_min_squared", 1),    # plant's squared minimum rotor speed
                    ("speed_max_squared", 1),    # plant's squared maximum rotor speed
                    ("command", 4),              # rotor speed commands
                    ("bound", 1))                # 1 where a speed limit bound, else 0
MX_U = MIXER_ROWS.offset("inputs")
MX_B = MIXER_ROWS.offset("thrust_coefficient")
MX_D = MIXER_ROWS.offset("drag_coefficient")
MX_ARM_B = MIXER_ROWS.offset("arm_thrust")
MX_LO = MIXER_ROWS.offset("speed_min_squared")
MX_HI = MIXER_ROWS.offset("speed_max_squared")
MX_CMD = MIXER_ROWS.offset("command")
MX_BOUND = MIXER_ROWS.offset("bound")
MX_SIZE = MIXER_ROWS.size

# The lane step (:func:`_load_state`, :func:`_stage`, :func:`_combine`) holds the state as a tuple of
# its 17 rows written out, and the derivative reads the rows of a 4-rotor state by name: checked here,
# so a change of the state layout fails at import instead of computing on the wrong rows.
_LANE_STATE_ROWS = 17
if STATE.size != _LANE_STATE_ROWS or STATE.field_size("rotor_speed") != 4 or STATE.names != (
        "position", "velocity", "quaternion", "body_rate", "rotor_speed"):
    raise ImportError(f"sim_core.integrate_vectorised spells out a {_LANE_STATE_ROWS}-row state "
                      f"[p, v, q, ω, Ω(4)]; sim_core.layout.STATE is now {STATE.names} ({STATE.size} rows)")
for _layout, _size in ((PHYSICS_INPUTS, 13), (REFERENCE_CHECKED, 7), (MIXER_ROWS, 14)):
    if _layout.size != _size:
        raise ImportError(f"a lane layout of sim_core.integrate_vectorised changed size: {_layout.names}")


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
NORMAL_PAIRS = (NORMALS_MAX + 1) // 2  # polar pairs per lane and control step at most
MT_ATTEMPTS = MT_WORDS // 4  # polar attempts the words hold (4 words each)
AT_X1, AT_X2, AT_RADIUS2 = 0, 1, 2           # rows of every attempt (_attempts_lanes)
PK_X1, PK_X2, PK_RADIUS2, PK_LOG = 0, 1, 2, 3  # rows of the accepted pairs (_lane_pairs)
MT_WORD = np.uint32      # the generator's words
_I32 = ir.IntType(32)


@intrinsic
def _mt_seed_next(typingctx, s, k):
    """Knuth's seeding step of MT19937, ``1812433253 (s ^ (s >> 30)) + k`` modulo 2³², on 32-bit integers.

    numba widens every integer operation to 64 bits, and the compiler then multiplies 8 lanes per
    512-bit vector with a 64-bit multiply and narrows each result back; written in 32-bit
    arithmetic (the generator's own) it multiplies 16 lanes per vector. Same words.
    """
    if s != types.uint32 or k != types.uint32:
        return None

    def codegen(context, builder, signature, args):
        s, k = args
        t = builder.xor(s, builder.lshr(s, ir.Constant(_I32, 30)))
        return builder.add(builder.mul(t, ir.Constant(_I32, 1812433253)), k)

    return types.uint32(types.uint32, types.uint32), codegen


@intrinsic
def _mt_output(typingctx, low_i, low_next, high):
    """Tempered output word of MT19937's first twist from seeded words ``i``, ``i + 1`` and ``i + M`` (32-bit)."""
    if low_i != types.uint32 or low_next != types.uint32 or high != types.uint32:
        return None

    def codegen(context, builder, signature, args):
        a, b, h = args

        def c(v):
            return ir.Constant(_I32, v)

        y = builder.or_(builder.and_(a, c(0x80000000)), builder.and_(b, c(0x7FFFFFFF)))
        # (y & 1) * 0x9908B0DF without a multiply: all ones or zero, masked.
        mag = builder.and_(builder.sub(c(0), builder.and_(y, c(1))), c(0x9908B0DF))
        v = builder.xor(builder.xor(h, builder.lshr(y, c(1))), mag)
        v = builder.xor(v, builder.lshr(v, c(11)))
        v = builder.xor(v, builder.and_(builder.shl(v, c(7)), c(0x9D2C5680)))
        v = builder.xor(v, builder.and_(builder.shl(v, c(15)), c(0xEFC60000)))
        return builder.xor(v, builder.lshr(v, c(18)))

    return types.uint32(types.uint32, types.uint32, types.uint32), codegen


@numba.njit(cache=True, error_model="numpy")
def _mt_words(seed, low, words, lanes):
    """The first :data:`MT_WORDS` tempered outputs of MT19937 seeded with ``seed[m]`` for every lane ``m``.

    ``words[i * LANES + m]``; ``low`` is scratch for the seeded words ``0 .. MT_WORDS``; both uint32
    (:data:`MT_WORD`). The loops run across the lanes (vector code) in the generator's 32-bit
    arithmetic (:func:`_mt_seed_next`, :func:`_mt_output`: sixteen lanes per 512-bit vector); lanes
    that draw nothing this step are computed and ignored. Three stretches of the seeding sequence:
    the words the twist reads as its low words (kept), the ones it skips, and the ones it reads as
    its high words (each gives an output word at once).
    """
    state = np.empty(LANES, dtype=MT_WORD)
    for m in range(lanes):
        state[m] = MT_WORD(seed[m] & 0xFFFFFFFF)
    for pos in range(MT_WORDS + 1):
        k = MT_WORD(pos + 1)
        for m in range(lanes):
            s = state[m]
            low[pos * LANES + m] = s
            state[m] = _mt_seed_next(s, k)
    for pos in range(MT_WORDS + 1, MT_SHIFT):
        k = MT_WORD(pos + 1)
        for m in range(lanes):
            state[m] = _mt_seed_next(state[m], k)
    for i in range(MT_WORDS):
        k = MT_WORD(MT_SHIFT + i + 1)
        for m in range(lanes):
            s = state[m]
            words[i * LANES + m] = _mt_output(low[i * LANES + m], low[(i + 1) * LANES + m], s)
            state[m] = _mt_seed_next(s, k)


@allocation_free
def _attempts_lanes(words, attempts, lanes):
    """Every polar attempt of every lane from its words, across the lanes (vector code).

    Attempt ``a`` of lane ``m`` reads words ``4a .. 4a + 3`` (two doubles of 53 random bits, as
    numba's generator makes them) and leaves ``x1``, ``x2`` and ``x1² + x2²`` in ``attempts`` rows
    ``AT_X1``, ``AT_X2``, ``AT_RADIUS2`` (``row * MT_ATTEMPTS + a``, times :data:`LANES`, plus ``m``).
    """
    for a in range(MT_ATTEMPTS):
        w = 4 * a
        for m in range(lanes):
            hi = words[w * LANES + m] >> 5
            lo = words[(w + 1) * LANES + m] >> 6
            r1 = (lo + hi * 67108864.0) / 9007199254740992.0
            hi = words[(w + 2) * LANES + m] >> 5
            lo = words[(w + 3) * LANES + m] >> 6
            r2 = (lo + hi * 67108864.0) / 9007199254740992.0
            x1 = 2.0 * r1 - 1.0
            x2 = 2.0 * r2 - 1.0
            attempts[(AT_X1 * MT_ATTEMPTS + a) * LANES + m] = x1
            attempts[(AT_X2 * MT_ATTEMPTS + a) * LANES + m] = x2
            attempts[(AT_RADIUS2 * MT_ATTEMPTS + a) * LANES + m] = x1 * x1 + x2 * x2


@allocation_free
def _lane_pairs(attempts, m, pairs, picked):
    """Lane ``m``'s first ``pairs`` accepted attempts (inside the unit circle, not the centre) into ``picked``
    rows ``PK_*`` (``row * NORMAL_PAIRS + pair``, times :data:`LANES`, plus ``m``), with the logarithm of each radius².

    The logarithm stays in this scalar per-lane walk: in a vector loop a compiler with a vector
    math library could swap in a vector logarithm of other bits. Returns False when the attempts
    ran out (then the caller draws the lane's normals from numba's generator).
    """
    p = 0
    if p == pairs:
        return True
    for a in range(MT_ATTEMPTS):
        radius2 = attempts[(AT_RADIUS2 * MT_ATTEMPTS + a) * LANES + m]
        if radius2 < 1.0 and radius2 != 0.0:
            picked[(PK_X1 * NORMAL_PAIRS + p) * LANES + m] = attempts[(AT_X1 * MT_ATTEMPTS + a) * LANES + m]
            picked[(PK_X2 * NORMAL_PAIRS + p) * LANES + m] = attempts[(AT_X2 * MT_ATTEMPTS + a) * LANES + m]
            picked[(PK_RADIUS2 * NORMAL_PAIRS + p) * LANES + m] = radius2
            picked[(PK_LOG * NORMAL_PAIRS + p) * LANES + m] = math.log(radius2)
            p += 1
            if p == pairs:
                return True
    return False


@allocation_free
def _normals_lanes(picked, pairs, normals, lanes):
    """The normals of every lane's picked pairs, across the lanes (vector code): pair ``p`` gives normals
    ``2p`` (``f x2``) and ``2p + 1`` (``f x1``), ``f = sqrt(-2 log(r²) / r²)``, as numba's
    ``np.random.standard_normal`` gives them (the second of a pair first); ``normals[j * LANES + m]``."""
    for p in range(pairs):
        for m in range(lanes):
            radius2 = picked[(PK_RADIUS2 * NORMAL_PAIRS + p) * LANES + m]
            f = math.sqrt(-2.0 * picked[(PK_LOG * NORMAL_PAIRS + p) * LANES + m] / radius2)
            normals[2 * p * LANES + m] = 0.0 + 1.0 * (f * picked[(PK_X2 * NORMAL_PAIRS + p) * LANES + m])
            normals[(2 * p + 1) * LANES + m] = 0.0 + 1.0 * (f * picked[(PK_X1 * NORMAL_PAIRS + p) * LANES + m])


@allocation_free(inline="always")
def _lane(a, row, m):
    """Row ``row`` of lane ``m`` in a block array laid out ``a[row * LANES + lane]``."""
    return a[row * LANES + m]


@allocation_free(inline="always")
def _lane_derivative(s, veh, inp, m, lagged):
    """:func:`sim_core.dynamics.derivative` of lane ``m`` at the 17-state tuple ``s``, as a 17-tuple.

    ``veh`` and ``inp``: the block's vehicle rows (``V_*``) and physics inputs (``IN_*``), read by
    name for lane ``m``; ``lagged`` False (a constant where the caller knows no lane has a motor
    lag) leaves the rotor rows 0 without computing them. The same operations in the same order
    (the tests hold the results equal bit for bit), through the same shared functions
    (:func:`sim_core.rigid_body.aerodynamic_wrench`), on scalars: the loads from the block arrays
    do not change between the four evaluations of a step, so the compiler keeps them in registers
    and the lane loop of :func:`_rk4_lanes` compiles to vector code.
    """
    v = X_VELOCITY
    q = X_QUATERNION
    w = X_BODY_RATE
    o = X_ROTOR_SPEED
    vx, vy, vz = s[v], s[v + 1], s[v + 2]
    q0, q1, q2, q3 = s[q], s[q + 1], s[q + 2], s[q + 3]
    wx, wy, wz = s[w], s[w + 1], s[w + 2]
    o1, o2, o3, o4 = s[o], s[o + 1], s[o + 2], s[o + 3]
    jm = V_INERTIA
    ji = V_INERTIA_INV
    c = V_BODY_DRAG
    pd = V_PARASITIC_DRAG
    mass = _lane(veh, V_MASS, m)
    jr = _lane(veh, V_ROTOR_INERTIA, m)
    tau_m = _lane(veh, V_MOTOR_TAU, m)
    arm = _lane(veh, V_ARM, m)
    u1, u2, u3, u4 = inputs_of_speeds(o1, o2, o3, o4, _lane(veh, V_THRUST_COEFF, m), _lane(veh, V_DRAG_COEFF, m), arm)
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = rotation_matrix(q0, q1, q2, q3)
    ux, uy, uz = body_air_velocity(r00, r01, r02, r10, r11, r12, r20, r21, r22, vx - _lane(inp, IN_WIND, m),
                                   vy - _lane(inp, IN_WIND + 1, m), vz - _lane(inp, IN_WIND + 2, m))
    fbx, fby, fbz, max_, may, maz = aerodynamic_wrench(
        ux, uy, uz, wx, wy, wz, o1, o2, o3, o4, arm, _lane(veh, V_ROTOR_DRAG, m), _lane(veh, V_INFLOW, m),
        _lane(veh, c, m), _lane(veh, c + 1, m), _lane(veh, c + 2, m), _lane(veh, pd, m), _lane(veh, pd + 1, m),
        _lane(veh, pd + 2, m))
    fax = r00 * fbx + r01 * fby + r02 * fbz
    fay = r10 * fbx + r11 * fby + r12 * fbz
    faz = r20 * fbx + r21 * fby + r22 * fbz
    dvx = (u1 * r02 + _lane(inp, IN_FORCE, m) + fax) / mass
    dvy = (u1 * r12 + _lane(inp, IN_FORCE + 1, m) + fay) / mass
    dvz = (u1 * r22 + _lane(inp, IN_FORCE + 2, m) + faz) / mass - GRAVITY_M_S2
    dq0 = 0.5 * (-q1 * wx - q2 * wy - q3 * wz)
    dq1 = 0.5 * (q0 * wx + q2 * wz - q3 * wy)
    dq2 = 0.5 * (q0 * wy - q1 * wz + q3 * wx)
    dq3 = 0.5 * (q0 * wz + q1 * wy - q2 * wx)
    # ω × Jω (sim_core.rigid_body.rate_cross_momentum)
    h0 = _lane(veh, jm, m) * wx + _lane(veh, jm + 1, m) * wy + _lane(veh, jm + 2, m) * wz
    h1 = _lane(veh, jm + 3, m) * wx + _lane(veh, jm + 4, m) * wy + _lane(veh, jm + 5, m) * wz
    h2 = _lane(veh, jm + 6, m) * wx + _lane(veh, jm + 7, m) * wy + _lane(veh, jm + 8, m) * wz
    gx = wy * h2 - wz * h1
    gy = wz * h0 - wx * h2
    gz = wx * h1 - wy * h0
    omega_r = o2 + o4 - o1 - o3
    tx = -gx - jr * omega_r * wy + u2 + max_ + _lane(inp, IN_TORQUE, m)
    ty = -gy + jr * omega_r * wx + u3 + may + _lane(inp, IN_TORQUE + 1, m)
    tz = -gz + u4 + maz + _lane(inp, IN_TORQUE + 2, m)
    dwx = _lane(veh, ji, m) * tx + _lane(veh, ji + 1, m) * ty + _lane(veh, ji + 2, m) * tz
    dwy = _lane(veh, ji + 3, m) * tx + _lane(veh, ji + 4, m) * ty + _lane(veh, ji + 5, m) * tz
    dwz = _lane(veh, ji + 6, m) * tx + _lane(veh, ji + 7, m) * ty + _lane(veh, ji + 8, m) * tz
    do1 = do2 = do3 = do4 = 0.0
    if lagged and tau_m > 0.0:
        do1 = (_lane(inp, IN_COMMAND, m) - o1) / tau_m
        do2 = (_lane(inp, IN_COMMAND + 1, m) - o2) / tau_m
        do3 = (_lane(inp, IN_COMMAND + 2, m) - o3) / tau_m
        do4 = (_lane(inp, IN_COMMAND + 3, m) - o4) / tau_m
    return (vx, vy, vz, dvx, dvy, dvz, dq0, dq1, dq2, dq3, dwx, dwy, dwz, do1, do2, do3, do4)


@allocation_free(inline="always")
def _load_state(x, m):
    """Lane ``m``'s state (the 17 rows of :data:`sim_core.layout.STATE`, in order) as a tuple."""
    p, v, q, w, o = X_POSITION, X_VELOCITY, X_QUATERNION, X_BODY_RATE, X_ROTOR_SPEED
    return (_lane(x, p, m), _lane(x, p + 1, m), _lane(x, p + 2, m), _lane(x, v, m), _lane(x, v + 1, m),
            _lane(x, v + 2, m), _lane(x, q, m), _lane(x, q + 1, m), _lane(x, q + 2, m), _lane(x, q + 3, m),
            _lane(x, w, m), _lane(x, w + 1, m), _lane(x, w + 2, m), _lane(x, o, m), _lane(x, o + 1, m),
            _lane(x, o + 2, m), _lane(x, o + 3, m))


@allocation_free(inline="always")
def _stage(s, k, h):
    """The RK4 stage point ``s + h k`` of two 17-tuples."""
    return (s[0] + h * k[0], s[1] + h * k[1], s[2] + h * k[2], s[3] + h * k[3], s[4] + h * k[4], s[5] + h * k[5],
            s[6] + h * k[6], s[7] + h * k[7], s[8] + h * k[8], s[9] + h * k[9], s[10] + h * k[10],
            s[11] + h * k[11], s[12] + h * k[12], s[13] + h * k[13], s[14] + h * k[14], s[15] + h * k[15],
            s[16] + h * k[16])


@allocation_free(inline="always")
def _combine(s, k1, k2, k3, k4, sixth):
    """The RK4 update ``s + dt/6 (k1 + 2 k2 + 2 k3 + k4)`` of 17-tuples (``sixth`` = dt/6)."""
    return (s[0] + sixth * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]),
            s[1] + sixth * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1]),
            s[2] + sixth * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2]),
            s[3] + sixth * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3]),
            s[4] + sixth * (k1[4] + 2.0 * k2[4] + 2.0 * k3[4] + k4[4]),
            s[5] + sixth * (k1[5] + 2.0 * k2[5] + 2.0 * k3[5] + k4[5]),
            s[6] + sixth * (k1[6] + 2.0 * k2[6] + 2.0 * k3[6] + k4[6]),
            s[7] + sixth * (k1[7] + 2.0 * k2[7] + 2.0 * k3[7] + k4[7]),
            s[8] + sixth * (k1[8] + 2.0 * k2[8] + 2.0 * k3[8] + k4[8]),
            s[9] + sixth * (k1[9] + 2.0 * k2[9] + 2.0 * k3[9] + k4[9]),
            s[10] + sixth * (k1[10] + 2.0 * k2[10] + 2.0 * k3[10] + k4[10]),
            s[11] + sixth * (k1[11] + 2.0 * k2[11] + 2.0 * k3[11] + k4[11]),
            s[12] + sixth * (k1[12] + 2.0 * k2[12] + 2.0 * k3[12] + k4[12]),
            s[13] + sixth * (k1[13] + 2.0 * k2[13] + 2.0 * k3[13] + k4[13]),
            s[14] + sixth * (k1[14] + 2.0 * k2[14] + 2.0 * k3[14] + k4[14]),
            s[15] + sixth * (k1[15] + 2.0 * k2[15] + 2.0 * k3[15] + k4[15]),
            s[16] + sixth * (k1[16] + 2.0 * k2[16] + 2.0 * k3[16] + k4[16]))


@allocation_free(inline="always")
def _rk4_lane(x, veh, inp, ac, m, dt, lagged):
    """One RK4 step of lane ``m`` in place, then quaternion renormalisation (as :func:`sim_core.integrate.rk4_step`);
    first the shaft power at the step's start into ``ac`` row :data:`AC_POWER` and the peak rotor speed
    (:func:`sim_core.integrate._rotor_power`), from the state already in registers."""
    half = 0.5 * dt
    sixth = dt / 6.0
    q = X_QUATERNION
    v = X_VELOCITY
    w = X_BODY_RATE
    o = X_ROTOR_SPEED
    s = _load_state(x, m)
    peak = _lane(ac, A_MAX_ROTOR_SPEED, m)
    peak = s[o] if s[o] > peak else peak
    peak = s[o + 1] if s[o + 1] > peak else peak
    peak = s[o + 2] if s[o + 2] > peak else peak
    peak = s[o + 3] if s[o + 3] > peak else peak
    r02, r12, r22 = body_z_axis(s[q], s[q + 1], s[q + 2], s[q + 3])
    ac[AC_POWER * LANES + m] = shaft_power(
        r02, r12, r22, s[v] - _lane(inp, IN_WIND, m), s[v + 1] - _lane(inp, IN_WIND + 1, m),
        s[v + 2] - _lane(inp, IN_WIND + 2, m), s[w], s[w + 1], s[o], s[o + 1], s[o + 2], s[o + 3],
        _lane(veh, V_THRUST_COEFF, m), _lane(veh, V_DRAG_COEFF, m), _lane(veh, V_ARM, m), _lane(veh, V_INFLOW, m))
    ac[A_MAX_ROTOR_SPEED * LANES + m] = peak
    k1 = _lane_derivative(s, veh, inp, m, lagged)
    k2 = _lane_derivative(_stage(s, k1, half), veh, inp, m, lagged)
    k3 = _lane_derivative(_stage(s, k2, half), veh, inp, m, lagged)
    k4 = _lane_derivative(_stage(s, k3, dt), veh, inp, m, lagged)
    n = _combine(s, k1, k2, k3, k4, sixth)
    qn = math.sqrt(n[q] * n[q] + n[q + 1] * n[q + 1] + n[q + 2] * n[q + 2] + n[q + 3] * n[q + 3])
    p = X_POSITION
    x[p * LANES + m] = n[p]
    x[(p + 1) * LANES + m] = n[p + 1]
    x[(p + 2) * LANES + m] = n[p + 2]
    x[v * LANES + m] = n[v]
    x[(v + 1) * LANES + m] = n[v + 1]
    x[(v + 2) * LANES + m] = n[v + 2]
    x[w * LANES + m] = n[w]
    x[(w + 1) * LANES + m] = n[w + 1]
    x[(w + 2) * LANES + m] = n[w + 2]
    x[o * LANES + m] = n[o]
    x[(o + 1) * LANES + m] = n[o + 1]
    x[(o + 2) * LANES + m] = n[o + 2]
    x[(o + 3) * LANES + m] = n[o + 3]
    x[q * LANES + m] = n[q] / qn
    x[(q + 1) * LANES + m] = n[q + 1] / qn
    x[(q + 2) * LANES + m] = n[q + 2] / qn
    x[(q + 3) * LANES + m] = n[q + 3] / qn


@allocation_free
def _rk4_lanes(x, veh, inp, ac, dt, lanes, lagged):
    """One RK4 step of every lane in place (:func:`_rk4_lane`); ``lagged``: some lane has a motor lag.

    One loop over the lanes holds the whole step (the shaft power, four derivatives, the update and
    the renormalisation) in registers: it reads the state once and writes it once. Two copies of the
    loop: without motor lag, the rotor rows' divisions (half of the step's) are not computed.
    """
    if lagged:
        for m in range(lanes):
            _rk4_lane(x, veh, inp, ac, m, dt, True)
    else:
        for m in range(lanes):
            _rk4_lane(x, veh, inp, ac, m, dt, False)


@allocation_free
def _check_lanes(x, refb, acc, clipped, dt, max_distance, max_rate, dot_out, code_out, lanes):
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
        acc[A_ENERGY * LANES + m] += acc[AC_POWER * LANES + m] * dt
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


@allocation_free
def _mix_lanes(mx, lanes):
    """:func:`sim_core.mixer.speeds_from_inputs` of every lane, across the lanes (vector code), on the rows
    ``MX_*`` of ``mx`` (``row * LANES + lane``): the rotor speed commands and whether a limit bound.

    The reference's operations in the reference's order, both of its branches computed for every
    lane and the result picked (``x if c else y`` and ``min``/``max``, which numba lowers as the
    reference's comparisons and selects); so no call and no branch stops the vectoriser, and the
    square roots and divisions of four or eight lanes go in one instruction. The tests hold the
    commands equal to the reference mixer's bit for bit, in range and saturated.
    """
    for m in range(lanes):
        b = mx[MX_B * LANES + m]
        lo = mx[MX_LO * LANES + m]
        hi = mx[MX_HI * LANES + m]
        total = mx[MX_U * LANES + m] / b
        yaw = mx[(MX_U + 3) * LANES + m] / mx[MX_D * LANES + m]
        pair13 = 0.5 * (total + yaw)
        pair24 = 0.5 * (total - yaw)
        roll = mx[(MX_U + 1) * LANES + m] / mx[MX_ARM_B * LANES + m]
        pitch = mx[(MX_U + 2) * LANES + m] / mx[MX_ARM_B * LANES + m]
        f0 = 0.5 * (pair13 - pitch)
        f2 = 0.5 * (pair13 + pitch)
        f1 = 0.5 * (pair24 + roll)
        f3 = 0.5 * (pair24 - roll)
        outside = (f0 < lo) | (f0 > hi) | (f1 < lo) | (f1 > hi) | (f2 < lo) | (f2 > hi) | (f3 < lo) | (f3 > hi)
        # Saturated: squared speeds as collective + roll/pitch + yaw parts.
        collective = 0.25 * total
        r0 = -0.5 * pitch
        r1 = 0.5 * roll
        r2 = 0.5 * pitch
        r3 = -0.5 * roll
        r_max = max(max(r0, r1), max(r2, r3))
        r_min = min(min(r0, r1), min(r2, r3))
        spread = r_max - r_min
        wide = spread > hi - lo
        scale = (hi - lo) / spread
        r0 = r0 * scale if wide else r0
        r1 = r1 * scale if wide else r1
        r2 = r2 * scale if wide else r2
        r3 = r3 * scale if wide else r3
        r_max = r_max * scale if wide else r_max
        r_min = r_min * scale if wide else r_min
        collective = min(max(collective, lo - r_min), hi - r_max)
        s0 = collective + r0
        s1 = collective + r1
        s2 = collective + r2
        s3 = collective + r3
        y0 = 0.25 * yaw
        y1 = -y0
        k = 1.0
        k = min(k, (hi - s0) / y0) if y0 > 0.0 else (min(k, (lo - s0) / y0) if y0 < 0.0 else k)
        k = min(k, (hi - s1) / y1) if y1 > 0.0 else (min(k, (lo - s1) / y1) if y1 < 0.0 else k)
        k = min(k, (hi - s2) / y0) if y0 > 0.0 else (min(k, (lo - s2) / y0) if y0 < 0.0 else k)
        k = min(k, (hi - s3) / y1) if y1 > 0.0 else (min(k, (lo - s3) / y1) if y1 < 0.0 else k)
        k = max(k, 0.0)
        g0 = min(max(s0 + k * y0, lo), hi)
        g1 = min(max(s1 + k * y1, lo), hi)
        g2 = min(max(s2 + k * y0, lo), hi)
        g3 = min(max(s3 + k * y1, lo), hi)
        mx[MX_CMD * LANES + m] = math.sqrt(g0 if outside else f0)
        mx[(MX_CMD + 1) * LANES + m] = math.sqrt(g1 if outside else f1)
        mx[(MX_CMD + 2) * LANES + m] = math.sqrt(g2 if outside else f2)
        mx[(MX_CMD + 3) * LANES + m] = math.sqrt(g3 if outside else f3)
        mx[MX_BOUND * LANES + m] = 1.0 if outside else 0.0


@allocation_free
def _measure_lane(x, m, dist, noisy, normals, x_lane, seen):
    """What lane ``m``'s controller sees (:func:`sim_core.integrate.measure_with`), with its state copied to ``x_lane``."""
    for j in range(STATE_SIZE):
        x_lane[j] = x[j * LANES + m]
    measure_with(x_lane, dist[m], noisy, normals, seen)


@allocation_free
def _law_lane(kind, t, seen, ref, nom, params, row, mem, m, dt_control, u, scratch, mx):
    """Lane ``m``'s control law (parameter vector ``params[row]``): ``u[m]``, also into the mixer's rows
    ``MX_U`` (:func:`_mix_lanes` turns them into rotor speeds); 1 if it clipped.

    The very call of the reference loop; row views made here cost no reference counting, so the
    threads read the batch's shared parameter rows in place (a Monte Carlo batch has one).
    """
    c = control_law_into(kind, t, seen, ref, nom[m], params[row], mem[m], dt_control, u[m], scratch)
    for j in range(4):
        mx[(MX_U + j) * LANES + m] = u[m, j]
    return c


@allocation_free
def _record_control(rec, sat_rec, i, m, step, first_control_step, record_every, x, u, sat_thrust):
    """Lane ``m``'s record at a control step (member ``i``): the whole row at the run's start, else the
    command in effect from this row's time on (zero-order-hold sample)."""
    if step == 0 and first_control_step == 0:
        for j in range(STATE_SIZE):
            rec[i, 0, j] = x[j * LANES + m]
        for j in range(4):
            rec[i, 0, STATE_SIZE + j] = u[m, j]
        for j in range(3):
            sat_rec[i, 0, j] = sat_thrust[m, j]
    elif step % record_every == 0:
        row = step // record_every
        for j in range(4):
            rec[i, row, STATE_SIZE + j] = u[m, j]
        for j in range(3):
            sat_rec[i, row, j] = sat_thrust[m, j]


@numba.njit(cache=True, error_model="numpy")
def _advance_block(i0, i1, batch, chunk):
    """Advance members ``i0 .. i1 - 1`` together (one block); see :func:`run_batch_vectorised`."""
    (state, plant, nominal, dist, seeds, kinds, params, param_index, memory, gust_state, emulation, emulation_memory, acc,
     status) = batch
    ref, rec, sat_rec, dt, substeps, first_control_step, n_control, record_every, limits = chunk
    lanes = i1 - i0
    shared_ref = ref.shape[0] == 1
    step0 = first_control_step * substeps
    dt_control = dt * substeps
    # Per-lane copies (this thread's own memory: no other thread touches their reference counts).
    x = np.empty(STATE_SIZE * LANES)
    veh = np.empty(VEHICLE_VECTOR_SIZE * LANES)
    inp = np.zeros(IN_SIZE * LANES)
    ac = np.zeros(AC_SIZE * LANES)
    refb = np.empty(RB_SIZE * LANES)
    clipped = np.zeros(LANES)
    mx = np.zeros(MX_SIZE * LANES)
    law_clipped = np.zeros(LANES, dtype=np.int64)
    dot = np.ones(LANES)
    code = np.zeros(LANES, dtype=np.int64)
    active = np.zeros(lanes, dtype=np.bool_)
    stop_step = np.full(lanes, -1, dtype=np.int64)  # step at which a lane diverged in this call
    nom = nominal[i0:i1].copy()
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
    scratch = np.empty(SCRATCH_SIZE)  # the control laws' working space, shared by the lanes in turn
    clear_scratch(scratch)
    mt_seed = np.zeros(LANES, dtype=np.int64)
    mt_low = np.zeros((MT_WORDS + 1) * LANES, dtype=MT_WORD)
    words = np.zeros(MT_WORDS * LANES, dtype=MT_WORD)
    normals = np.zeros(NORMALS_MAX)  # one lane's draws, in the order measure_with and the gusts read them
    attempts = np.zeros(3 * MT_ATTEMPTS * LANES)
    picked = np.zeros(4 * NORMAL_PAIRS * LANES)
    drawn_lanes = np.zeros(NORMAL_PAIRS * 2 * LANES)  # every lane's normals, [j * LANES + m]
    from_words = np.zeros(lanes, dtype=np.bool_)
    max_pairs = 0
    gust_scale = np.zeros(lanes)
    lane_drawn = np.zeros(lanes, dtype=np.int64)  # normals a lane draws per control step
    n_active = 0
    any_random = False
    any_lagged = False
    for m in range(lanes):
        i = i0 + m
        if not start_member(i, first_control_step, acc, status, rec, sat_rec):
            continue
        active[m] = True
        n_active += 1
        for j in range(STATE_SIZE):
            x[j * LANES + m] = state[i, j]
        for j in range(VEHICLE_VECTOR_SIZE):
            veh[j * LANES + m] = plant[i, j]
        # The mixer's constants (speeds_from_inputs's arguments: nominal b, d, arm; the plant's speed range).
        mx[MX_B * LANES + m] = nom[m, V_THRUST_COEFF]
        mx[MX_D * LANES + m] = nom[m, V_DRAG_COEFF]
        mx[MX_ARM_B * LANES + m] = nom[m, V_ARM] * nom[m, V_THRUST_COEFF]
        mx[MX_LO * LANES + m] = plant[i, V_SPEED_MIN] * plant[i, V_SPEED_MIN]
        mx[MX_HI * LANES + m] = plant[i, V_SPEED_MAX] * plant[i, V_SPEED_MAX]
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
        lane_drawn[m] = (12 if noisy[m] else 0) + (3 if gusty[m] else 0)
        max_pairs = max(max_pairs, (lane_drawn[m] + 1) // 2)
        gust_scale[m] = d[D_GUST_STD] * math.sqrt(1.0 - a_gust[m] * a_gust[m])  # the same every control step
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
            _attempts_lanes(words, attempts, lanes)
            for m in range(lanes):
                if active[m] and lane_drawn[m] > 0:
                    from_words[m] = _lane_pairs(attempts, m, (lane_drawn[m] + 1) // 2, picked)
            _normals_lanes(picked, max_pairs, drawn_lanes, lanes)
        # Control step: sensors and laws lane by lane, through the reference loop's own functions.
        if shared_ref:
            for j in range(ref.shape[2]):
                ref_lane[j] = ref[0, step, j]
        for m in range(lanes):
            if not active[m]:
                continue
            i = i0 + m
            if not shared_ref:
                for j in range(ref.shape[2]):
                    ref_lane[j] = ref[i, step, j]
            drawn = lane_drawn[m]
            if drawn > 0:
                if from_words[m]:
                    for j in range(drawn):
                        normals[j] = drawn_lanes[j * LANES + m]
                else:
                    np.random.seed(mt_seed[m])
                    for j in range(drawn):
                        normals[j] = np.random.standard_normal()
            if noisy[m]:
                _measure_lane(x, m, dis, True, normals, x_lane, seen)
            else:  # measure_with without noise: the state as it is
                for j in range(STATE_SIZE):
                    seen[j] = x[j * LANES + m]
            if emulating[m]:
                ac[A_SAT_SATURATED_STEPS * LANES + m] += satellite_command(seen, ref_lane, emu[m], emem[m], dt_control,
                                                                  ref_cmd, sat_thrust[m], sat_applied)
                ac[A_SAT_CONTROL_STEPS * LANES + m] += 1.0
                ac[A_SAT_DELTA_V * LANES + m] += math.sqrt(sat_applied[0] ** 2 + sat_applied[1] ** 2
                                                           + sat_applied[2] ** 2)
                law_clipped[m] = _law_lane(kinds[i], t, seen, ref_cmd, nom, params, param_index[i], mem, m, dt_control,
                                           u, scratch, mx)
            else:
                law_clipped[m] = _law_lane(kinds[i], t, seen, ref_lane, nom, params, param_index[i], mem, m, dt_control,
                                           u, scratch, mx)
            if gusty[m]:
                for j in range(3):
                    gust[m, j] = a_gust[m] * gust[m, j] + gust_scale[m] * normals[drawn - 3 + j]
            for j in range(3):
                inp[(IN_WIND + j) * LANES + m] = dis[m, D_WIND + j] + gust[m, j]
        # Mixer: every lane together (lanes that stopped compute garbage nobody reads).
        _mix_lanes(mx, lanes)
        for j in range(4):
            for m in range(lanes):
                inp[(IN_COMMAND + j) * LANES + m] = mx[(MX_CMD + j) * LANES + m]
        if any_lagged:
            for j in range(4):
                for m in range(lanes):
                    if not lagged[m]:
                        x[(X_ROTOR_SPEED + j) * LANES + m] = mx[(MX_CMD + j) * LANES + m]
        else:
            for j in range(4):
                for m in range(lanes):
                    x[(X_ROTOR_SPEED + j) * LANES + m] = mx[(MX_CMD + j) * LANES + m]
        for m in range(lanes):
            clipped[m] = law_clipped[m] | (1 if mx[MX_BOUND * LANES + m] != 0.0 else 0)
        if step == 0 and first_control_step == 0 or step % record_every == 0:
            for m in range(lanes):
                if active[m]:
                    _record_control(rec, sat_rec, i0 + m, m, step, first_control_step, record_every, x, u, sat_thrust)
        # Physics: every lane together.
        for _ in range(substeps):
            _rk4_lanes(x, veh, inp, ac, dt, lanes, any_lagged)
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
            _check_lanes(x, refb, ac, clipped, dt, limits[0], limits[1], dot, code, lanes)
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


@numba.njit(cache=True, parallel=True, nogil=True, error_model="numpy")  # the API answers while a batch computes
def run_blocks(batch, chunk, lanes):
    """The compiled loop: :func:`run_batch_vectorised` with the block size ``lanes`` given.

    Results do not depend on ``lanes`` (every lane computes alone); it only shares the work out
    over numba's threads (one block per ``prange`` iteration).

    Parameters
    ----------
    batch : BatchArrays
        The per-member arrays, as for :func:`sim_core.integrate.run_batch` (the carried ones are
        updated in place).
    chunk : ChunkArrays
        This call's time window, reference samples and record buffers, as for
        :func:`sim_core.integrate.run_batch` (``rec`` and ``sat_rec`` are written).
    lanes : int
        Members per block, 1 .. :data:`LANES`.
    """
    n_members = batch.state.shape[0]
    n_blocks = (n_members + lanes - 1) // lanes
    for b in numba.prange(n_blocks):
        i0 = b * lanes
        i1 = min(n_members, i0 + lanes)
        _advance_block(i0, i1, batch, chunk)


@numba.njit(cache=True, nogil=True, error_model="numpy")  # the API answers while a run computes
def run_block(batch, chunk):
    """The compiled loop for a batch that fits one block, on the calling thread.

    So a single run does not wake the thread pool (waking it costs more than a short run).

    Parameters
    ----------
    batch : BatchArrays
        The per-member arrays, as for :func:`sim_core.integrate.run_batch` (the carried ones are
        updated in place).
    chunk : ChunkArrays
        This call's time window, reference samples and record buffers, as for
        :func:`sim_core.integrate.run_batch` (``rec`` and ``sat_rec`` are written).
    """
    _advance_block(0, batch.state.shape[0], batch, chunk)


def run_batch_vectorised(batch: BatchArrays, chunk: ChunkArrays) -> None:
    """:func:`sim_core.integrate.run_batch` (same arguments, same results bit for bit), laid out across members.

    Members are cut into blocks of at most :data:`LANES` (about the batch divided by the threads,
    so that every thread gets work); each block advances its members in lockstep, with the physics
    vectorised across them. Resumable exactly as the reference loop.

    Parameters
    ----------
    batch : BatchArrays
        The per-member arrays, as for :func:`sim_core.integrate.run_batch` (the carried ones are
        updated in place).
    chunk : ChunkArrays
        This call's time window, reference samples and record buffers, as for
        :func:`sim_core.integrate.run_batch` (``rec`` and ``sat_rec`` are written).
    """
    n_members = batch.state.shape[0]
    threads = numba.get_num_threads()
    lanes = min(LANES, max(1, -(-n_members // threads)))
    if n_members <= lanes:
        run_block(batch, chunk)
    else:
        run_blocks(batch, chunk, lanes)
