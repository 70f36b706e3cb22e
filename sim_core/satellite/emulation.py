"""Emulation runs: a scenario that flies the mapped trajectory (the judging of the flown track is :mod:`sim_core.satellite.judge`).

``emulation_scenario(request, controller=...)`` builds a :class:`~sim_core.scenario.Scenario` whose
reference is the ``satellite`` type (:mod:`sim_core.trajectories.satellite`): the scaled trajectory
with its acceleration as feed-forward and the held attitude's yaw. It sets the controller's
``tilt_max_deg`` to the lab's emulation tilt limit, turns every feed-forward switch on, and starts
the quadrotor on the trajectory (position, velocity, the tilt its initial acceleration needs and the
rotor speeds of that thrust), so a natural motion that starts moving is tracked from t = 0.

It flies the request's ``plant`` (the quadrotor as flown, which may differ from the model its
controller is designed for) and starts the quadrotor at ``lab.initial_heading_deg`` when set (a
re-acquisition of the held heading).
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from sim_core import quaternion
from sim_core.controllers.common import attitude_from_force
from sim_core.controllers.registry import emulation_settings
from sim_core.errors import ParameterError
from sim_core.satellite.judge import emulation_metrics, exceedance_time_s, map_back  # noqa: F401 (the emulation's judging, re-exported)
from sim_core.satellite.request import MappingRequest
from sim_core.satellite.similarity import similarity_map
from sim_core.scenario import Scenario
from sim_core.vehicle import GRAVITY_M_S2

DEFAULT_PHYSICS_RATE_HZ = 1000.0
DEFAULT_CONTROL_RATE_HZ = 100.0


def attitude_for_acceleration(acceleration: np.ndarray, yaw_rad: float) -> np.ndarray:
    """Attitude (scalar-first quaternion) whose thrust axis gives ``acceleration`` at heading ``yaw_rad``.

    The body z axis points along ``a + g e3`` and the heading is ``yaw``: the controllers' compiled
    :func:`sim_core.controllers.common.attitude_from_force`, in canonical sign.

    Parameters
    ----------
    acceleration : ndarray, shape (3,)
        Desired acceleration of the quadrotor in the lab's inertial z-up frame (lab m/s²), gravity
        excluded (zero means hover).
    yaw_rad : float
        Heading about lab z (rad).

    Returns
    -------
    ndarray, shape (4,)
        Unit quaternion ``[w, x, y, z]`` (body -> lab), in canonical sign.
    """
    f = np.asarray(acceleration, dtype=float) + np.array([0.0, 0.0, GRAVITY_M_S2])
    q = np.empty(4)
    attitude_from_force(f, float(yaw_rad), q)
    return quaternion.canonical(q)


def emulation_scenario(request: MappingRequest | dict[str, Any], controller: Any = "pd", **overrides: Any) -> Scenario:
    """A scenario that emulates the request's satellite with its quadrotor.

    Parameters
    ----------
    request : MappingRequest or dict
        Satellite, lab and quadrotor.
    controller : str, dict or controller settings
        A controller type (``"pd"``, ``"lqr"``, ``"integral_lqr"``, …) or its settings. Its
        ``tilt_max_deg`` is set to the lab's emulation tilt limit and its feed-forward switches on.
    **overrides
        Top-level scenario fields replacing the defaults (``physics_rate_hz``, ``plant``,
        ``disturbances``, ``initial_state``, ``name`` …).

    Returns
    -------
    Scenario
        Lasting the lab flight (λ_T × the maneuver's duration).

    Raises
    ------
    ParameterError
        Unknown controller, or one without a tilt limit; a formation request (``satellites``).
    pydantic.ValidationError
        If the request or the resulting scenario is invalid (e.g. a lab flight over an hour).
    """
    if not isinstance(request, MappingRequest):
        request = MappingRequest.model_validate(request)
    if request.is_formation:
        raise ParameterError("satellites", "a formation: build its members' scenarios with "
                                           "sim_core.satellite.formation.formation_scenarios")
    sat, lab = request.satellite, request.lab
    sm = similarity_map(sat, lab, satellite_controller=request.satellite_controller)
    start = sm.lab_reference(sat, np.zeros(1))
    a0 = start["acceleration_m_s2"][0]
    vehicle = request.quadrotor()
    thrust = vehicle.mass_kg * float(np.linalg.norm(a0 + np.array([0.0, 0.0, GRAVITY_M_S2])))
    rotor = min(math.sqrt(thrust / (4.0 * vehicle.thrust_coefficient)), vehicle.rotor_speed_max_rad_s)
    heading = sm.held_yaw_rad if lab.initial_heading_deg is None else math.radians(lab.initial_heading_deg)
    data: dict[str, Any] = {
        "name": f"emulation of {sat.name}: {sat.maneuver.type}",
        "vehicle": request.vehicle.model_dump(exclude_none=True),
        "plant": request.plant.model_dump(),
        "controller": emulation_settings(controller, lab.emulation_tilt_limit_deg).model_dump(),
        "reference": {"type": "satellite", "satellite": sat.model_dump(), "lab": lab.model_dump(),
                      "satellite_controller": request.satellite_controller.model_dump()},
        "disturbances": request.disturbances.model_dump(),
        "initial_state": {
            "position_m": start["position_m"][0].tolist(),
            "velocity_m_s": start["velocity_m_s"][0].tolist(),
            "quaternion": attitude_for_acceleration(a0, heading).tolist(),
            "rotor_speeds_rad_s": [rotor] * 4,
        },
        "duration_s": sm.time_scale * sat.maneuver_duration_s,
        "physics_rate_hz": DEFAULT_PHYSICS_RATE_HZ,
        "control_rate_hz": DEFAULT_CONTROL_RATE_HZ,
    }
    data.update(overrides)
    return Scenario.model_validate(data)
