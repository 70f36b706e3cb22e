"""``export_flight(scenario, format, out_dir)``: a scenario's lab reference as files a flight stack flies.

One fit serves every format: the scenario's reference (for an emulation, the satellite's maneuver
scaled into the lab, with its held yaw) is fitted with C2-continuous piecewise 7th-order
polynomials (:func:`sim_core.flight.piecewise.fit_piecewise`), the fit is checked against the
safety envelope (:func:`sim_core.flight.envelope.check_envelope`) and then written:

- ``crazyflie``: ``trajectory.csv``, the Crazyflie polynomial table;
- ``mavlink``: ``setpoints.tlog`` (``SET_POSITION_TARGET_LOCAL_NED``, pymavlink) and ``setpoints.csv``;
- ``csv``: ``setpoints.csv`` alone (the setpoints as a table, lab and NED columns).

Every export also writes ``export.json``, the summary (pieces, worst fit error, duration, bytes,
envelope checks, frame convention, warnings).
"""
from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from sim_core.errors import ParameterError
from sim_core.flight import FORMATS, crazyflie, mavlink
from sim_core.flight.envelope import EnvelopeCheck, EnvelopeReport, EnvelopeViolation, check_envelope
from sim_core.flight.piecewise import FitError, FitResult, fit_piecewise, with_transitions
from sim_core.satellite.mapping import map_satellite
from sim_core.satellite.request import MappingRequest
from sim_core.satellite.specification import LabSpec

if TYPE_CHECKING:
    from sim_core.scenario import Scenario

FlightFormat = Literal["crazyflie", "mavlink", "csv"]
ENVELOPE_RATE_HZ = 1000.0
Vector3 = tuple[float, float, float]


class FlightExportOptions(BaseModel):
    """How to fit, check and write an exported flight."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    max_error_m: float = Field(0.005, gt=0, le=0.5, description="Worst position error of the polynomial fit (m).")
    pieces_per_upload: int = Field(crazyflie.PIECES_PER_UPLOAD, ge=1, le=crazyflie.PIECES_PER_UPLOAD,
                                   description="Polynomial pieces per Crazyflie upload (31 fill its 4 KB memory).")
    rate_hz: float = Field(50.0, gt=0, le=1000, description="MAVLink setpoint rate (Hz).")
    heading_offset_deg: float = Field(0.0, ge=-360, le=360,
                                      description="Compass heading of the lab's +y axis (deg, clockwise from north); 0: lab x east, y north.")
    origin_ned_m: Vector3 = Field((0.0, 0.0, 0.0), description="NED position of the lab origin in the vehicle's local frame (m).")
    force: bool = Field(False, description="Write an export that leaves the safety envelope, with a warning in its header.")
    lab: LabSpec | None = Field(None, description="Lab limits to check against (default: the emulation's lab, else LabSpec()).")
    start_unix_s: float | None = Field(None, ge=0, le=1e10, description="Log time of the first setpoint in the .tlog (default: now).")

    def convention(self) -> mavlink.NedConvention:
        """The lab → local NED convention of these options (:attr:`heading_offset_deg`, :attr:`origin_ned_m`).

        Returns
        -------
        mavlink.NedConvention
        """
        return mavlink.NedConvention(self.heading_offset_deg, tuple(self.origin_ned_m))


@dataclasses.dataclass(frozen=True)
class FlightVehicle:
    """Which vehicle of a formation an export is for: it names the files and stands in their headers.

    Attributes
    ----------
    member : int
        The member's index in the formation (0, 1, …).
    vehicle : str
        The member's quadrotor (its preset name).
    formation : str
        The formation's name (for the header).
    """

    member: int
    vehicle: str
    formation: str = ""

    @property
    def prefix(self) -> str:
        """File-name prefix ``member<i>-<vehicle>-`` (characters other than letters, digits, ``-`` and ``_`` become ``_``)."""
        safe = "".join(c if c.isalnum() or c in "-_" else "_" for c in self.vehicle)
        return f"member{self.member}-{safe}-"

    @property
    def system_id(self) -> int:
        """MAVLink system id the member's setpoints address: ``member + 1`` (one system per vehicle)."""
        return self.member + 1

    def note(self) -> str:
        """The header line naming the vehicle.

        Returns
        -------
        str
            ``vehicle: member <i> (<vehicle>) of formation <name>; MAVLink system <id>``.
        """
        of = f" of formation {self.formation}" if self.formation else ""
        return f"vehicle: member {self.member} ({self.vehicle}){of}; MAVLink system {self.system_id}"


@dataclasses.dataclass(frozen=True)
class FlightExport:
    """What an export wrote and its summary (also in ``export.json``)."""

    summary: dict[str, Any]
    files: dict[str, Path]
    fit: FitResult
    envelope: EnvelopeReport


def flight_lab(scenario: Scenario, lab: LabSpec | None = None) -> LabSpec:
    """The lab a flight is checked against: ``lab``, else the emulation's own, else the default lab.

    Parameters
    ----------
    scenario : Scenario
        The scenario exported; a satellite emulation's reference carries its lab.
    lab : LabSpec, optional
        Lab given explicitly (e.g. ``FlightExportOptions.lab``); wins when set.

    Returns
    -------
    LabSpec
    """
    if lab is not None:
        return lab
    own = getattr(scenario.reference, "lab", None)
    return own if isinstance(own, LabSpec) else LabSpec()


def fit_scenario(scenario: Scenario, options: FlightExportOptions | None = None) -> FitResult:
    """Fit the scenario's reference over its whole duration.

    Two pieces are kept free for the transitions from and to rest that ``quadsat fly`` adds.

    Parameters
    ----------
    scenario : Scenario
        Its reference over ``[0, duration_s]`` (lab frame, z up; m, rad) is fitted.
    options : FlightExportOptions, optional
        Fit tolerance ``max_error_m`` and ``pieces_per_upload``; the defaults when None.

    Returns
    -------
    FitResult
        The piecewise polynomial and its fit errors (evaluated as a Crazyflie does, in float32).

    Raises
    ------
    ParameterError
        ``reference``: no fit within the tolerance (e.g. a step).
    """
    options = options or FlightExportOptions()
    try:
        return fit_piecewise(scenario.reference.sample, scenario.duration_s, max_error_m=options.max_error_m,
                             pieces_per_upload=options.pieces_per_upload, reserved_pieces=2)
    except FitError as exc:
        raise ParameterError("reference", str(exc)) from None


def check_fit(fit: FitResult, scenario: Scenario, lab: LabSpec) -> EnvelopeReport:
    """The safety envelope of what ``quadsat fly`` flies: the fit with its transitions from and to rest.

    Sampled at 1 kHz; the flight-time budget holds the fit's own duration (the emulation).

    Parameters
    ----------
    fit : FitResult
        The fitted flight (:func:`fit_scenario`).
    scenario : Scenario
        The scenario it was fitted from; its vehicle's mass and thrust limits are checked.
    lab : LabSpec
        Flight volume, speed, tilt and flight-time limits (:func:`flight_lab`).

    Returns
    -------
    EnvelopeReport
        One check per limit of :func:`~sim_core.flight.envelope.check_envelope`: the trajectory's own
        check where the transitions do not fail it, else the transitions' value with a reason saying
        so.
    """
    vehicle = scenario.vehicle.build()
    reports = []
    for flight in (fit.polynomial, with_transitions(fit.polynomial)[0]):
        count = int(math.ceil(flight.duration_s * ENVELOPE_RATE_HZ))
        t = np.linspace(flight.start_s, flight.end_s, count + 1)
        p, v, a = (flight.evaluate(t, d)[:, :3] for d in range(3))
        reports.append(check_envelope(t, p, v, a, lab, vehicle, duration_s=fit.polynomial.duration_s,
                                      yaw_rad=flight.evaluate(t)[:, 3]))
    own, flown = reports

    def merged(mine: EnvelopeCheck, with_transitions: EnvelopeCheck) -> EnvelopeCheck:
        # the trajectory's own value is quoted as the trajectory's; a transition's, as the transition's
        if with_transitions.ok:
            return mine
        if mine.ok:
            return dataclasses.replace(with_transitions, reason=f"{with_transitions.reason} (in the transition "
                                                                "from or to rest that fly adds)")
        if abs(with_transitions.value - mine.value) <= 1e-3 * max(1.0, abs(mine.value)):
            return mine  # the same worst value (sampled a little differently): the trajectory's own
        return dataclasses.replace(mine, value=with_transitions.value, reason=(
            f"{mine.reason}; with the transitions from and to rest that fly adds: "
            f"{with_transitions.value:.4g} {with_transitions.unit}"))

    return EnvelopeReport(tuple(merged(mine, c) for c, mine in zip(flown.checks, own.checks)))


def emulation_warnings(scenario: Scenario) -> list[str]:
    """Warnings of an emulation whose mapping is infeasible (the satellite or the lab cannot fly it as planned).

    Parameters
    ----------
    scenario : Scenario

    Returns
    -------
    list of str
        Empty for a feasible mapping or a scenario that is not a satellite emulation.
    """
    reference = scenario.reference
    if getattr(reference, "type", None) != "satellite":
        return []
    mapping = map_satellite(MappingRequest(satellite=reference.satellite, lab=reference.lab, vehicle=scenario.vehicle),
                            samples=2)
    if mapping.feasible:
        return []
    limits = ", ".join(r.limit for r in mapping.reasons)
    return [f"the emulation is infeasible (limits exceeded: {limits}): the exported plan shows a satellite "
            "doing what it cannot"]


def export_flight(scenario: Scenario, format: str, out_dir: str | Path,
                  options: FlightExportOptions | None = None, vehicle: FlightVehicle | None = None) -> FlightExport:
    """Fit, check and write a scenario's flight.

    Parameters
    ----------
    scenario : Scenario
        Its reference over ``[0, duration_s]`` is the flight (lab frame, z up).
    format : {"crazyflie", "mavlink", "csv"}
    out_dir : path
        Folder to write into (created).
    options : FlightExportOptions, optional
    vehicle : FlightVehicle, optional
        A formation's member: every file's name starts with :attr:`FlightVehicle.prefix`
        (``member0-os4-trajectory.csv``), every header names it (:meth:`FlightVehicle.note`), the
        MAVLink setpoints address its system id and the summary gets ``member`` and ``vehicle``.

    Returns
    -------
    FlightExport
        ``summary`` holds ``pieces``, ``uploads``, ``max_fit_error_m``, ``duration_s``, ``bytes`` (sent
        to the vehicle: every trajectory memory write, the lead-in and lead-out ``fly crazyflie``
        adds included, or the MAVLink messages), ``files``,
        ``envelope``, ``warnings``.

    Raises
    ------
    ParameterError
        Unknown format, or a reference that cannot be fitted.
    EnvelopeViolation
        The flight leaves the safety envelope and ``options.force`` is off.
    """
    if format not in FORMATS:
        raise ParameterError("format", f"unknown flight format {format!r}; use one of {list(FORMATS)}")
    options = options or FlightExportOptions()
    fit = fit_scenario(scenario, options)
    lab = flight_lab(scenario, options.lab)
    envelope = check_fit(fit, scenario, lab)
    poly = fit.polynomial
    flight, transitions = with_transitions(poly)  # what fly adds before and after (the envelope covers it)
    uploads = crazyflie.build_uploads(flight, options.pieces_per_upload)
    if format == "crazyflie":  # the high-level commander's upload boundaries are part of that flight
        envelope = EnvelopeReport(envelope.checks + (crazyflie.upload_boundary_check(uploads, flight),))
    if not envelope.ok and not options.force:
        raise EnvelopeViolation(envelope)
    warnings = [f"forced export outside the safety envelope: {c.reason}" for c in envelope.violations]
    warnings += emulation_warnings(scenario)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files: dict[str, Path] = {}
    prefix = vehicle.prefix if vehicle is not None else ""
    notes = [vehicle.note()] if vehicle is not None else []
    summary: dict[str, Any] = {
        "format": format,
        "scenario": scenario.name,
        **({"member": vehicle.member, "vehicle": vehicle.vehicle, "mavlink_system": vehicle.system_id}
           if vehicle is not None else {}),
        "pieces": poly.pieces,
        "uploads": len(uploads),  # of the flight fly crazyflie uploads: the fit with its transitions
        "pieces_per_upload": options.pieces_per_upload,
        "fit_tolerance_m": options.max_error_m,  # the bound every evaluated (float32) sample meets
        "max_fit_error_m": fit.max_position_error_m,
        "max_fit_error_float64_m": fit.max_position_error_float64_m,
        "max_yaw_fit_error_rad": fit.max_yaw_error_rad,
        "knot_tolerance_m": fit.tolerance_m,  # what the knot search aimed for with the spare pieces (float32 rounding may exceed it)
        "fit_check_rate_hz": fit.check_rate_hz,
        "continuity": dict(zip(("position_jump_m", "velocity_jump_m_s", "acceleration_jump_m_s2", "jerk_jump_m_s3"),
                               (float(x) for x in fit.boundary_jumps))),
        "duration_s": poly.duration_s,
        "start_position_m": poly.evaluate(np.array([poly.start_s]))[0, :3].tolist(),
        **transitions,
        "envelope": envelope.to_dict(),
        "forced": bool(envelope.violations),
        "warnings": warnings,
    }
    if len(uploads) > 1:
        summary["note"] = (f"{flight.pieces} pieces (with the transitions from and to rest) do not fit one "
                           f"{crazyflie.TRAJECTORY_MEMORY_BYTES}-byte upload: split into {len(uploads)} uploads "
                           f"alternating between the memory's halves (offsets 0 and {crazyflie.HALF_MEMORY_BYTES}), "
                           "each written while the one before it flies and started as it ends (no stop)")
    if format == "crazyflie":
        files["trajectory.csv"] = out / f"{prefix}trajectory.csv"
        crazyflie.write_trajectory_csv(poly, files["trajectory.csv"], warnings, notes)
        summary["upload_bytes"] = [len(up.data) for up in uploads]
        summary["bytes"] = sum(summary["upload_bytes"])  # what fly crazyflie writes: the fit with its transitions
        summary["flight_pieces"] = flight.pieces
        summary["trajectory_memory_bytes"] = crazyflie.TRAJECTORY_MEMORY_BYTES
    else:
        sp = mavlink.setpoints(poly, options.rate_hz, options.convention())
        files["setpoints.csv"] = out / f"{prefix}setpoints.csv"
        mavlink.write_csv(sp, files["setpoints.csv"], warnings, notes)
        summary.update(rate_hz=sp.rate_hz, setpoints=sp.count, frame=sp.convention.describe())
        if format == "mavlink":
            files["setpoints.tlog"] = out / f"{prefix}setpoints.tlog"
            written = mavlink.write_tlog(sp, files["setpoints.tlog"], warnings, start_unix_s=options.start_unix_s,
                                         notes=notes, target_system=vehicle.system_id if vehicle is not None else 1)
            summary["bytes"] = written["message_bytes"]
            summary["messages"] = written["messages"]
        else:
            summary["bytes"] = files["setpoints.csv"].stat().st_size
    files["export.json"] = out / f"{prefix}export.json"
    summary["files"] = sorted(path.name for path in files.values())  # names inside out_dir (no paths: the summary travels in zips)
    files["export.json"].write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n")
    summary["file_bytes"] = {name: path.stat().st_size for name, path in files.items()}
    return FlightExport(summary, files, fit, envelope)
