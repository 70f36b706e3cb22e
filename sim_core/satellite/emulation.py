"""Emulation runs: a scenario that flies the mapped trajectory, and the map-back of the flown track.

``emulation_scenario(request, controller=...)`` builds a :class:`~sim_core.scenario.Scenario` whose
reference is the ``satellite`` type (:mod:`sim_core.trajectories.satellite`): the scaled trajectory
with its acceleration as feed-forward and the held attitude's yaw. It sets the controller's
``tilt_max_deg`` to the lab's emulation tilt limit, turns every feed-forward switch on, and starts
the quadrotor on the trajectory (position, velocity, the tilt its initial acceleration needs and the
rotor speeds of that thrust), so a natural motion that starts moving is tracked from t = 0.

``map_back(...)`` maps the flown lab track to LVLH and compares it with the satellite's own track.
"""
from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Iterable
from typing import TYPE_CHECKING, Any

import numpy as np

from sim_core import quaternion
from sim_core.controllers.common import attitude_from_force
from sim_core.controllers.registry import emulation_settings
from sim_core.integrate import A_ENERGY, A_SAT_CONTROL_STEPS, A_SAT_DELTA_V, A_SAT_SATURATED_STEPS
from sim_core.satellite.mapping import SimilarityMap, map_satellite, similarity_map
from sim_core.satellite.specification import LabSpec, MappingRequest, SatelliteSpec
from sim_core.scenario import Scenario
from sim_core.vehicle import GRAVITY_M_S2

STANDARD_GRAVITY_M_S2 = 9.80665
"""g0 of the rocket equation (m/s²)."""

if TYPE_CHECKING:
    from sim_core.simulate import RunResult

LVLH_AXIS_NAMES = ("radial", "along_track", "cross_track")
DEFAULT_PHYSICS_RATE_HZ = 1000.0
DEFAULT_CONTROL_RATE_HZ = 100.0


def attitude_for_acceleration(acceleration: np.ndarray, yaw_rad: float) -> np.ndarray:
    """Attitude (scalar-first quaternion) whose thrust axis gives ``acceleration`` at heading ``yaw_rad``.

    The body z axis points along ``a + g e3`` and the heading is ``yaw``: the controllers' compiled
    :func:`sim_core.controllers.common.attitude_from_force`, in canonical sign.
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
        Unknown controller, or one without a tilt limit.
    pydantic.ValidationError
        If the request or the resulting scenario is invalid (e.g. a lab flight over an hour).
    """
    if not isinstance(request, MappingRequest):
        request = MappingRequest.model_validate(request)
    sat, lab = request.satellite, request.lab
    sm = similarity_map(sat, lab)
    start = sm.lab_reference(sat, np.zeros(1))
    a0 = start["acceleration_m_s2"][0]
    vehicle = request.quadrotor()
    thrust = vehicle.mass_kg * float(np.linalg.norm(a0 + np.array([0.0, 0.0, GRAVITY_M_S2])))
    rotor = min(math.sqrt(thrust / (4.0 * vehicle.thrust_coefficient)), vehicle.rotor_speed_max_rad_s)
    data: dict[str, Any] = {
        "name": f"emulation of {sat.name}: {sat.maneuver.type}",
        "vehicle": request.vehicle.model_dump(exclude_none=True),
        "controller": emulation_settings(controller, lab.emulation_tilt_limit_deg).model_dump(),
        "reference": {"type": "satellite", "satellite": sat.model_dump(), "lab": lab.model_dump(),
                      "satellite_controller": request.satellite_controller.model_dump()},
        "disturbances": request.disturbances.model_dump(),
        "initial_state": {
            "position_m": start["position_m"][0].tolist(),
            "velocity_m_s": start["velocity_m_s"][0].tolist(),
            "quaternion": attitude_for_acceleration(a0, sm.held_yaw_rad).tolist(),
            "rotor_speeds_rad_s": [rotor] * 4,
        },
        "duration_s": sm.time_scale * sat.maneuver_duration_s,
        "physics_rate_hz": DEFAULT_PHYSICS_RATE_HZ,
        "control_rate_hz": DEFAULT_CONTROL_RATE_HZ,
    }
    data.update(overrides)
    return Scenario.model_validate(data)


def _rms(x: np.ndarray) -> float:
    return float(math.sqrt(np.mean(x * x))) if x.size else math.nan


def map_back(satellite: SatelliteSpec, lab: LabSpec, time_s: np.ndarray, position_m: np.ndarray,
             velocity_m_s: np.ndarray | None = None, attitude: np.ndarray | None = None,
             similarity: SimilarityMap | None = None) -> dict[str, Any]:
    """Map a flown lab track back to LVLH and compare it with the satellite's own maneuver.

    Parameters
    ----------
    satellite, lab : SatelliteSpec, LabSpec
    time_s : ndarray (R,)
        Lab times of the track (s).
    position_m : ndarray (R, 3)
        Flown lab positions.
    velocity_m_s : ndarray (R, 3), optional
        Flown lab velocities.
    attitude : ndarray (R, 4), optional
        Flown attitude quaternions (scalar first, body -> lab).
    similarity : SimilarityMap, optional
        The map used for the flight (default: recomputed from the specs).

    Returns
    -------
    dict
        Position errors in orbit metres (``rms_error_m``, ``max_error_m``, per LVLH axis, final) and
        as % of the maneuver size; velocity errors (m/s, orbit); attitude deviation from the held
        attitude (the held yaw, level) in degrees, its yaw part and the peak tilt.
    """
    sm = similarity or similarity_map(satellite, lab)
    t = np.asarray(time_s, dtype=float)
    p = np.asarray(position_m, dtype=float)
    t_orbit = sm.time_to_orbit(t)
    r_sat, v_sat, _ = satellite.maneuver.kinematics(t_orbit, satellite.mean_motion_rad_s, satellite.maneuver_duration_s)
    r_back = sm.position_to_orbit(p)
    err = r_back - r_sat
    dist = np.linalg.norm(err, axis=1)
    points = np.vstack([satellite.maneuver.kinematics(np.linspace(0.0, satellite.maneuver_duration_s, 2001),
                                                      satellite.mean_motion_rad_s, satellite.maneuver_duration_s)[0],
                        np.zeros((1, 3))])
    size = float(np.linalg.norm(points.max(axis=0) - points.min(axis=0)))
    out: dict[str, Any] = {
        "length_scale": sm.length_scale,
        "time_scale": sm.time_scale,
        "maneuver_size_m": size,
        "samples": int(t.size),
        "orbit_time_s": float(t_orbit[-1]) if t.size else 0.0,
        "rms_error_m": _rms(dist),
        "max_error_m": float(dist.max()) if dist.size else math.nan,
        "final_error_m": float(dist[-1]) if dist.size else math.nan,
        "rms_error_percent": 100.0 * _rms(dist) / size,
        "max_error_percent": 100.0 * (float(dist.max()) if dist.size else math.nan) / size,
        "rms_error_axes_m": {name: _rms(err[:, j]) for j, name in enumerate(LVLH_AXIS_NAMES)},
        "max_error_axes_m": {name: float(np.abs(err[:, j]).max()) if t.size else math.nan
                             for j, name in enumerate(LVLH_AXIS_NAMES)},
    }
    if velocity_m_s is not None:
        dv = np.linalg.norm(sm.velocity_to_orbit(velocity_m_s) - v_sat, axis=1)
        out["rms_velocity_error_m_s"] = _rms(dv)
        out["max_velocity_error_m_s"] = float(dv.max()) if dv.size else math.nan
    yaw = sm.held_yaw_rad
    att: dict[str, Any] = {"held_yaw_deg": math.degrees(yaw), "unemulated_tilt_deg": sm.unemulated_tilt_deg,
                           "emulation_tilt_limit_deg": lab.emulation_tilt_limit_deg}
    att["not_emulated"] = {"roll_pitch_deg": sm.unemulated_tilt_deg,
                           "note": "the held attitude's tilt from the lab vertical: a quadrotor cannot hold it"}
    if attitude is not None:
        q = np.asarray(attitude, dtype=float)
        # Deviation from the satellite's whole held attitude, so an unemulated roll/pitch shows in it.
        held = quaternion.from_rotation_matrix(sm.held_attitude_lab)
        dev = np.degrees(2.0 * np.arccos(np.clip(np.abs(q @ held), 0.0, 1.0)))
        flown_yaw, _, _ = quaternion.to_euler_zyx(q)
        yaw_err = np.degrees(np.abs(np.angle(np.exp(1j * (flown_yaw - yaw)))))
        tilt = np.degrees(np.arccos(np.clip(1.0 - 2.0 * (q[:, 1] ** 2 + q[:, 2] ** 2), -1.0, 1.0)))
        att.update({
            "rms_deviation_deg": _rms(dev),
            "max_deviation_deg": float(dev.max()) if dev.size else math.nan,
            "max_yaw_error_deg": float(yaw_err.max()) if yaw_err.size else math.nan,
            "max_tilt_deg": float(tilt.max()) if tilt.size else math.nan,
        })
    out["attitude"] = att
    return out


def emulation_metrics(satellite: SatelliteSpec, lab: LabSpec, run: RunResult,
                      similarity: SimilarityMap | None = None) -> dict[str, Any]:
    """The ``{"emulation": {...}}`` metrics of a finished run (see :func:`map_back` and :func:`emulation_verdict`).

    Adds the emulation mode, whether the run flew the whole maneuver, the tilt limit the controller
    used, the mapping's feasibility for the run's vehicle, the satellite side (Δv, propellant,
    thrust saturation; in replay mode those of the planned maneuver), the lab energy beside the Δv,
    and the verdict.
    """
    states = run.states
    report = map_back(satellite, lab, run.time_s, states[:, 0:3], states[:, 3:6], states[:, 6:10], similarity)
    scenario = run.scenario
    report["mode"] = lab.emulation_mode
    report["complete"] = bool(np.isnan(run.batch.status[run.index, 1]))
    tilt = getattr(scenario.controller, "tilt_max_deg", None)
    report["controller_tilt_max_deg"] = tilt
    report["tilt_limit_applied"] = tilt is not None and tilt <= lab.emulation_tilt_limit_deg + 1e-9
    request = MappingRequest(satellite=satellite, lab=lab, vehicle=scenario.vehicle)
    verdict = _mapping_verdict(request.model_dump_json())
    report["mapping_feasible"] = verdict.feasible
    report["mapping_reasons"] = list(verdict.reasons)
    report["final_position_error_m"] = report["final_error_m"]
    report["final_position_error_percent"] = 100.0 * report["final_error_m"] / report["maneuver_size_m"]
    acc = run.batch.accumulators[run.index]
    if lab.emulation_mode == "in_the_loop":
        delta_v = float(acc[A_SAT_DELTA_V])
        saturation = float(acc[A_SAT_SATURATED_STEPS] / max(acc[A_SAT_CONTROL_STEPS], 1.0))
    else:
        delta_v, saturation = verdict.planned_delta_v_m_s, verdict.planned_saturation_fraction
    mass = satellite.mass_kg
    report["satellite_delta_v_m_s"] = delta_v
    report["satellite_propellant_kg"] = mass * (1.0 - math.exp(-delta_v / (satellite.isp_s * STANDARD_GRAVITY_M_S2)))
    report["thrust_saturation_fraction"] = saturation
    report["lab_energy_j"] = float(acc[A_ENERGY])
    report["verdict"], report["verdict_reason"] = emulation_verdict(report, lab.fidelity_tolerance_percent,
                                                                    verdict.satellite_thrust_ok)
    return {"emulation": report}


def emulation_verdict(report: dict[str, Any], tolerance_percent: float, satellite_thrust_ok: bool) -> tuple[str, str]:
    """``faithful``, ``degraded`` or ``infeasible``, with the reason in words.

    - ``infeasible``: the satellite itself cannot fly the maneuver — its planned thrust exceeds its
      limits and, in the loop, it ends more than the tolerance off the plan (in replay the lab
      would show a satellite doing the impossible);
    - ``faithful``: the mapping is feasible, the flight is complete and the mapped-back error stays
      within ``tolerance_percent`` of the maneuver size all along;
    - ``degraded``: flown, but not faithful (the quadrotor or the lab is the bottleneck, or the
      satellite recovered from a thrust shortfall only within the flight).
    """
    error = report["max_error_percent"]
    final = report["final_position_error_percent"]
    saturation = report["thrust_saturation_fraction"]
    if not satellite_thrust_ok:
        if report["mode"] == "replay":
            return "infeasible", "the maneuver needs more thrust than the satellite has (replay ignores its limits)"
        if final > tolerance_percent:
            return "infeasible", (f"the maneuver needs more thrust than the satellite has: it saturated "
                                  f"{100 * saturation:.3g} % of the time and ends {final:.3g} % of the maneuver size "
                                  f"off the plan (tolerance {tolerance_percent:g} %)")
    limits = ", ".join(report["mapping_reasons"])
    if not report["complete"]:
        return "degraded", "the flight stopped before the end of the maneuver" + (f" (mapping limits: {limits})" if limits else "")
    if error > tolerance_percent:
        why = f"; the mapping exceeds: {limits}" if limits else ""
        if saturation > 0:
            why += f"; the satellite's feedback saturated its thrust {100 * saturation:.3g} % of the time"
        return "degraded", (f"the mapped-back track deviates up to {error:.3g} % of the maneuver size "
                            f"(tolerance {tolerance_percent:g} %){why}")
    if limits:
        return "degraded", f"flown within {error:.3g} % of the maneuver size, but the mapping exceeds: {limits}"
    return "faithful", f"the mapped-back track stays within {error:.3g} % of the maneuver size (tolerance {tolerance_percent:g} %)"


def exceedance_time_s(intervals: Iterable[tuple[float, float]]) -> float:
    """Time (s) during which any axis exceeds its limit: the length of the union of ``(start, end)``
    intervals (summing the per-axis intervals counts an instant where two axes exceed twice).

    Parameters
    ----------
    intervals : iterable of (float, float)
        Start and end times (s) of the per-axis exceedances.

    Returns
    -------
    float
    """
    total, covered_until = 0.0, -math.inf
    for start, end in sorted(intervals):
        start = max(start, covered_until)
        if end > start:
            total += end - start
            covered_until = end
    return total


@dataclasses.dataclass(frozen=True)
class _MappingVerdict:
    feasible: bool
    reasons: tuple[str, ...]
    satellite_thrust_ok: bool
    planned_delta_v_m_s: float
    planned_saturation_fraction: float


@functools.lru_cache(maxsize=64)
def _mapping_verdict(request_json: str) -> _MappingVerdict:
    """Feasibility, violated limits and the planned satellite side of a mapping request (cached: batch members share one)."""
    mapping = map_satellite(MappingRequest.model_validate_json(request_json), samples=2)
    profile = mapping.satellite
    intervals = exceedance_time_s((e.start_s, e.end_s) for e in profile.thrust_exceedances)
    return _MappingVerdict(mapping.feasible, tuple(r.limit for r in mapping.reasons),
                           mapping.satellite_limits["satellite_thrust"].ok, profile.delta_v_m_s,
                           min(1.0, intervals / mapping.maneuver["duration_s"]))
