"""Judging an emulation: the flown track against the satellite's twin and the twin against the plan (docs/DESIGN.md §13).

Alongside every in-the-loop flight the satellite is flown alone in orbit (:func:`fly_satellite_twin`:
the same GNC, saturation, perturbation, satellite-side disturbances and control period, no lab;
the compiled :func:`~sim_core.satellite.in_the_loop.fly_twin`). Two questions get two answers:

- ``emulation.maneuver``: would the satellite fly it? ``achieved`` when the twin ends within
  ``lab.fidelity_tolerance_percent`` of the maneuver size of the plan, else ``missed`` (with the
  reason: thrust, torque or disturbance);
- ``emulation.fidelity``: did the lab reproduce the satellite? ``faithful`` when the flight is
  complete, stays inside the flight volume, its heading follows the twin's and its track stays
  within the tolerance of the twin's, else ``degraded``;

and the headline ``emulation.verdict``: ``infeasible`` (missed), ``degraded`` (achieved, not
faithful) or ``faithful``. ``emulation.reasons`` lists every limit, loop or volume problem in words.
"""
from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Iterable
from typing import TYPE_CHECKING, Any

import numpy as np

from sim_core import quaternion
from sim_core.integrate import A_ENERGY, A_SAT_CONTROL_STEPS, A_SAT_DELTA_V, A_SAT_SATURATED_STEPS
from sim_core.satellite.in_the_loop import (E_MODE, M_FORCE_ESTIMATE, M_HELD, M_INITIAL_STATE, M_INITIAL_YAW,
                                            M_LEFT_AT, M_STARTED, M_THRUST_SCALE, fly_twin)
from sim_core.satellite.mapping import MappingResult, map_emulation
from sim_core.satellite.similarity import SimilarityMap, similarity_map
from sim_core.satellite.specification import LabSpec, SatelliteControllerSettings, SatelliteSpec
from sim_core.vehicle import VehicleSpec

if TYPE_CHECKING:
    from sim_core.simulate import RunResult
    from sim_core.trajectories.satellite import SatelliteReference

STANDARD_GRAVITY_M_S2 = 9.80665
"""g0 of the rocket equation (m/s²)."""
LVLH_AXIS_NAMES = ("radial", "along_track", "cross_track")
SATELLITE_SERIES_COLUMNS = ("t_orbit_s", "lvlh_x_m", "lvlh_y_m", "lvlh_z_m", "sat_thrust_x_n", "sat_thrust_y_n",
                            "sat_thrust_z_n", "twin_lvlh_x_m", "twin_lvlh_y_m", "twin_lvlh_z_m")
SLEW_MIN_DEG = 1.0
"""Smallest heading re-acquisition the heading check judges (deg)."""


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
        as % of the maneuver size (a formation member's: ``lab.formation_size_m``); velocity errors (m/s, orbit); attitude deviation from the held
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
    if lab.formation_size_m is not None:  # a formation's member: quoted against the formation's size
        size = float(lab.formation_size_m)
    else:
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


# --- the twin ------------------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class Twin:
    """The satellite flown alone in orbit at the loop's control steps.

    Attributes
    ----------
    time_orbit_s : ndarray (K + 1,)
    state : ndarray (K + 1, 6)
        ``[r, ṙ]`` LVLH (orbit m, m/s).
    yaw_rad : ndarray (K + 1,)
        Heading about the lab vertical.
    thrust_n : ndarray (K, 3)
        Commanded LVLH thrust after saturation.
    delta_v_m_s : float
    saturated_steps : int
    """

    time_orbit_s: np.ndarray
    state: np.ndarray
    yaw_rad: np.ndarray
    thrust_n: np.ndarray
    delta_v_m_s: float
    saturated_steps: int

    def position_at(self, t_orbit: np.ndarray) -> np.ndarray:
        """Twin position at orbit times (linear between control steps).

        Parameters
        ----------
        t_orbit : ndarray (T,)

        Returns
        -------
        ndarray (T, 3)
        """
        return np.column_stack([np.interp(t_orbit, self.time_orbit_s, self.state[:, j]) for j in range(3)])

    def yaw_at(self, t_orbit: np.ndarray) -> np.ndarray:
        """Twin heading (rad, unwrapped) at orbit times.

        Parameters
        ----------
        t_orbit : ndarray (T,)

        Returns
        -------
        ndarray (T,)
        """
        return np.interp(t_orbit, self.time_orbit_s, np.unwrap(self.yaw_rad))


def _memory(run: RunResult) -> np.ndarray | None:
    memory = getattr(run.batch, "emulation_memory", None)
    return None if memory is None else memory[run.index]


def fly_satellite_twin(reference: SatelliteReference, run: RunResult) -> Twin | None:
    """The satellite of ``run`` flown alone in orbit (None in replay mode).

    It starts from the state the loop's satellite started from (the measured quadrotor at the first
    control step, mapped back) with the same heading, and flies the loop's control steps.

    Parameters
    ----------
    reference : SatelliteReference
    run : RunResult

    Returns
    -------
    Twin or None
    """
    scenario = run.scenario
    emu = reference.emulation_vector(scenario.nominal_vehicle)
    if emu[E_MODE] < 0.5:
        return None
    sat = reference.satellite
    sm = reference.similarity()
    dt_lab = scenario.physics_dt_s * scenario.substeps
    k = scenario.control_steps
    t_lab = np.arange(k) * scenario.substeps * scenario.physics_dt_s
    t_orbit = sm.time_to_orbit(t_lab)
    r, v, a = sat.maneuver.kinematics(t_orbit, sat.mean_motion_rad_s, sat.maneuver_duration_s)
    plan = np.ascontiguousarray(np.column_stack([r, v, a]))
    memory = _memory(run)
    if memory is not None and memory[M_STARTED] > 0.5:
        start = memory[M_INITIAL_STATE:M_INITIAL_STATE + 6].copy()
        yaw0 = float(memory[M_INITIAL_YAW])
    else:
        x0 = run.states[0]
        start = np.concatenate([sm.position_to_orbit(x0[0:3]), sm.velocity_to_orbit(x0[3:6])])
        yaw0 = float(quaternion.to_euler_zyx(x0[6:10][None])[0][0])
    states = np.empty((k + 1, 6))
    yaw = np.empty(k + 1)
    thrust = np.empty((k, 3))
    dt_orbit = dt_lab / sm.time_scale
    delta_v, saturated = fly_twin(emu, plan, dt_orbit, start, yaw0, states, yaw, thrust)
    return Twin(np.arange(k + 1) * dt_orbit, states, yaw, thrust, float(delta_v), int(saturated))


def satellite_series(reference: SatelliteReference, run: RunResult) -> np.ndarray:
    """The values of :data:`SATELLITE_SERIES_COLUMNS` at the run's rows.

    ``t_orbit_s, lvlh_*`` the flown track mapped back to LVLH (orbit units), ``sat_thrust_*`` the
    satellite's commanded LVLH thrust after saturation (zero in replay mode), ``twin_lvlh_*`` the
    twin's track (in replay mode, where no GNC flies, the plan).

    Parameters
    ----------
    reference : SatelliteReference
    run : RunResult

    Returns
    -------
    ndarray (R, 10)
    """
    sm = reference.similarity()
    t_orbit = sm.time_to_orbit(run.time_s)
    twin = fly_satellite_twin(reference, run)
    if twin is None:
        sat = reference.satellite
        twin_track = sat.maneuver.kinematics(t_orbit, sat.mean_motion_rad_s, sat.maneuver_duration_s)[0]
    else:
        twin_track = twin.position_at(t_orbit)
    return np.column_stack([t_orbit, sm.position_to_orbit(run.states[:, 0:3]), run.satellite_thrust, twin_track])


# --- the verdicts --------------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class _MappingVerdict:
    feasible: bool
    reasons: tuple[str, ...]
    messages: tuple[str, ...]
    satellite_thrust_ok: bool
    satellite_torque_ok: bool
    planned_delta_v_m_s: float
    planned_saturation_fraction: float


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


@functools.lru_cache(maxsize=64)
def _brief_mapping(satellite_json: str, lab_json: str, vehicle_json: str, controller_json: str) -> MappingResult:
    """``map_emulation`` at 2 output samples, no vehicle response (cached: batch members share one, and a
    formation's mapping summary after its flight reuses its members')."""
    return map_emulation(SatelliteSpec.model_validate_json(satellite_json), LabSpec.model_validate_json(lab_json),
                         VehicleSpec.model_validate_json(vehicle_json).build(),
                         SatelliteControllerSettings.model_validate_json(controller_json), samples=2)


def brief_mapping(satellite: SatelliteSpec, lab: LabSpec, vehicle: VehicleSpec,
                  satellite_controller: SatelliteControllerSettings) -> MappingResult:
    """The mapping the judge checks a flown emulation against: ``map_emulation(..., samples=2)``, cached.

    Parameters
    ----------
    satellite : SatelliteSpec
    lab : LabSpec
    vehicle : VehicleSpec
        The quadrotor (its model, built here; not the plant).
    satellite_controller : SatelliteControllerSettings

    Returns
    -------
    MappingResult
        A copy of the cached result (:func:`~sim_core.satellite.mapping.map_emulation` with two
        output samples and no vehicle response), equal to computing it afresh.
    """
    return _brief_mapping(satellite.model_dump_json(), lab.model_dump_json(), vehicle.model_dump_json(),
                          satellite_controller.model_dump_json()).model_copy(deep=True)


@functools.lru_cache(maxsize=64)
def _mapping_verdict(satellite_json: str, lab_json: str, vehicle_json: str, controller_json: str) -> _MappingVerdict:
    """Feasibility, violated limits and the planned satellite side of a mapping (cached: batch members share one)."""
    mapping = _brief_mapping(satellite_json, lab_json, vehicle_json, controller_json)
    profile = mapping.satellite
    intervals = exceedance_time_s((e.start_s, e.end_s) for e in profile.thrust_exceedances)
    return _MappingVerdict(mapping.feasible, tuple(r.limit for r in mapping.reasons), tuple(r.message for r in mapping.reasons),
                           mapping.satellite_limits["satellite_thrust"].ok, mapping.satellite_limits["satellite_torque"].ok,
                           profile.delta_v_m_s, min(1.0, intervals / mapping.maneuver["duration_s"]))


def _settle_time(t: np.ndarray, error_rad: np.ndarray, threshold_rad: float) -> float:
    """First time after which ``|error|`` stays within ``threshold`` (nan if it never does)."""
    outside = np.flatnonzero(np.abs(error_rad) > threshold_rad)
    if outside.size == 0:
        return float(t[0]) if t.size else math.nan
    last = outside[-1]
    return float(t[last + 1]) if last + 1 < t.size else math.nan


def emulation_metrics(reference: SatelliteReference, run: RunResult) -> dict[str, Any]:
    """The ``{"emulation": {...}}`` metrics of a finished run.

    Besides :func:`map_back` (the flown track against the plan): the mode and ``lab_forces``,
    whether the run flew the whole maneuver, the tilt limit the controller used, the mapping's
    feasibility for the run's vehicle, the satellite side (Δv, propellant, thrust saturation; in
    replay mode those of the planned maneuver), the lab energy, the twin's track and Δv, the
    identified thrust scale, ``left_flight_volume_at_s``, and the verdicts (module docstring).

    Parameters
    ----------
    reference : SatelliteReference
    run : RunResult

    Returns
    -------
    dict
    """
    satellite, lab = reference.satellite, reference.lab
    sm = reference.similarity()
    states = run.states
    report = map_back(satellite, lab, run.time_s, states[:, 0:3], states[:, 3:6], states[:, 6:10], sm)
    scenario = run.scenario
    size = report["maneuver_size_m"]
    tolerance = lab.fidelity_tolerance_percent
    report["mode"] = lab.emulation_mode
    report["lab_forces"] = lab.lab_forces if lab.emulation_mode == "in_the_loop" else None
    report["complete"] = bool(np.isnan(run.batch.status[run.index, 1]))
    tilt = getattr(scenario.controller, "tilt_max_deg", None)
    report["controller_tilt_max_deg"] = tilt
    report["tilt_limit_applied"] = tilt is not None and tilt <= lab.emulation_tilt_limit_deg + 1e-9
    mapping = _mapping_verdict(satellite.model_dump_json(), lab.model_dump_json(), scenario.vehicle.model_dump_json(),
                               reference.satellite_controller.model_dump_json())
    report["mapping_feasible"] = mapping.feasible
    report["mapping_reasons"] = list(mapping.reasons)
    report["final_position_error_m"] = report["final_error_m"]
    report["final_position_error_percent"] = 100.0 * report["final_error_m"] / size
    acc = run.batch.accumulators[run.index]
    twin = fly_satellite_twin(reference, run)
    if twin is not None:
        delta_v = float(acc[A_SAT_DELTA_V])
        saturation = float(acc[A_SAT_SATURATED_STEPS] / max(acc[A_SAT_CONTROL_STEPS], 1.0))
    else:
        delta_v, saturation = mapping.planned_delta_v_m_s, mapping.planned_saturation_fraction
    mass = satellite.mass_kg
    report["satellite_delta_v_m_s"] = delta_v
    report["satellite_propellant_kg"] = mass * (1.0 - math.exp(-delta_v / (satellite.isp_s * STANDARD_GRAVITY_M_S2)))
    report["thrust_saturation_fraction"] = saturation
    report["lab_energy_j"] = float(acc[A_ENERGY])
    memory = _memory(run)
    held = memory is not None and memory[M_HELD] > 0.5
    report["left_flight_volume_at_s"] = float(memory[M_LEFT_AT]) if held else None
    following = memory is not None and twin is not None and lab.lab_forces != "pass"
    report["identified_thrust_scale"] = float(memory[M_THRUST_SCALE]) if following else None
    report["lab_force_estimate_m_s2"] = (memory[M_FORCE_ESTIMATE:M_FORCE_ESTIMATE + 3].tolist() if following else None)

    t_orbit = sm.time_to_orbit(run.time_s)
    flown = sm.position_to_orbit(states[:, 0:3])
    plan_r = satellite.maneuver.kinematics(t_orbit, satellite.mean_motion_rad_s, satellite.maneuver_duration_s)[0]
    twin_r = plan_r if twin is None else twin.position_at(t_orbit)
    valid = np.all(np.isfinite(flown), axis=1)
    gap = np.linalg.norm(flown - twin_r, axis=1)[valid]
    report["twin_error_percent"] = 100.0 * float(gap.max()) / size if gap.size else math.nan
    report["twin_final_error_m"] = float(gap[-1]) if gap.size else math.nan
    twin_end = twin_r[-1]
    twin_plan = np.linalg.norm(twin_r - plan_r, axis=1)
    report["twin_plan_error_percent"] = 100.0 * float(twin_plan.max()) / size
    report["twin_final_plan_error_percent"] = 100.0 * float(twin_plan[-1]) / size
    report["twin_delta_v_m_s"] = delta_v if twin is None else twin.delta_v_m_s
    report["twin_saturation_fraction"] = (saturation if twin is None else
                                          twin.saturated_steps / max(len(twin.thrust_n), 1))
    report["twin_final_position_m"] = twin_end.tolist()

    reasons: list[str] = []
    # Would the satellite fly it?
    if twin is None:
        achieved = mapping.satellite_thrust_ok
        missed_why = "" if achieved else "thrust: the maneuver needs more thrust than the satellite has (replay ignores its limits)"
    else:
        achieved = report["twin_final_plan_error_percent"] <= tolerance
        why = []
        if report["twin_saturation_fraction"] > 0:
            why.append(f"thrust: its thrust saturated {100 * report['twin_saturation_fraction']:.3g} % of the control steps")
        if not mapping.satellite_torque_ok:
            why.append("torque: holding the attitude needs more torque than it has")
        if np.any(np.asarray(satellite.disturbances.force_lvlh_n) != 0.0):
            why.append(f"disturbance: {list(satellite.disturbances.force_lvlh_n)} N acts on it")
        missed_why = (f"the satellite alone (its twin) ends {report['twin_final_plan_error_percent']:.3g} % of the maneuver size "
                      f"off the plan (tolerance {tolerance:g} %): " + ("; ".join(why) if why else "its GNC does not converge"))
    report["maneuver"] = "achieved" if achieved else "missed"
    if not achieved:
        reasons.append(missed_why)
    # Did the lab reproduce the satellite?
    faithful = True
    if not report["complete"]:
        faithful = False
        reasons.append(f"the flight stopped at {run.batch.status[run.index, 1]:.4g} s, before the end of the maneuver")
    if held:
        faithful = False
        reasons.append(f"the emulation left the flight volume at {report['left_flight_volume_at_s']:.4g} s (lab) and held there; "
                       f"the twin reaches {np.round(twin_r[np.isfinite(twin_r).all(axis=1)].min(axis=0), 3).tolist()}–"
                       f"{np.round(twin_r.max(axis=0), 3).tolist()} m LVLH")
    if not report["twin_error_percent"] <= tolerance:
        faithful = False
        why = f"; the loop's satellite saturated its thrust {100 * saturation:.3g} % of the time" if saturation > 0 else ""
        reasons.append(f"the flown track deviates up to {report['twin_error_percent']:.3g} % of the maneuver size from the "
                       f"satellite's twin (tolerance {tolerance:g} %){why}")
    if twin is not None:
        # The loop's satellite must also spend what the satellite would: an oscillating loop keeps
        # its track near the twin's and burns propellant.
        scale = max(twin.delta_v_m_s, satellite.mean_motion_rad_s * size)
        report["twin_delta_v_error_percent"] = 100.0 * abs(delta_v - twin.delta_v_m_s) / scale
        if held:
            pass  # the satellite stopped with the flight: its Δv is cut short, not wrong
        elif not report["twin_delta_v_error_percent"] <= tolerance:
            faithful = False
            reasons.append(f"the loop's satellite spends Δv {delta_v:.4g} m/s, its twin {twin.delta_v_m_s:.4g} m/s: "
                           f"{report['twin_delta_v_error_percent']:.3g} % of max(twin Δv, n × size) = {scale:.3g} m/s "
                           f"(tolerance {tolerance:g} %)" + (" — forces on the quadrotor reach the satellite "
                                                            f"(lab_forces: {lab.lab_forces})" if lab.lab_forces != "reject" else ""))
    heading = _heading_check(reference, run, twin, sm, tolerance)
    report["heading"] = heading
    if heading.get("reason"):
        faithful = False
        reasons.append(heading["reason"])
    reasons.extend(f"mapping: {m}" for m in mapping.messages)
    report["fidelity"] = "faithful" if faithful else "degraded"
    report["reasons"] = reasons
    if not achieved:
        report["verdict"] = "infeasible"
        report["verdict_reason"] = missed_why
    elif not faithful:
        report["verdict"] = "degraded"
        report["verdict_reason"] = "the lab did not reproduce the satellite: " + reasons[0]
    else:
        report["verdict"] = "faithful"
        report["verdict_reason"] = (f"the satellite achieves the maneuver (its twin ends {report['twin_final_plan_error_percent']:.3g} % "
                                    f"off the plan) and the flown track stays within {report['twin_error_percent']:.3g} % of the "
                                    f"twin (tolerance {tolerance:g} %)")
    return {"emulation": report}


def _heading_check(reference: SatelliteReference, run: RunResult, twin: Twin | None, sm: SimilarityMap,
                   tolerance_percent: float) -> dict[str, Any]:
    """Whether the quadrotor's heading followed the satellite twin's through a re-acquisition.

    Judged when the flight starts more than :data:`SLEW_MIN_DEG` off the held heading: the largest
    gap between the flown heading and the twin's, as % of the slew, against the fidelity tolerance,
    and the slew times (to within 2 % of the slew) of both, in lab seconds.
    """
    if twin is None:
        return {}
    q = run.states[:, 6:10]
    valid = np.all(np.isfinite(q), axis=1)
    flown = np.unwrap(quaternion.to_euler_zyx(q[valid])[0])
    t_orbit = sm.time_to_orbit(run.time_s[valid])
    twin_yaw = twin.yaw_at(t_orbit)
    held = sm.held_yaw_rad
    slew = abs(math.atan2(math.sin(twin.yaw_rad[0] - held), math.cos(twin.yaw_rad[0] - held)))
    if math.degrees(slew) <= SLEW_MIN_DEG or flown.size == 0:
        return {"slew_deg": math.degrees(slew)}
    gap = np.abs(np.angle(np.exp(1j * (flown - twin_yaw))))
    percent = 100.0 * float(gap.max()) / slew
    to_held = lambda y: np.angle(np.exp(1j * (y - held)))  # noqa: E731
    t_lab = run.time_s[valid]
    out: dict[str, Any] = {"slew_deg": math.degrees(slew), "max_gap_deg": math.degrees(float(gap.max())),
                           "gap_percent": percent,
                           "satellite_slew_s": _settle_time(t_lab, to_held(twin_yaw), 0.02 * slew),
                           "quadrotor_slew_s": _settle_time(t_lab, to_held(flown), 0.02 * slew)}
    if percent > tolerance_percent:
        out["reason"] = (f"yaw-limited slew: the quadrotor's heading trails the satellite's by up to {out['max_gap_deg']:.3g}° "
                         f"({percent:.3g} % of the {out['slew_deg']:.3g}° re-acquisition; tolerance {tolerance_percent:g} %): "
                         f"the satellite slews in {out['satellite_slew_s']:.3g} s, the quadrotor in {out['quadrotor_slew_s']:.3g} s (lab)")
    return out
