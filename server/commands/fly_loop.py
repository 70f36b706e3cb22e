"""``quadsat fly-loop SPEC --link mavlink --connection URL | --link crazyflie --uri URI``: the satellite in the loop on a real quadrotor.

SPEC is a mapping request ``{satellite, lab, vehicle}``. The ground loop (see
:mod:`sim_core.flight.ground_loop`) connects, measures the link (round trip, pose age) and checks
that the satellite loop stays stable with that delay (refused before take-off, with the figure,
otherwise), arms, switches to offboard control, takes off, approaches the start point and then, in
real time at ``--rate``, reads the vehicle's pose, runs the satellite's compiled law and sends the
setpoint it produces (MAVLink ``SET_POSITION_TARGET_LOCAL_NED`` or Crazyflie full-state setpoints).
It lands when the pose is older than ``--max-pose-age``, the link drops, the vehicle leaves the
lab's volume (after holding at the boundary) or on Ctrl-C. ``--dry-run`` prints the plan, the
stability check and the first setpoints without a vehicle.

``--out R.json`` holds the mapping (as ``map --brief``), the ``emulation`` block as ``quadsat map --emulate``
computes it, the ``link``
block (setpoint rate achieved, latency and pose-age percentiles, messages lost), the stability
check and the events; ``--series S.csv`` the flown track as ``map --emulate --series`` writes it.

Exit codes: 0 flown to the end, 1 refused before take-off or stopped early (the reason on stderr),
2 bad input, 130 interrupted (after landing).
"""
from __future__ import annotations

import argparse
import signal
import sys

from pydantic import ValidationError

from server.commands.common import BadInput, read_json, report_bad_input, write_json
from sim_core.errors import ParameterError

FAILED = 1
INTERRUPTED = 130


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("fly-loop", help="Fly the satellite in the loop on a real quadrotor (MAVLink or Crazyflie), or --dry-run it.",
                       description=__doc__.split("\n\n")[1], formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("spec", help="Mapping request JSON {satellite, lab, vehicle} ('-' for stdin).")
    p.add_argument("--link", choices=("mavlink", "crazyflie"), required=True, help="mavlink (PX4 / ArduPilot) or crazyflie (cflib).")
    p.add_argument("--connection", help="pymavlink connection, e.g. udpin:127.0.0.1:14540 (PX4 SITL's offboard port).")
    p.add_argument("--mode", default="OFFBOARD", help="MAVLink mode that follows setpoints: OFFBOARD (PX4, default) or GUIDED (ArduPilot).")
    p.add_argument("--uri", help="Crazyflie radio URI, e.g. radio://0/80/2M/E7E7E7E7E7.")
    p.add_argument("--controller", default="integral_lqr",
                   help="Controller of the plan's scenario (as map --emulate; the vehicle flies its own).")
    p.add_argument("--rate", type=float, default=50.0, metavar="HZ", help="Setpoint rate (default 50 Hz).")
    p.add_argument("--max-pose-age", type=float, default=0.25, metavar="S", help="Land when the pose is older (default 0.25 s).")
    p.add_argument("--takeoff-s", type=float, default=3.0, help="Climb to the start height (s).")
    p.add_argument("--approach-s", type=float, default=4.0, help="Go to the start point (s).")
    p.add_argument("--settle-s", type=float, default=1.0, help="Hold at the start point (s).")
    p.add_argument("--hold-s", type=float, default=1.0, help="Hold at the end or at the geofence before landing (s).")
    p.add_argument("--geofence-margin", type=float, default=0.0, metavar="M", help="Tolerance beyond the lab's volume (m).")
    p.add_argument("--no-compensation", action="store_true", help="Do not predict the pose over the measured delay.")
    p.add_argument("--vehicle-lag-ms", type=float, default=None, metavar="MS",
                   help="Replace the vehicle's acceleration response in the stability bound by a first-order lag "
                        "(default: from the vehicle's own closed-loop model, motor lag included).")
    p.add_argument("--rotor-speeds", action="store_true",
                   help="The vehicle reports rotor speeds (rad/s) in ACTUATOR_OUTPUT_STATUS, as quadsat vehicle-sim does: "
                        "model following identifies the thrust scale and observes lab forces with them.")
    p.add_argument("--min-phase-margin", type=float, default=30.0, metavar="DEG",
                   help="Refuse when the satellite loop keeps less phase margin with the delay (default 30 deg).")
    p.add_argument("--probe-s", type=float, default=1.0, help="Link measurement before take-off (s).")
    p.add_argument("--connect-timeout", type=float, default=10.0, metavar="S", help="Wait for the vehicle (s).")
    p.add_argument("--land-wait-s", type=float, default=10.0, help="Wait for the vehicle to report landed (s).")
    p.add_argument("--force", action="store_true", help="Fly although the stability check refuses.")
    p.add_argument("--heading-offset", type=float, default=0.0, metavar="DEG",
                   help="Compass heading of the lab's +y axis (deg clockwise from north; default 0: lab x east, y north).")
    p.add_argument("--origin-ned", type=float, nargs=3, default=(0.0, 0.0, 0.0), metavar=("N", "E", "D"),
                   help="NED position of the lab origin in the vehicle's local frame (m).")
    p.add_argument("--dry-run", action="store_true", help="Print the plan, the stability check and the first setpoints; connect to nothing.")
    p.add_argument("--assumed-delay-ms", type=float, default=0.0, metavar="MS", help="Link delay the dry run's stability check assumes.")
    p.add_argument("--messages", type=int, default=5, help="Setpoints the dry run prints (default 5).")
    p.add_argument("--out", metavar="R.json", help="Write the result (emulation, link, stability, events).")
    p.add_argument("--series", metavar="S.csv", help="Write the flown series (the columns of map --emulate --series).")
    p.add_argument("--quiet", action="store_true", help="No progress messages on stderr.")
    p.set_defaults(func=run)


def settings_from(args: argparse.Namespace):
    from sim_core.flight.ground_loop import LoopSettings

    return LoopSettings(rate_hz=args.rate, max_pose_age_s=args.max_pose_age, takeoff_s=args.takeoff_s,
                        approach_s=args.approach_s, settle_s=args.settle_s, hold_s=args.hold_s,
                        geofence_margin_m=args.geofence_margin, compensate_latency=not args.no_compensation,
                        vehicle_lag_s=None if args.vehicle_lag_ms is None else args.vehicle_lag_ms / 1000.0, min_phase_margin_deg=args.min_phase_margin,
                        probe_s=args.probe_s, connect_timeout_s=args.connect_timeout, land_wait_s=args.land_wait_s,
                        force=args.force)


def _link(args: argparse.Namespace):
    from sim_core.flight.mavlink import NedConvention

    if args.link == "mavlink":
        from sim_core.flight.mavlink_link import MavlinkLink

        return MavlinkLink(args.connection, mode=args.mode,
                           convention=NedConvention(args.heading_offset, tuple(args.origin_ned)),
                           rotor_speeds=args.rotor_speeds)
    from server.settings import cflib_cache_dir
    from sim_core.flight.crazyflie_link import CrazyflieLink

    return CrazyflieLink.radio(args.uri, toc_cache_dir=cflib_cache_dir())


def _mapping_brief(request, vehicle=None) -> dict:
    """The mapping as ``quadsat map --brief`` prints it (the top of ``map --emulate --out``), with the loop's vehicle response."""
    from sim_core.satellite.mapping import map_satellite

    out = map_satellite(request, samples=2, vehicle=vehicle).model_dump(mode="json")
    out.pop("trajectory", None)
    out["satellite"] = {k: v for k, v in out["satellite"].items()
                        if k not in {"time_s", "position_m", "velocity_m_s", "acceleration_m_s2", "thrust_lvlh_n",
                                     "thrust_body_n"}}
    return out


def _raise_interrupt(_signum, _frame):
    raise KeyboardInterrupt


def run(args: argparse.Namespace) -> int:
    from sim_core.flight import ground_loop
    from sim_core.satellite.request import MappingRequest

    try:
        if args.link == "mavlink" and not args.connection and not args.dry_run:
            raise BadInput("--connection: required with --link mavlink (e.g. udpin:127.0.0.1:14540)")
        if args.link == "crazyflie" and not args.uri and not args.dry_run:
            raise BadInput("--uri: required with --link crazyflie (e.g. radio://0/80/2M/E7E7E7E7E7)")
        if args.link == "mavlink" and args.mode.upper() not in ("OFFBOARD", "GUIDED"):
            raise BadInput(f"--mode: must be OFFBOARD (PX4) or GUIDED (ArduPilot), got {args.mode!r}")
        if args.messages < 0:
            raise BadInput("--messages: must be 0 or more")
        data = read_json(args.spec)
        if not isinstance(data, dict) or "satellite" not in data:
            raise BadInput(f"{args.spec}: must hold a mapping request {{satellite, lab, vehicle}}")
        request = MappingRequest.model_validate(data)
        plan = ground_loop.build_plan(request, settings_from(args), controller=args.controller)
    except (BadInput, ValidationError, ParameterError) as exc:
        return report_bad_input(exc, locals().get("data"))
    if args.dry_run:
        out = {"link": args.link, "connection": args.connection if args.link == "mavlink" else args.uri,
               **ground_loop.dry_run(plan, args.messages, args.assumed_delay_ms / 1000.0)}
        write_json(out, args.out)
        return 0
    log = (lambda m: None) if args.quiet else (lambda m: print(f"fly-loop: {m}", file=sys.stderr, flush=True))
    link = _link(args)
    previous = signal.signal(signal.SIGTERM, _raise_interrupt)  # a kill lands as Ctrl-C does
    try:
        result = ground_loop.GroundLoop(plan, link, log=log).run()
    finally:
        signal.signal(signal.SIGTERM, previous)
        try:
            link.close()
        except Exception:
            pass
    out = {**_mapping_brief(request, plan.vehicle), **ground_loop.report(plan, result)}
    if args.series and result.rows["time_s"].shape[0] >= 2:
        ground_loop.flown_run(plan, result).write_csv(args.series)
    write_json(out, args.out)
    if result.ok:
        return 0
    print(f"fly-loop: {result.outcome}: {result.reason}", file=sys.stderr)
    return INTERRUPTED if result.abort_kind == "interrupted" else FAILED
