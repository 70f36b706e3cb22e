"""Bryson's rule and the limits it starts from (docs/DESIGN.md §8 and §9.2, paper §3 and §5).

``Q_ii = 1 / ζmax,i²`` and ``R_ii = 1 / Umax,i²``: each state and input is weighted by the inverse
square of the largest excursion one is willing to accept.

Defaults
--------
- attitude ``q1, q2, q3``: ``sin(tilt_max / 2)``: the paper's ±30° attitude is a quaternion
  vector part of sin 15° = 0.259 (a tighter tilt limit tightens the weight with it);
- body rates ``P, Q, R``: ``body_rate_max_rad_s``, the paper's ±π rad/s;
- position ``x, y, z``: :data:`POSITION_MAX_M` = 1 m, and velocity ``U, V, W``:
  :data:`VELOCITY_MAX_M_S` = 1 m/s. The paper gives no numbers for these; 1 m and 1 m/s are the
  size of the manoeuvres it flies (a lab volume of a few metres);
- inputs: the limits the controller clips to (:func:`effective_input_limits`): for U1 the upper
  bound ``U1max``, for U2..U4 the magnitude.

Every value can be overridden per scenario by name (``zeta_max: {"z": 0.5}``,
``u_max: {"U1": 5.0}``).
"""
from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from sim_core.controllers.base import default_input_limits
from sim_core.errors import ParameterError
from sim_core.linearize import INPUT_ORDER, STATE_ORDER
from sim_core.vehicle import VehicleParameters

POSITION_MAX_M = 1.0
VELOCITY_MAX_M_S = 1.0

# The paper's control limits (§5): 0 <= U1 <= 9.67 N, |U2|, |U3| <= 0.57 N·m, |U4| <= 0.11 N·m,
# as [U1min, U1max, U2max, U3max, U4max].
PAPER_INPUT_LIMITS = np.array([0.0, 9.67, 0.57, 0.57, 0.11])


def effective_input_limits(nominal: VehicleParameters) -> np.ndarray:
    """``[U1min, U1max, U2max, U3max, U4max]`` a controller clips to: per entry the tighter of the
    paper's limits (:data:`PAPER_INPUT_LIMITS`) and the vehicle's own, whose torques are the
    authority around hover (:func:`sim_core.mixer.hover_torque_authority`).

    For the OS4 preset this is the paper's U1 ∈ [0, 9.67] N and the vehicle's |U2|, |U3| ≤ 0.379 N·m
    and |U4| ≤ 0.079 N·m (2 l b δ and 4 d δ with δ = Ω²max − Ω²hover): the paper's 0.57 and
    0.11 N·m assume opposite rotors at zero speed, which costs thrust the vehicle needs to hover.
    For a smaller vehicle (e.g. the Crazyflie) the vehicle's limits are the tighter ones throughout.

    Parameters
    ----------
    nominal : VehicleParameters

    Returns
    -------
    ndarray, shape (5,)
        Input limits block (N, N·m).
    """
    vehicle = default_input_limits(nominal)
    limits = np.minimum(PAPER_INPUT_LIMITS, vehicle)
    limits[0] = max(PAPER_INPUT_LIMITS[0], vehicle[0])
    return limits


def default_zeta_max(tilt_max_deg: float, body_rate_max_rad_s: float) -> dict[str, float]:
    """Default ζmax by state name (module docstring).

    Parameters
    ----------
    tilt_max_deg : float
        Tilt limit (deg).
    body_rate_max_rad_s : float
        Body-rate limit (rad/s).

    Returns
    -------
    dict of str to float
        ζmax by state name.
    """
    q_max = math.sin(math.radians(tilt_max_deg) / 2.0)
    out: dict[str, float] = {}
    for name in STATE_ORDER:
        if name.startswith("q"):
            out[name] = q_max
        elif name in ("P", "Q", "R"):
            out[name] = body_rate_max_rad_s
        elif name in ("x", "y", "z"):
            out[name] = POSITION_MAX_M
        else:
            out[name] = VELOCITY_MAX_M_S
    return out


def default_u_max(nominal: VehicleParameters) -> dict[str, float]:
    """Default Umax by input name: the clipping limits of :func:`effective_input_limits`.

    Parameters
    ----------
    nominal : VehicleParameters

    Returns
    -------
    dict of str to float
        Umax by input name (N, N·m).
    """
    limits = effective_input_limits(nominal)
    return {"U1": float(limits[1]), "U2": float(limits[2]), "U3": float(limits[3]), "U4": float(limits[4])}


MIN_LIMIT = 1e-6  # ζmax / Umax outside these give weights 1/x² the Riccati solver cannot use
MAX_LIMIT = 1e6


def merge_overrides(defaults: Mapping[str, float], overrides: Mapping[str, float] | None, field: str) -> dict[str, float]:
    """``defaults`` updated by ``overrides``; unknown names and non-positive values raise.

    Parameters
    ----------
    defaults : dict of str to float
    overrides : dict of str to float or None
        Values by name that replace defaults.
    field : str
        Where the overrides sit in the input (for error messages).

    Returns
    -------
    dict of str to float
        The defaults with the overrides applied.

    Raises
    ------
    ParameterError
        Naming ``field`` and the offending key.
    """
    out = dict(defaults)
    for key, value in (overrides or {}).items():
        if key not in out:
            raise ParameterError(f"{field}.{key}", f"unknown name; known: {list(out)}")
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            raise ParameterError(f"{field}.{key}", f"must be a positive finite number, got {value!r}")
        if not MIN_LIMIT <= value <= MAX_LIMIT:
            raise ParameterError(f"{field}.{key}", f"must lie in [{MIN_LIMIT:g}, {MAX_LIMIT:g}] for usable weights, got {value!r}")
        out[key] = float(value)
    return out


def bryson_weights(zeta_max: Mapping[str, float] | np.ndarray, u_max: Mapping[str, float] | np.ndarray,
                   state_order: tuple[str, ...] = STATE_ORDER,
                   input_order: tuple[str, ...] = INPUT_ORDER) -> tuple[np.ndarray, np.ndarray]:
    """Diagonal weights ``Q = diag(1/ζmax²)``, ``R = diag(1/Umax²)``.

    Parameters
    ----------
    zeta_max, u_max : mapping by name, or arrays in ``state_order`` / ``input_order``
        Largest acceptable excursions (positive).
    state_order : tuple of str
        State names in the order of Q.
    input_order : tuple of str
        Input names in the order of R.

    Returns
    -------
    Q : ndarray, shape (n, n)
    R : ndarray, shape (m, m)
    """
    zm = np.array([zeta_max[k] for k in state_order] if isinstance(zeta_max, Mapping) else zeta_max, dtype=float)
    um = np.array([u_max[k] for k in input_order] if isinstance(u_max, Mapping) else u_max, dtype=float)
    for name, values in (("zeta_max", zm), ("u_max", um)):
        if not np.all(np.isfinite(values)) or np.any(values <= 0):
            raise ParameterError(name, "every entry must be positive and finite")
    with np.errstate(over="ignore", divide="ignore"):
        q, r = 1.0 / zm**2, 1.0 / um**2
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(r))):
        raise ParameterError("zeta_max" if not np.all(np.isfinite(q)) else "u_max",
                             "limits so small that the Bryson weights 1/x² overflow")
    return np.diag(q), np.diag(r)
