"""``quadsat map SPEC.json [--emulate] [--controller integral_lqr] [--mode in_the_loop|replay] [--brief] [--out RESULT.json] [--series SERIES.csv]``.

SPEC.json is a mapping request ``{"satellite": {...}, "lab": {...}, "vehicle": "os4", "plant": {...}}`` (see
``sim_core.satellite.request``; ``plant`` is the quadrotor as flown, e.g. ``{"mass_scale": 1.05}``). Prints the mapping as JSON: ``feasible``, ``length_scale``,
``time_scale``, ``reasons`` and the rest of :class:`sim_core.satellite.mapping.MappingResult`.
With ``--emulate`` it also flies the emulation (satellite in the loop by default) and adds
``emulation`` (mode, ``verdict``, ``fidelity``, ``maneuver``, ``reasons``, the flown track against
the satellite's twin — ``twin_error_percent``, ``twin_final_error_m`` — and against the plan,
satellite Δv, propellant and thrust saturation, ``left_flight_volume_at_s``, attitude) and ``run``
(the run's other metrics); ``--series`` writes the simulate columns plus ``t_orbit_s, lvlh_x_m,
lvlh_y_m, lvlh_z_m, sat_thrust_x_n, sat_thrust_y_n, sat_thrust_z_n, twin_lvlh_x_m, twin_lvlh_y_m,
twin_lvlh_z_m``. The mapping's ``loop`` (the GNC's bandwidth in lab time and the stability bound)
uses the acceleration lag of ``--controller`` on the quadrotor's model.

A formation (``satellites`` given: several satellites, one quadrotor each, one shared lab) prints
:func:`sim_core.satellite.formation.map_formation` (``feasible``, ``length_scale``, ``time_scale``,
``reasons``, ``members``: each member's mapping, ``pairs``: each pair's planned range and lab
separation); ``--emulate`` flies every member as one batch and adds ``formation`` (the formation
metrics: each member's emulation block, each pair's range error and closest approach,
``formation_verdict``) and ``members_run`` (each member's run: controller, duration, rate and its
other metrics); ``--series`` writes ONE CSV, every member's rows after another's, with a leading
``member`` column (the member's index) before the single-satellite columns.
"""
from __future__ import annotations

import argparse

from pydantic import ValidationError

from server.commands.common import BadInput, read_json, report_bad_input, write_json
from sim_core.errors import ParameterError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("map", help="Map a satellite maneuver onto a quadrotor flight (dynamic similarity); optionally fly it.")
    p.add_argument("spec", help="Mapping request JSON {satellite, lab, vehicle} ('-' for stdin).")
    p.add_argument("--samples", type=int, default=201, help="Samples of the output trajectories (default 201).")
    p.add_argument("--brief", action="store_true", help="Leave the sampled trajectories out of the output.")
    p.add_argument("--emulate", action="store_true", help="Also simulate the emulation and map the flown track back to LVLH.")
    p.add_argument("--controller", default="integral_lqr", help="Controller type for --emulate (default integral_lqr, the paper's ILQR).")
    p.add_argument("--mode", choices=("in_the_loop", "replay"), default=None,
                   help="Emulation mode for --emulate, replacing the spec's lab.emulation_mode (default in_the_loop).")
    p.add_argument("--physics-rate", type=float, default=None, metavar="HZ", help="Physics rate for --emulate (default 1000).")
    p.add_argument("--series", metavar="OUT.csv", help="With --emulate: write the flown time series.")
    p.add_argument("--strict", action="store_true", help="Exit with status 1 when the mapping is infeasible.")
    p.add_argument("--out", metavar="RESULT.json", help="Also write the JSON result to this file.")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from sim_core.satellite.emulation import emulation_scenario
    from sim_core.satellite.mapping import map_satellite
    from sim_core.satellite.request import MappingRequest
    from sim_core.satellite.vehicle_loop import scenario_acceleration_response

    try:
        data = read_json(args.spec)
        if args.mode is not None and isinstance(data, dict):
            data = {**data, "lab": {**(data.get("lab") or {}), "emulation_mode": args.mode}}
        request = MappingRequest.model_validate(data)
        if args.samples < 2:
            raise ParameterError("--samples", "must be at least 2")
        if request.is_formation:
            return run_formation(args, request)
        overrides = {} if args.physics_rate is None else {"physics_rate_hz": args.physics_rate}
        try:
            scenario = emulation_scenario(request, controller=args.controller, **overrides)
        except (ValidationError, ParameterError) as exc:
            if args.emulate:
                raise
            scenario, lag = None, None  # no flight: the mapping says why (e.g. a lab flight over the limit)
            del exc
        else:
            lag = scenario_acceleration_response(scenario)
        result = map_satellite(request, samples=args.samples, vehicle=lag)
    except (BadInput, ValidationError, ParameterError) as exc:
        return report_bad_input(exc)
    out = result.model_dump(mode="json")
    if args.brief:
        out.pop("trajectory")
        out["satellite"] = {k: v for k, v in out["satellite"].items()
                            if k not in {"time_s", "position_m", "velocity_m_s", "acceleration_m_s2", "thrust_lvlh_n", "thrust_body_n"}}
    if args.emulate:
        from sim_core.simulate import simulate

        try:
            flown = simulate(scenario)
        except (ValidationError, ParameterError) as exc:
            return report_bad_input(exc)
        metrics = dict(flown.metrics)
        out["emulation"] = metrics.pop("emulation")
        out["run"] = {"controller": args.controller, "duration_s": scenario.duration_s,
                      "physics_rate_hz": scenario.physics_rate_hz, "metrics": metrics}
        if args.series:
            flown.write_csv(args.series)
    write_json(out, args.out)
    return 1 if args.strict and not result.feasible else 0


def run_formation(args: argparse.Namespace, request) -> int:
    """``quadsat map`` of a formation request (see the module docstring).

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line.
    request : MappingRequest
        A request with ``satellites`` (``request.is_formation``).

    Returns
    -------
    int
        0, 2 for bad input, 1 with ``--strict`` when the formation's mapping is infeasible.
    """
    from server.formations import mapping_document, write_member_csv
    from sim_core.satellite.formation import fly_formation, formation_scenarios, map_formation, plan_formation
    from sim_core.satellite.vehicle_loop import scenario_acceleration_response

    overrides = {} if args.physics_rate is None else {"physics_rate_hz": args.physics_rate}
    plan = None  # planned once (the members' twin tracks flown once) for the scenarios, the mapping and the flight
    try:
        try:
            plan = plan_formation(request)
            scenarios = formation_scenarios(request, controller=args.controller, plan=plan, **overrides)
        except (ValidationError, ParameterError):
            if args.emulate:
                raise
            responses = None  # no flight: the mapping says why
        else:
            responses = [scenario_acceleration_response(s) for s in scenarios]
        result = map_formation(request, samples=args.samples, responses=responses, plan=plan)
        out = mapping_document(result, brief=args.brief)
        if args.emulate:
            flown = fly_formation(request, controller=args.controller, plan=plan, **overrides)
    except (BadInput, ValidationError, ParameterError) as exc:
        return report_bad_input(exc)
    if args.emulate:
        out["formation"] = flown.metrics
        members_run = []
        for scenario, run in zip(flown.scenarios, flown.runs):
            metrics = dict(run.metrics)
            emulation = metrics.pop("emulation", None)
            members_run.append({"name": scenario.name, "controller": args.controller, "duration_s": scenario.duration_s,
                                "physics_rate_hz": scenario.physics_rate_hz, "emulation": emulation,
                                "metrics": metrics})
        out["members_run"] = members_run
        if args.series:
            write_member_csv(args.series, flown.runs)
    from server.schemas import json_safe

    write_json(json_safe(out), args.out)
    return 1 if args.strict and not result.feasible else 0
