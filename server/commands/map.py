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
