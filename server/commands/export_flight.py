"""``quadsat export-flight SOURCE --format crazyflie|mavlink|csv --out DIR``: a flight a real quadrotor flies.

SOURCE is a stored run's (or formation's) id (with ``--server URL``) or a JSON file: a mapping request
``{satellite, lab, vehicle}`` (its emulation scenario is built and flown first) or a scenario
(flown first). The scenario's lab reference is fitted with C2 piecewise 7th-order polynomials,
checked against the safety envelope and written to DIR (see :mod:`sim_core.flight.export`):
``trajectory.csv`` (crazyflie), ``setpoints.tlog`` + ``setpoints.csv`` (mavlink), ``setpoints.csv``
(csv), and ``export.json``. Prints a JSON summary with ``pieces``, ``max_fit_error_m``,
``duration_s`` and ``bytes``.

A formation (a mapping request with ``satellites``) writes one flight per vehicle into DIR, each
file's name starting with the member's index and vehicle (``member0-os4-trajectory.csv``,
``member1-cf2-setpoints.tlog``, ``member0-os4-export.json``), each header naming it (a ``# vehicle:
member 0 (os4) …`` line; a ``STATUSTEXT`` first in a ``.tlog``, whose setpoints address MAVLink system
``member + 1``); it prints ``{"formation", "members": [each member's summary], "out"}``. A
formation stored on ``--server`` (its id) is exported the same way, from its member runs.

Exit codes: 0 written, 2 bad input (unknown format, missing file or run, invalid JSON), 1 refused by
the safety envelope (the reasons on stderr; ``--force`` writes it with a warning in its header) or
the server cannot be reached.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import urllib.error
import urllib.parse
import urllib.request
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from pydantic import ValidationError

from server.commands.common import BadInput, read_json, report_bad_input, write_json
from sim_core.errors import ParameterError
from sim_core.flight import FORMATS

if TYPE_CHECKING:
    from sim_core.flight.export import FlightExportOptions
    from sim_core.scenario import Scenario

# The flight, satellite and simulation modules are imported by the functions that use them: every
# command module is imported on each start of the command line, and these pull in numba, cflib and pymavlink.

REFUSED = 1


class Unreachable(Exception):
    """The server did not answer."""


class InvalidSource(Exception):
    """A source document that does not validate: the pydantic error and the document (to name fields without union tags)."""

    def __init__(self, error: Exception, body: Any) -> None:
        super().__init__(str(error))
        self.error, self.body = error, body


def add_export_options(p: argparse.ArgumentParser) -> None:
    """Fit and frame options shared by ``export-flight`` and ``fly``."""
    p.add_argument("--max-error", type=float, default=0.005, metavar="M",
                   help="Worst position error of the polynomial fit (m, default 0.005).")
    p.add_argument("--pieces-per-upload", type=int, default=31, metavar="N",
                   help="Polynomial pieces per Crazyflie upload (at most 31, which fill its 4 KB memory).")
    p.add_argument("--rate", type=float, default=50.0, metavar="HZ", help="MAVLink setpoint rate (default 50 Hz).")
    p.add_argument("--heading-offset", type=float, default=0.0, metavar="DEG",
                   help="Compass heading of the lab's +y axis (deg clockwise from north; default 0: lab x east, y north).")
    p.add_argument("--origin-ned", type=float, nargs=3, default=(0.0, 0.0, 0.0), metavar=("N", "E", "D"),
                   help="NED position of the lab origin in the vehicle's local frame (m).")
    p.add_argument("--force", action="store_true",
                   help="Write (fly) a flight that leaves the safety envelope, with a warning in the file header.")
    p.add_argument("--lab", metavar="LAB.json",
                   help="Lab limits to check against (a LabSpec: volume, max speed, tilt limit, time budget); "
                        "default the emulation's own lab, else the default lab.")
    p.add_argument("--controller", default="pd", help="Controller that flies a mapping request first (default pd).")
    p.add_argument("--no-fly", action="store_true", help="Do not simulate a JSON source first (no tracking report).")
    p.add_argument("--server", metavar="URL", help="quadsat server holding the run SOURCE names (e.g. http://127.0.0.1:8000).")
    p.add_argument("--token", help="API token of --server (default: $QUADSAT_API_TOKEN).")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("export-flight", help="Export a run or mapping as a real flight: Crazyflie polynomials or MAVLink setpoints.",
                       description=__doc__.split("\n\n")[1], formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("source", help="Run id (with --server) or a mapping request / scenario JSON file ('-' for stdin).")
    p.add_argument("--format", required=True, choices=FORMATS, help="crazyflie, mavlink or csv.")
    p.add_argument("--out", required=True, metavar="DIR", help="Folder to write into (created).")
    add_export_options(p)
    p.set_defaults(func=run)


def options_from(args: argparse.Namespace) -> FlightExportOptions:
    """The export options of the command line (raises ``ValidationError`` naming the option)."""
    from sim_core.flight.export import FlightExportOptions

    lab = None
    if args.lab:
        lab = read_json(args.lab)
        if not isinstance(lab, dict):
            raise BadInput(f"--lab {args.lab}: must hold a JSON object (a lab specification)")
    return FlightExportOptions(max_error_m=args.max_error, pieces_per_upload=args.pieces_per_upload, rate_hz=args.rate,
                               heading_offset_deg=args.heading_offset, origin_ned_m=tuple(args.origin_ned),
                               force=args.force, lab=lab)


def fetch_run(server: str, run_id: str, token: str | None) -> dict[str, Any]:
    """``GET /api/runs/{id}`` of a quadsat server; :class:`BadInput` for an unknown run, :class:`Unreachable` otherwise."""
    url = f"{server.rstrip('/')}/api/runs/{urllib.parse.quote(run_id, safe='')}"
    request = urllib.request.Request(url, headers={"Accept": "application/json"})
    if token:
        request.add_header("Authorization", f"Bearer {token}")
    try:
        with urllib.request.urlopen(request, timeout=30) as response:
            return json.loads(response.read())
    except urllib.error.HTTPError as exc:
        if exc.code == 404:
            raise BadInput(f"source: no run with id {run_id!r} on {server}") from None
        if exc.code == 401:
            raise BadInput(f"--token: {server} refused the API token (HTTP 401)") from None
        raise Unreachable(f"{url}: HTTP {exc.code}") from None
    except (urllib.error.URLError, OSError, ValueError) as exc:
        raise Unreachable(f"cannot reach {server}: {getattr(exc, 'reason', exc)}") from None


def tracking_report(scenario: Scenario, flown: Any = None) -> dict[str, Any]:
    """Fly the scenario (unless ``flown`` is its run already); the worst and RMS distance between
    flown and reference positions, and its emulation verdict.

    Parameters
    ----------
    scenario : Scenario
        The scenario exported.
    flown : RunResult, optional
        Its run (e.g. a formation member's, flown with the others as one batch).

    Returns
    -------
    dict
        ``max_position_error_m``, ``rms_position_error_m``, ``diverged`` and, for an emulation,
        ``emulation`` (mode, verdict, errors).
    """
    from sim_core.simulate import simulate

    if flown is None:
        flown = simulate(scenario)
    distance = np.linalg.norm(flown.states[:, :3] - flown.reference[:, :3], axis=1)
    finite = distance[np.isfinite(distance)]
    report: dict[str, Any] = {
        "max_position_error_m": float(finite.max()) if finite.size else None,
        "rms_position_error_m": float(np.sqrt(np.mean(finite**2))) if finite.size else None,
        "diverged": bool(flown.metrics.get("diverged")),
    }
    emulation = flown.metrics.get("emulation")
    if isinstance(emulation, dict):
        report["emulation"] = {k: emulation[k] for k in ("mode", "verdict", "max_error_percent", "rms_error_m")
                               if k in emulation}
    return report


def load_source(args: argparse.Namespace, body: dict[str, Any] | None = None) -> tuple[Scenario, dict[str, Any]]:
    """The scenario SOURCE names and what is known about its flight (run id, simulated tracking).

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line.
    body : dict, optional
        The run ``--server`` already answered for SOURCE (else it is fetched).

    Returns
    -------
    scenario : Scenario
    info : dict
    """
    from sim_core.scenario import load_scenario

    token = args.token or os.environ.get("QUADSAT_API_TOKEN")
    if args.server:
        if body is None:
            body = fetch_run(args.server, args.source, token)
        scenario = load_scenario(body["scenario"])
        metrics = body.get("metrics") or {}
        info: dict[str, Any] = {"run_id": args.source, "server": args.server}
        if isinstance(metrics.get("max_error_m"), dict):
            info["run_max_error_m"] = metrics["max_error_m"]
        if isinstance(metrics.get("emulation"), dict):
            info["emulation"] = {k: metrics["emulation"][k] for k in ("mode", "verdict", "max_error_percent")
                                 if k in metrics["emulation"]}
        return scenario, info
    if args.source != "-" and not Path(args.source).is_file():
        raise BadInput(f"source: no file {args.source!r} (a run id needs --server URL)")
    data = read_json(args.source)
    if not isinstance(data, dict):
        raise BadInput(f"{args.source}: must hold a JSON object (a mapping request or a scenario)")
    try:
        return _scenario_of(args, data)
    except (ValidationError, ParameterError) as exc:
        raise InvalidSource(exc, data) from None


def _scenario_of(args: argparse.Namespace, data: dict[str, Any]) -> tuple[Scenario, dict[str, Any]]:
    """The scenario of a mapping request or scenario document, flown unless ``--no-fly``."""
    from sim_core.satellite.emulation import emulation_scenario
    from sim_core.satellite.request import MappingRequest
    from sim_core.scenario import load_scenario

    if "satellite" in data and "reference" not in data:
        request = MappingRequest.model_validate(data)
        scenario = emulation_scenario(request, controller=args.controller)
        info = {"source": "mapping request", "emulation_mode": request.lab.emulation_mode}
        if request.lab.emulation_mode == "in_the_loop":
            info["note"] = ("the export is the planned lab trajectory (what replay mode tracks); the satellite's "
                            "in-the-loop GNC does not run on the vehicle")
    else:
        scenario = load_scenario(data)
        info = {"source": "scenario"}
    if not args.no_fly:
        info["simulated_tracking"] = tracking_report(scenario)
    return scenario, info


def formation_source(args: argparse.Namespace) -> Any:
    """The formation request SOURCE holds, or None for any other source (a run id, a single request, a scenario)."""
    from sim_core.satellite.request import MappingRequest

    if args.server or args.source == "-" or not Path(args.source).is_file():
        return None
    data = read_json(args.source)
    if not (isinstance(data, dict) and "satellites" in data and "reference" not in data):
        return None
    try:
        request = MappingRequest.model_validate(data)
    except ValidationError as exc:
        raise InvalidSource(exc, data) from None
    return request if request.is_formation else None


def export_formation(args: argparse.Namespace, request: Any, options: FlightExportOptions) -> dict[str, Any]:
    """Export every member of a formation into ``args.out``, one flight per vehicle.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line (``--format``, ``--out``, ``--controller``, ``--no-fly``).
    request : MappingRequest
        The formation request.
    options : FlightExportOptions
        Fit and frame options, the same for every member.

    Returns
    -------
    dict
        ``{"formation", "out", "members": [each member's export summary with its simulated tracking]}``.

    Raises
    ------
    MemberRefused
        A member's flight leaves the safety envelope (and ``--force`` is off).
    """
    from server.formations import vehicle_name
    from sim_core.flight.envelope import EnvelopeViolation
    from sim_core.flight.export import FlightVehicle, export_flight
    from sim_core.satellite.formation import formation_scenarios
    from sim_core.simulate import simulate_batch

    try:
        scenarios = formation_scenarios(request, controller=args.controller)
    except (ValidationError, ParameterError) as exc:
        raise InvalidSource(exc, None) from None
    runs = [None] * len(scenarios) if args.no_fly else list(simulate_batch(scenarios))  # the members as one batch
    name = " + ".join(s.name for s in request.satellites)
    members = []
    for index, (model, scenario, flown) in enumerate(zip(request.member_vehicles(), scenarios, runs)):
        vehicle = FlightVehicle(index, vehicle_name(model), name)
        try:
            export = export_flight(scenario, args.format, args.out, options, vehicle)
        except EnvelopeViolation as exc:
            raise MemberRefused(index, vehicle.vehicle, exc) from None
        summary = dict(export.summary)
        if flown is not None:
            summary["simulated_tracking"] = tracking_report(scenario, flown)
        members.append(summary)
    out: dict[str, Any] = {"formation": name, "source": "formation request", "out": str(Path(args.out).resolve()),
                           "emulation_mode": request.lab.emulation_mode, "members": members}
    if request.lab.emulation_mode == "in_the_loop":
        out["note"] = ("each export is its member's planned lab trajectory (what replay mode tracks); the "
                       "satellites' in-the-loop GNC does not run on the vehicles")
    return out


def export_stored_formation(args: argparse.Namespace, body: dict[str, Any], options: FlightExportOptions) -> dict[str, Any]:
    """Export every member of a formation stored on ``--server`` (``GET /api/runs/{id}`` answered a formation).

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line (``--server``, ``--token``, ``--format``, ``--out``).
    body : dict
        The formation as the server answered it (``kind: "formation"``, ``members``).
    options : FlightExportOptions
        Fit and frame options, the same for every member.

    Returns
    -------
    dict
        ``{"formation", "formation_id", "server", "out", "members": [each member's export summary
        with its ``run_id``]}``.

    Raises
    ------
    MemberRefused
        A member's flight leaves the safety envelope (and ``--force`` is off).
    """
    from sim_core.flight.envelope import EnvelopeViolation
    from sim_core.flight.export import FlightVehicle, export_flight
    from sim_core.scenario import load_scenario

    token = args.token or os.environ.get("QUADSAT_API_TOKEN")
    members = []
    for member in body["members"]:
        run = fetch_run(args.server, member["run_id"], token)
        vehicle = FlightVehicle(int(member["index"]), str(member["vehicle"]), str(body["name"]))
        try:
            export = export_flight(load_scenario(run["scenario"]), args.format, args.out, options, vehicle)
        except EnvelopeViolation as exc:
            raise MemberRefused(vehicle.member, vehicle.vehicle, exc) from None
        summary = {**export.summary, "run_id": member["run_id"]}
        emulation = (run.get("metrics") or {}).get("emulation")
        if isinstance(emulation, dict):
            summary["emulation"] = {k: emulation[k] for k in ("mode", "verdict", "max_error_percent") if k in emulation}
        members.append(summary)
    return {"formation": body["name"], "formation_id": body["id"], "server": args.server,
            "out": str(Path(args.out).resolve()), "members": members}


class MemberRefused(Exception):
    """A formation member's flight leaves the safety envelope."""

    def __init__(self, member: int, vehicle: str, violation: Exception) -> None:
        super().__init__(f"member {member} ({vehicle})")
        self.member, self.vehicle, self.violation = member, vehicle, violation


def _refused(report: Any, who: str = "") -> int:
    print(f"refused: the flight{who} leaves the safety envelope:", file=sys.stderr)
    for check in report.violations:
        print(f"  {check.name}: {check.reason}", file=sys.stderr)
    print("(--force writes it anyway, with these warnings in the file header)", file=sys.stderr)
    return REFUSED


def run(args: argparse.Namespace) -> int:
    from sim_core.flight.envelope import EnvelopeViolation
    from sim_core.flight.export import export_flight

    try:
        options = options_from(args)
        formation = formation_source(args)
        stored = None
        if formation is None and args.server:
            stored = fetch_run(args.server, args.source, args.token or os.environ.get("QUADSAT_API_TOKEN"))
        if formation is not None or (stored is not None and stored.get("kind") == "formation"):
            written = (export_formation(args, formation, options) if formation is not None
                       else export_stored_formation(args, stored, options))
            for member in written["members"]:
                for warning in member["warnings"]:
                    print(f"warning: member {member['member']}: {warning}", file=sys.stderr)
            write_json(written, None)
            return 0
        scenario, info = load_source(args, stored)
        export = export_flight(scenario, args.format, args.out, options)
    except InvalidSource as exc:
        return report_bad_input(exc.error, exc.body)
    except (BadInput, ValidationError, ParameterError) as exc:
        return report_bad_input(exc)
    except Unreachable as exc:
        print(f"error: {exc}", file=sys.stderr)
        return REFUSED
    except EnvelopeViolation as exc:
        return _refused(exc.report)
    except MemberRefused as exc:
        return _refused(exc.violation.report, f" of member {exc.member} ({exc.vehicle})")
    except OSError as exc:
        return report_bad_input(ParameterError("out", f"cannot write there: {exc.strerror}"))
    for warning in export.summary["warnings"]:
        print(f"warning: {warning}", file=sys.stderr)
    write_json({**export.summary, "out": str(Path(args.out).resolve()), **info}, None)
    return 0
