"""``quadsat fly crazyflie|mavlink PATH [--dry-run]``: fly an exported flight on a real vehicle.

PATH is what ``quadsat export-flight`` wrote (its folder, ``trajectory.csv`` or ``setpoints.csv``)
or a mapping request / scenario JSON, exported on the spot with the same options.

- ``fly crazyflie PATH --uri radio://0/80/2M/E7E7E7E7E7``: uploads the polynomial pieces (built with
  cflib's ``Poly4D``), takes off, goes to the start, flies the trajectory with the high-level
  commander and lands. ``--dry-run`` prints the uploads (pieces, bytes) and the commands instead.
- ``fly mavlink PATH --connection udp:127.0.0.1:14540``: streams ``SET_POSITION_TARGET_LOCAL_NED``
  (arm, offboard, approach, stream at the export's rate, land). ``--dry-run`` prints the sequence and
  the first messages.

A file exported with ``--force`` (warnings in its header) is refused unless ``--force`` is given
here too. The dry runs need no hardware and no network.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from server.commands.common import BadInput, report_bad_input, write_json
from server.commands.export_flight import (REFUSED, InvalidSource, Unreachable, add_export_options, load_source,
                                          options_from)
from sim_core.errors import ParameterError

FILES = {"crazyflie": "trajectory.csv", "mavlink": "setpoints.csv"}
EXPORT_FORMATS = {"crazyflie": "crazyflie", "mavlink": "csv"}


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("fly", help="Fly an exported flight on a Crazyflie or a MAVLink vehicle (or --dry-run it).",
                       description=__doc__.split("\n\n")[1], formatter_class=argparse.RawDescriptionHelpFormatter)
    stacks = p.add_subparsers(dest="stack", required=True)
    cf = stacks.add_parser("crazyflie", help="Upload and fly with the Crazyflie high-level commander.")
    cf.add_argument("path", help="export-flight folder or trajectory.csv, or a mapping request / scenario JSON.")
    cf.add_argument("--uri", required=True, help="Crazyflie radio URI, e.g. radio://0/80/2M/E7E7E7E7E7.")
    cf.add_argument("--takeoff-s", type=float, default=3.0, help="Take-off duration (s).")
    cf.add_argument("--approach-s", type=float, default=4.0, help="Time to go to the start point (s).")
    cf.add_argument("--land-s", type=float, default=3.0, help="Landing duration (s).")
    mv = stacks.add_parser("mavlink", help="Stream offboard setpoints to PX4 / ArduPilot.")
    mv.add_argument("path", help="export-flight folder or setpoints.csv, or a mapping request / scenario JSON.")
    mv.add_argument("--connection", required=True, help="pymavlink connection, e.g. udp:127.0.0.1:14540.")
    mv.add_argument("--mode", default="OFFBOARD", help="Mode that follows setpoints: OFFBOARD (PX4, default) or GUIDED (ArduPilot).")
    mv.add_argument("--approach-s", type=float, default=5.0, help="Time to climb to the first setpoint (s).")
    mv.add_argument("--messages", type=int, default=5, help="Messages the dry run prints (default 5).")
    for q in (cf, mv):
        q.add_argument("--dry-run", action="store_true", help="Print what would be sent; connect to nothing.")
        q.add_argument("--no-transitions", action="store_true",
                       help="Fly no lead-in from rest / lead-out to rest around a flight that starts or ends moving.")
        add_export_options(q)
        q.set_defaults(func=run)


def _exported_file(args: argparse.Namespace, workdir: Path) -> tuple[Path, dict[str, Any]]:
    """The exported file to fly, exporting a JSON source (or a run) into ``workdir`` first."""
    path = Path(args.path)
    if args.server:  # PATH is a run id
        return _export(args, args.path, workdir)
    if path.is_dir():
        path = path / FILES[args.stack]
        if not path.is_file():
            raise BadInput(f"path: {args.path} has no {FILES[args.stack]} (export it with --format {EXPORT_FORMATS[args.stack]})")
        return path, {}
    if not path.is_file():
        raise BadInput(f"path: no file or folder {args.path!r}")
    if path.suffix.lower() != ".json":
        return path, {}
    return _export(args, args.path, workdir)


def _export(args: argparse.Namespace, source: str, workdir: Path) -> tuple[Path, dict[str, Any]]:
    """Export ``source`` (a JSON file, or a run id with ``--server``) into ``workdir``."""
    from sim_core.flight.export import export_flight

    args.source, args.no_fly = source, True
    scenario, _ = load_source(args)
    export = export_flight(scenario, EXPORT_FORMATS[args.stack], workdir, options_from(args))
    return export.files[FILES[args.stack]], {"exported": {k: export.summary[k] for k in
                                                          ("pieces", "max_fit_error_m", "duration_s", "bytes")}}


def run(args: argparse.Namespace) -> int:
    from server.settings import cflib_cache_dir
    from sim_core.flight import crazyflie, mavlink
    from sim_core.flight.envelope import EnvelopeViolation

    if not 1 <= args.pieces_per_upload <= crazyflie.PIECES_PER_UPLOAD:
        return report_bad_input(BadInput(f"--pieces-per-upload: must be 1 to {crazyflie.PIECES_PER_UPLOAD} "
                                         f"(31 pieces fill the 4 KB trajectory memory), got {args.pieces_per_upload}"))
    with tempfile.TemporaryDirectory(prefix="quadsat-fly-") as workdir:
        try:
            path, info = _exported_file(args, Path(workdir))
            if args.stack == "crazyflie":
                polynomial, warnings = crazyflie.read_trajectory_csv(path)
            else:
                setpoints, warnings = mavlink.read_csv(path)
        except InvalidSource as exc:
            return report_bad_input(exc.error, exc.body)
        except (BadInput, ValidationError, ParameterError) as exc:
            return report_bad_input(exc)
        except ValueError as exc:  # not an exported file
            return report_bad_input(BadInput(f"path: {exc}"))
        except EnvelopeViolation as exc:
            print(f"refused: the flight leaves the safety envelope: {exc}", file=sys.stderr)
            return REFUSED
        except Unreachable as exc:
            print(f"error: {exc}", file=sys.stderr)
            return REFUSED
    if warnings and not args.force:
        print(f"refused: {path} was exported with warnings (outside the safety envelope, or an infeasible emulation):",
              file=sys.stderr)
        for w in warnings:
            print(f"  {w}", file=sys.stderr)
        print("(--force flies it anyway)", file=sys.stderr)
        return REFUSED
    if args.stack == "crazyflie":
        plan = crazyflie.FlightPlan(takeoff_s=args.takeoff_s, approach_s=args.approach_s, land_s=args.land_s)
        if args.dry_run:
            write_json({"uri": args.uri, "dry_run": True, "pieces": polynomial.pieces,
                        "duration_s": polynomial.duration_s, "warnings": warnings, **info,
                        **crazyflie.dry_run(polynomial, args.pieces_per_upload, plan, not args.no_transitions)}, None)
            return 0
        try:
            crazyflie.fly(args.uri, polynomial, args.pieces_per_upload, plan, not args.no_transitions,
                          toc_cache_dir=cflib_cache_dir())
        except Exception as exc:  # radio, firmware or upload failures: say what happened, no traceback
            print(f"error: flight on {args.uri} failed: {exc}", file=sys.stderr)
            return 1
        return 0
    if args.dry_run:
        write_json({"connection": args.connection, "dry_run": True, "mode": args.mode, **info,
                    **mavlink.dry_run(setpoints, args.messages, warnings, transitions=not args.no_transitions)}, None)
        return 0
    try:
        mavlink.fly(args.connection, setpoints, mode=args.mode, approach_s=args.approach_s,
                    transitions=not args.no_transitions)
    except Exception as exc:  # link or vehicle failures: say what happened, no traceback
        print(f"error: flight on {args.connection} failed: {exc}", file=sys.stderr)
        return 1
    return 0
