"""Relative orbital motion about a target in a circular orbit (docs/DESIGN.md §11.1).

Frame: LVLH centred on the target, ``x`` radial (away from the Earth), ``y`` along-track (the
direction of the target's velocity), ``z`` cross-track (along the orbit's angular momentum), so
``x × y = z``. Relative state ``s = [x, y, z, ẋ, ẏ, ż]`` (m, m/s).

Clohessy–Wiltshire (Hill) equations, linearised for separations much smaller than the orbit radius:

- ``ẍ − 2nẏ − 3n²x = f_x / M``
- ``ÿ + 2nẋ = f_y / M``
- ``z̈ + n²z = f_z / M``

with the mean motion ``n = sqrt(μ / a³)``, ``a = R_E + altitude``.
"""
from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sim_core.errors import ParameterError

Array = NDArray[np.float64]

EARTH_MU_M3_S2 = 3.986004418e14
"""Earth's gravitational parameter μ (m³/s²), WGS-84 / IERS value."""
EARTH_RADIUS_M = 6378.137e3
"""Earth's equatorial radius R_E (m), WGS-84."""
MIN_ALTITUDE_KM = 100.0
"""Below the Kármán line drag makes a circular orbit impossible even for one revolution."""


def orbit_radius_m(altitude_km: float) -> float:
    """Radius ``a = R_E + altitude`` (m) of a circular orbit."""
    return EARTH_RADIUS_M + 1e3 * float(altitude_km)


def mean_motion_rad_s(altitude_km: float) -> float:
    """Mean motion ``n = sqrt(μ / a³)`` (rad/s) of a circular orbit at ``altitude_km``.

    Raises
    ------
    ParameterError
        If the altitude is below :data:`MIN_ALTITUDE_KM` or not finite.
    """
    if not math.isfinite(altitude_km) or altitude_km < MIN_ALTITUDE_KM:
        raise ParameterError("altitude_km", f"must be at least {MIN_ALTITUDE_KM:g} km, got {altitude_km}")
    a = orbit_radius_m(altitude_km)
    return math.sqrt(EARTH_MU_M3_S2 / a**3)


def orbital_period_s(altitude_km: float) -> float:
    """Period ``2π / n`` (s) of a circular orbit at ``altitude_km``."""
    return 2.0 * math.pi / mean_motion_rad_s(altitude_km)


def cw_system_matrix(n: float) -> Array:
    """The 6×6 matrix ``A`` of ``ṡ = A s + B f/M`` (Clohessy–Wiltshire, LVLH, x radial)."""
    a = np.zeros((6, 6))
    a[0:3, 3:6] = np.eye(3)
    a[3, 0] = 3.0 * n * n
    a[3, 4] = 2.0 * n
    a[4, 3] = -2.0 * n
    a[5, 2] = -n * n
    return a


def cw_natural_acceleration(n: float, position: ArrayLike, velocity: ArrayLike) -> Array:
    """Acceleration of free relative motion ``(3n²x + 2nẏ, −2nẋ, −n²z)`` (m/s²), shape (..., 3)."""
    r = np.asarray(position, dtype=float)
    v = np.asarray(velocity, dtype=float)
    out = np.empty(np.broadcast_shapes(r.shape, v.shape))
    out[..., 0] = 3.0 * n * n * r[..., 0] + 2.0 * n * v[..., 1]
    out[..., 1] = -2.0 * n * v[..., 0]
    out[..., 2] = -n * n * r[..., 2]
    return out


def cw_control_acceleration(n: float, position: ArrayLike, velocity: ArrayLike, acceleration: ArrayLike) -> Array:
    """Thrust acceleration ``f/M`` (m/s²) that makes a relative track have ``acceleration``.

    Parameters
    ----------
    n : float
        Mean motion (rad/s).
    position, velocity, acceleration : array_like, shape (..., 3)
        Kinematics of the relative track in LVLH.

    Returns
    -------
    ndarray, shape (..., 3)
        ``r̈ − (3n²x + 2nẏ, −2nẋ, −n²z)``; zero for free (natural) motion.
    """
    return np.asarray(acceleration, dtype=float) - cw_natural_acceleration(n, position, velocity)


def cw_state_transition(n: float, t: ArrayLike) -> Array:
    """Closed-form state-transition matrix ``Φ(t)`` of free CW motion, ``s(t) = Φ(t) s(0)``.

    Parameters
    ----------
    n : float
        Mean motion (rad/s), positive.
    t : array_like
        Times (s) since the initial state, any shape ``T``.

    Returns
    -------
    ndarray, shape T + (6, 6)

    Notes
    -----
    With ``c = cos nt`` and ``s = sin nt`` (Clohessy & Wiltshire 1960; Vallado, *Fundamentals of
    Astrodynamics and Applications*, 4th ed., §6.8, written here for x radial, y along-track)::

        x = (4 − 3c) x0 + (s/n) ẋ0 + (2/n)(1 − c) ẏ0
        y = 6(s − nt) x0 + y0 − (2/n)(1 − c) ẋ0 + (1/n)(4s − 3nt) ẏ0
        z = c z0 + (s/n) ż0
        ẋ = 3n s x0 + c ẋ0 + 2s ẏ0
        ẏ = −6n(1 − c) x0 − 2s ẋ0 + (4c − 3) ẏ0
        ż = −n s z0 + c ż0
    """
    if not n > 0:
        raise ParameterError("mean_motion_rad_s", f"must be positive, got {n}")
    t = np.asarray(t, dtype=float)
    nt = n * t
    c = np.cos(nt)
    s = np.sin(nt)
    phi = np.zeros(t.shape + (6, 6))
    phi[..., 0, 0] = 4.0 - 3.0 * c
    phi[..., 0, 3] = s / n
    phi[..., 0, 4] = 2.0 * (1.0 - c) / n
    phi[..., 1, 0] = 6.0 * (s - nt)
    phi[..., 1, 1] = 1.0
    phi[..., 1, 3] = -2.0 * (1.0 - c) / n
    phi[..., 1, 4] = (4.0 * s - 3.0 * nt) / n
    phi[..., 2, 2] = c
    phi[..., 2, 5] = s / n
    phi[..., 3, 0] = 3.0 * n * s
    phi[..., 3, 3] = c
    phi[..., 3, 4] = 2.0 * s
    phi[..., 4, 0] = -6.0 * n * (1.0 - c)
    phi[..., 4, 3] = -2.0 * s
    phi[..., 4, 4] = 4.0 * c - 3.0
    phi[..., 5, 2] = -n * s
    phi[..., 5, 5] = c
    return phi


def cw_free_motion(n: float, state0: ArrayLike, t: ArrayLike) -> Array:
    """Free CW motion from ``state0`` (6,) at times ``t`` (T,) by the closed form: shape (T, 6)."""
    return np.einsum("tij,j->ti", cw_state_transition(n, np.atleast_1d(t)), np.asarray(state0, dtype=float))


def cw_propagate(n: float, state0: ArrayLike, t: ArrayLike,
                 control_acceleration: Callable[[float], ArrayLike] | None = None,
                 rtol: float = 1e-12, atol: float = 1e-12) -> Array:
    """Integrate the CW equations numerically, with an optional thrust acceleration.

    Parameters
    ----------
    n : float
        Mean motion (rad/s).
    state0 : array_like, shape (6,)
        Relative state at ``t[0]``.
    t : array_like, shape (T,)
        Increasing output times (s); integration starts at ``t[0]``.
    control_acceleration : callable, optional
        ``u(t) -> (3,)`` thrust acceleration ``f/M`` (m/s²) in LVLH; none means free motion.
    rtol, atol : float
        Tolerances of scipy's DOP853 (8th-order Dormand–Prince) integrator.

    Returns
    -------
    ndarray, shape (T, 6)
    """
    t = np.asarray(t, dtype=float)
    a = cw_system_matrix(n)

    def rhs(time: float, s: np.ndarray) -> np.ndarray:
        ds = a @ s
        if control_acceleration is not None:
            ds[3:6] += np.asarray(control_acceleration(time), dtype=float)
        return ds

    # Imported here, not at module level: scipy.integrate takes ~0.5 s to import and only these
    # numerical cross-checks use it (every scenario import reaches this module).
    from scipy.integrate import solve_ivp

    sol = solve_ivp(rhs, (t[0], t[-1]), np.asarray(state0, dtype=float), method="DOP853", t_eval=t,
                    rtol=rtol, atol=atol)
    if not sol.success:
        raise RuntimeError(f"CW integration failed: {sol.message}")
    return sol.y.T


# --- full two-body motion (for checking the linearisation) ------------------------------------

def lvlh_basis(position: ArrayLike, velocity: ArrayLike) -> Array:
    """Rows are the LVLH unit vectors (x̂ radial, ŷ along-track, ẑ orbit normal) in inertial axes."""
    r = np.asarray(position, dtype=float)
    v = np.asarray(velocity, dtype=float)
    x_hat = r / np.linalg.norm(r)
    h = np.cross(r, v)
    z_hat = h / np.linalg.norm(h)
    y_hat = np.cross(z_hat, x_hat)
    return np.array([x_hat, y_hat, z_hat])


def lvlh_to_inertial(target: ArrayLike, relative: ArrayLike) -> Array:
    """Inertial state (6,) of a chaser given the target's inertial state and the LVLH relative state.

    The LVLH frame rotates with ``ω = h / r²`` about ẑ, so ``v_chaser = v_t + Cᵀ(ρ̇ + ω × ρ)``.
    """
    target = np.asarray(target, dtype=float)
    rel = np.asarray(relative, dtype=float)
    r, v = target[:3], target[3:]
    c = lvlh_basis(r, v)
    omega = np.array([0.0, 0.0, np.linalg.norm(np.cross(r, v)) / np.dot(r, r)])
    rho, rho_dot = rel[:3], rel[3:]
    return np.concatenate([r + c.T @ rho, v + c.T @ (rho_dot + np.cross(omega, rho))])


def inertial_to_lvlh(target: ArrayLike, chaser: ArrayLike) -> Array:
    """LVLH relative state (6,) of a chaser from both inertial states (inverse of :func:`lvlh_to_inertial`)."""
    target = np.asarray(target, dtype=float)
    chaser = np.asarray(chaser, dtype=float)
    r, v = target[:3], target[3:]
    c = lvlh_basis(r, v)
    omega = np.array([0.0, 0.0, np.linalg.norm(np.cross(r, v)) / np.dot(r, r)])
    rho = c @ (chaser[:3] - r)
    rho_dot = c @ (chaser[3:] - v) - np.cross(omega, rho)
    return np.concatenate([rho, rho_dot])


def two_body_propagate(state0: ArrayLike, t: ArrayLike, mu: float = EARTH_MU_M3_S2,
                       rtol: float = 1e-13, atol: float = 1e-7) -> Array:
    """Integrate Keplerian motion ``r̈ = −μ r / |r|³`` of one body (inertial, m, m/s): shape (T, 6)."""
    t = np.asarray(t, dtype=float)

    def rhs(_: float, s: np.ndarray) -> np.ndarray:
        r = s[:3]
        return np.concatenate([s[3:], -mu * r / np.dot(r, r) ** 1.5])

    # Imported here, not at module level: scipy.integrate takes ~0.5 s to import and only these
    # numerical cross-checks use it (every scenario import reaches this module).
    from scipy.integrate import solve_ivp

    sol = solve_ivp(rhs, (t[0], t[-1]), np.asarray(state0, dtype=float), method="DOP853", t_eval=t,
                    rtol=rtol, atol=atol)
    if not sol.success:
        raise RuntimeError(f"two-body integration failed: {sol.message}")
    return sol.y.T


def circular_target_state(altitude_km: float) -> Array:
    """Inertial state of a target on an equatorial circular orbit, at ``(a, 0, 0)`` moving along +y."""
    a = orbit_radius_m(altitude_km)
    return np.array([a, 0.0, 0.0, 0.0, math.sqrt(EARTH_MU_M3_S2 / a), 0.0])


def two_body_relative_motion(altitude_km: float, relative0: ArrayLike, t: ArrayLike) -> Array:
    """Relative LVLH states (T, 6) from propagating target and chaser separately by two-body motion."""
    target0 = circular_target_state(altitude_km)
    chaser0 = lvlh_to_inertial(target0, relative0)
    target = two_body_propagate(target0, t)
    chaser = two_body_propagate(chaser0, t)
    return np.array([inertial_to_lvlh(a, b) for a, b in zip(target, chaser)])
