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
    """Radius ``a = R_E + altitude`` (m) of a circular orbit.

    Parameters
    ----------
    altitude_km : float
        Altitude above the Earth's equatorial radius :data:`EARTH_RADIUS_M` (km). Not validated here;
        :func:`mean_motion_rad_s` checks it.

    Returns
    -------
    float
        Orbit radius ``a`` (m), measured from the Earth's centre.
    """
    return EARTH_RADIUS_M + 1e3 * float(altitude_km)


def mean_motion_rad_s(altitude_km: float) -> float:
    """Mean motion ``n = sqrt(μ / a³)`` (rad/s) of a circular orbit at ``altitude_km``.

    Parameters
    ----------
    altitude_km : float
        Altitude of the circular orbit above :data:`EARTH_RADIUS_M` (km), at least
        :data:`MIN_ALTITUDE_KM`.

    Returns
    -------
    float
        Mean motion ``n`` (rad/s), the LVLH frame's rotation rate about its z (cross-track) axis.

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
    """Period ``2π / n`` (s) of a circular orbit at ``altitude_km``.

    Parameters
    ----------
    altitude_km : float
        Altitude of the circular orbit (km), at least :data:`MIN_ALTITUDE_KM`.

    Returns
    -------
    float
        Orbital period (s).

    Raises
    ------
    ParameterError
        If the altitude is below :data:`MIN_ALTITUDE_KM` or not finite (from :func:`mean_motion_rad_s`).
    """
    return 2.0 * math.pi / mean_motion_rad_s(altitude_km)


def cw_system_matrix(n: float) -> Array:
    """The 6×6 matrix ``A`` of ``ṡ = A s + B f/M`` (Clohessy–Wiltshire, LVLH, x radial).

    Parameters
    ----------
    n : float
        Mean motion of the target's circular orbit (rad/s).

    Returns
    -------
    ndarray, shape (6, 6)
        ``A`` acting on the LVLH relative state ``s = [x, y, z, ẋ, ẏ, ż]`` (m, m/s): the identity
        block maps velocity to position rate, and the lower-left / lower-right blocks carry the
        ``3n²x``, ``±2n`` Coriolis and ``−n²z`` terms.
    """
    a = np.zeros((6, 6))
    a[0:3, 3:6] = np.eye(3)
    a[3, 0] = 3.0 * n * n
    a[3, 4] = 2.0 * n
    a[4, 3] = -2.0 * n
    a[5, 2] = -n * n
    return a


def cw_natural_acceleration(n: float, position: ArrayLike, velocity: ArrayLike) -> Array:
    """Acceleration of free relative motion ``(3n²x + 2nẏ, −2nẋ, −n²z)`` (m/s²), shape (..., 3).

    Parameters
    ----------
    n : float
        Mean motion (rad/s).
    position : array_like, shape (..., 3)
        Relative position in LVLH (x radial, y along-track, z cross-track), m.
    velocity : array_like, shape (..., 3)
        Relative velocity in LVLH, m/s, seen from the rotating frame. Broadcast against ``position``.

    Returns
    -------
    ndarray, shape (..., 3)
        The gravity-gradient and Coriolis acceleration of unforced CW motion in LVLH (m/s²).
    """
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
    """Free CW motion from ``state0`` (6,) at times ``t`` (T,) by the closed form: shape (T, 6).

    Parameters
    ----------
    n : float
        Mean motion (rad/s), positive.
    state0 : array_like, shape (6,)
        LVLH relative state ``[x, y, z, ẋ, ẏ, ż]`` (m, m/s) at ``t = 0``.
    t : array_like, shape (T,) or scalar
        Times since the initial state (s); a scalar is treated as one time.

    Returns
    -------
    ndarray, shape (T, 6)
        LVLH relative states ``Φ(t) s(0)`` at each time (see :func:`cw_state_transition`).

    Raises
    ------
    ParameterError
        If ``n`` is not positive.
    """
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
    """Rows are the LVLH unit vectors (x̂ radial, ŷ along-track, ẑ orbit normal) in inertial axes.

    Parameters
    ----------
    position : array_like, shape (3,)
        Target's inertial position (m), Earth-centred.
    velocity : array_like, shape (3,)
        Target's inertial velocity (m/s).

    Returns
    -------
    ndarray, shape (3, 3)
        Rotation ``C`` from inertial to LVLH axes (``ρ_lvlh = C ρ_inertial``): x̂ along ``r``, ẑ along
        ``h = r × v``, ŷ = ẑ × x̂ (along the velocity for a circular orbit).
    """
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

    Parameters
    ----------
    target : array_like, shape (6,)
        Target's inertial state ``[r, v]`` (m, m/s), Earth-centred.
    relative : array_like, shape (6,)
        Chaser's LVLH state relative to the target ``[ρ, ρ̇]`` (m, m/s), ``ρ̇`` seen from the rotating
        frame.

    Returns
    -------
    ndarray, shape (6,)
        Chaser's inertial state ``[r, v]`` (m, m/s).
    """
    target = np.asarray(target, dtype=float)
    rel = np.asarray(relative, dtype=float)
    r, v = target[:3], target[3:]
    c = lvlh_basis(r, v)
    omega = np.array([0.0, 0.0, np.linalg.norm(np.cross(r, v)) / np.dot(r, r)])
    rho, rho_dot = rel[:3], rel[3:]
    return np.concatenate([r + c.T @ rho, v + c.T @ (rho_dot + np.cross(omega, rho))])


def inertial_to_lvlh(target: ArrayLike, chaser: ArrayLike) -> Array:
    """LVLH relative state (6,) of a chaser from both inertial states (inverse of :func:`lvlh_to_inertial`).

    Parameters
    ----------
    target : array_like, shape (6,)
        Target's inertial state ``[r, v]`` (m, m/s), Earth-centred; defines the LVLH frame.
    chaser : array_like, shape (6,)
        Chaser's inertial state ``[r, v]`` (m, m/s).

    Returns
    -------
    ndarray, shape (6,)
        Chaser's LVLH relative state ``[x, y, z, ẋ, ẏ, ż]`` (m, m/s), velocity seen from the rotating
        frame.
    """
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
    """Integrate Keplerian motion ``r̈ = −μ r / |r|³`` of one body (inertial, m, m/s): shape (T, 6).

    Parameters
    ----------
    state0 : array_like, shape (6,)
        Inertial state ``[r, v]`` (m, m/s) at ``t[0]``, Earth-centred.
    t : array_like, shape (T,)
        Increasing output times (s); integration starts at ``t[0]``.
    mu : float, optional
        Gravitational parameter μ (m³/s²); the Earth's by default.
    rtol, atol : float, optional
        Relative and absolute tolerances (``atol`` in m and m/s) of scipy's DOP853 integrator.

    Returns
    -------
    ndarray, shape (T, 6)
        Inertial states at the times ``t``.

    Raises
    ------
    RuntimeError
        If the integrator fails.
    """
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
    """Inertial state of a target on an equatorial circular orbit, at ``(a, 0, 0)`` moving along +y.

    Parameters
    ----------
    altitude_km : float
        Altitude of the circular orbit (km). Not validated here.

    Returns
    -------
    ndarray, shape (6,)
        ``[a, 0, 0, 0, sqrt(μ/a), 0]`` (m, m/s), Earth-centred inertial; its LVLH frame starts
        aligned with the inertial axes.
    """
    a = orbit_radius_m(altitude_km)
    return np.array([a, 0.0, 0.0, 0.0, math.sqrt(EARTH_MU_M3_S2 / a), 0.0])


def two_body_relative_motion(altitude_km: float, relative0: ArrayLike, t: ArrayLike) -> Array:
    """Relative LVLH states (T, 6) from propagating target and chaser separately by two-body motion.

    The nonlinear reference the CW linearisation is checked against.

    Parameters
    ----------
    altitude_km : float
        Altitude of the target's circular equatorial orbit (km).
    relative0 : array_like, shape (6,)
        Chaser's LVLH relative state ``[x, y, z, ẋ, ẏ, ż]`` (m, m/s) at ``t[0]``.
    t : array_like, shape (T,)
        Increasing output times (s).

    Returns
    -------
    ndarray, shape (T, 6)
        Chaser's LVLH relative state at each time (m, m/s).

    Raises
    ------
    RuntimeError
        If either two-body integration fails.
    """
    target0 = circular_target_state(altitude_km)
    chaser0 = lvlh_to_inertial(target0, relative0)
    target = two_body_propagate(target0, t)
    chaser = two_body_propagate(chaser0, t)
    return np.array([inertial_to_lvlh(a, b) for a, b in zip(target, chaser)])
