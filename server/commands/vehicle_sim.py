"""``quadsat vehicle-sim SPEC --mavlink URL``: quadsat's simulator in real time as a MAVLink vehicle (as PX4 SITL).

SPEC is a mapping request ``{satellite, lab, vehicle, disturbances}`` (the vehicle, its plant, wind,
gusts and sensor noise are those of its emulation scenario) or a scenario JSON. The vehicle starts
on the floor at ``--home`` (default: below the lab's hover centre, z = 0), sends HEARTBEAT,
LOCAL_POSITION_NED and ATTITUDE_QUATERNION, answers TIMESYNC, and takes arming, OFFBOARD,
SET_POSITION_TARGET_LOCAL_NED and LAND (see :mod:`sim_core.flight.vehicle_sim`). Try the loop with

    quadsat vehicle-sim SPEC --mavlink udpout:127.0.0.1:14540 &
    quadsat fly-loop SPEC --link mavlink --connection udpin:127.0.0.1:14540

``--link-delay-ms`` holds every message, each way, that long. Runs until Ctrl-C or ``--duration``.
"""
from __future__ import annotations

import argparse
import sys

from pydantic import ValidationError

from server.commands.common import BadInput, read_json, report_bad_input
from sim_core.errors import ParameterError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("vehicle-sim", help="Run the simulator in real time as a MAVLink vehicle (PX4-like) for fly-loop / fly mavlink.",
                       description=__doc__.split("\n\n")[1], formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("spec", help="Mapping request or scenario JSON ('-' for stdin).")
    p.add_argument("--mavlink", required=True, metavar="URL",
                   help="pymavlink connection, e.g. udpout:127.0.0.1:14540 (send to a ground station listening there).")
    p.add_argument("--controller", default="integral_lqr",
                   help="The vehicle's position controller for a mapping request (default integral_lqr, as map --emulate).")
    p.add_argument("--link-delay-ms", type=float, default=0.0, metavar="MS", help="Added delay of every message, each way (ms).")
    p.add_argument("--home", type=float, nargs=3, default=None, metavar=("X", "Y", "Z"),
                   help="Where the vehicle stands at start (lab m; z is the floor). Default: below the hover centre, z = 0.")
    p.add_argument("--telemetry-rate", type=float, default=100.0, metavar="HZ", help="Pose message rate (default 100 Hz).")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="Stop after this many seconds (default: run until Ctrl-C).")
    p.add_argument("--heading-offset", type=float, default=0.0, metavar="DEG", help="Compass heading of the lab's +y axis (deg).")
    p.add_argument("--origin-ned", type=float, nargs=3, default=(0.0, 0.0, 0.0), metavar=("N", "E", "D"),
                   help="NED position of the lab origin (m).")
    p.add_argument("--quiet", action="store_true", help="Print no events.")
    p.set_defaults(func=run)


def vehicle_scenario(data: object, controller: str):
    """The scenario of a mapping request or scenario document, and the default home (lab m)."""
    from sim_core.satellite.emulation import emulation_scenario
    from sim_core.satellite.specification import MappingRequest
    from sim_core.scenario import load_scenario

    if not isinstance(data, dict):
        raise BadInput("spec: must hold a JSON object (a mapping request or a scenario)")
    if "satellite" in data and "reference" not in data:
        request = MappingRequest.model_validate(data)
        scenario = emulation_scenario(request, controller=controller)
        centre = request.lab.centre
        return scenario, (float(centre[0]), float(centre[1]), 0.0)
    scenario = load_scenario(data)
    p = scenario.initial_state.position_m
    return scenario, (float(p[0]), float(p[1]), 0.0)


def run(args: argparse.Namespace) -> int:
    from sim_core.flight.mavlink import NedConvention
    from sim_core.flight.vehicle_sim import SoftwareVehicle

    try:
        scenario, home = vehicle_scenario(read_json(args.spec), args.controller)
        if args.duration is not None and not args.duration > 0:
            raise ParameterError("--duration", "must be positive")
        vehicle = SoftwareVehicle(scenario, args.mavlink, home_m=tuple(args.home) if args.home else home,
                                  link_delay_s=args.link_delay_ms / 1000.0, telemetry_rate_hz=args.telemetry_rate,
                                  convention=NedConvention(args.heading_offset, tuple(args.origin_ned)),
                                  log=(lambda m: None) if args.quiet else (lambda m: print(f"vehicle-sim: {m}", file=sys.stderr, flush=True)))
    except (BadInput, ValidationError, ParameterError) as exc:
        return report_bad_input(exc)
    print(f"vehicle-sim: {scenario.vehicle.preset if hasattr(scenario.vehicle, 'preset') else 'vehicle'} on {args.mavlink}, "
          f"home {[round(float(v), 3) for v in vehicle.home]} m, link delay {args.link_delay_ms:g} ms", file=sys.stderr, flush=True)
    try:
        summary = vehicle.run(duration_s=args.duration)
    except KeyboardInterrupt:
        return 0
    except OSError as exc:
        print(f"error: {args.mavlink}: {exc}", file=sys.stderr)
        return 1
    print(f"vehicle-sim: {summary['steps']} control steps ({summary['steps_late']} late)", file=sys.stderr)
    return 0
