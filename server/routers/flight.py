"""``GET /api/runs/{run_id}/flight?format=…``: a stored run's lab reference as a real flight.

``crazyflie`` answers the polynomial table ``trajectory.csv``, ``csv`` the setpoint table
``setpoints.csv``, ``mavlink`` a zip of ``setpoints.tlog``, ``setpoints.csv`` and ``export.json``
(``zip=true`` zips the other formats too). The summary (pieces, worst fit error, duration, bytes)
is in the ``X-Quadsat-Flight`` header as JSON. A flight outside the safety envelope is refused with
422 naming each limit (``envelope.<check>``) unless ``force=true``.
"""
from __future__ import annotations

import io
import json
import tempfile
import zipfile
from typing import Literal

from fastapi import APIRouter, Depends, Query, Response

from server.routers.deps import ERRORS, NOT_FOUND, AppState, RequestError, get_state, not_found
from sim_core.flight.envelope import EnvelopeViolation
from sim_core.flight.export import FlightExportOptions, export_flight
from sim_core.scenario import load_scenario

router = APIRouter(prefix="/api/runs", tags=["flight"], responses={k: ERRORS[k] for k in (401, 422)})
SUMMARY_HEADER = "X-Quadsat-Flight"
_HEADER_KEYS = ("format", "pieces", "flight_pieces", "uploads", "max_fit_error_m", "duration_s", "bytes", "forced",
                "setpoints")


@router.get("/{run_id}/flight", responses={**NOT_FOUND, 200: {
    "content": {"text/csv": {}, "application/zip": {}},
    "description": "trajectory.csv (crazyflie), setpoints.csv (csv) or a zip (mavlink, or zip=true)."}},
    summary="Export a run's lab reference for a real flight (Crazyflie polynomials, MAVLink setpoints)")
def get_flight(run_id: str,
               format: Literal["crazyflie", "mavlink", "csv"] = Query(..., description="crazyflie, mavlink or csv"),
               force: bool = Query(False, description="Write a flight outside the safety envelope, with warnings in its header."),
               zip: bool = Query(False, description="Answer a zip with every file and export.json."),
               max_error_m: float = Query(0.005, gt=0, le=0.5, description="Worst position error of the fit (m)."),
               rate_hz: float = Query(50.0, gt=0, le=1000, description="MAVLink setpoint rate (Hz)."),
               heading_offset_deg: float = Query(0.0, ge=-360, le=360,
                                                 description="Compass heading of the lab's +y axis (deg); 0: lab x east, y north."),
               state: AppState = Depends(get_state)) -> Response:
    run = state.storage.get_run(run_id)
    if run is None:
        raise not_found("run", run_id)
    scenario = load_scenario(run.scenario)
    options = FlightExportOptions(max_error_m=max_error_m, rate_hz=rate_hz, heading_offset_deg=heading_offset_deg,
                                  force=force)
    with tempfile.TemporaryDirectory(prefix="quadsat-flight-") as folder, state.run_slots:
        try:
            export = export_flight(scenario, format, folder, options)
        except EnvelopeViolation as exc:
            raise RequestError(422, "the flight leaves the safety envelope (force=true writes it with warnings)",
                               [{"field": f"envelope.{c.name}", "message": c.reason} for c in exc.report.violations]) from None
        contents = {name: path.read_bytes() for name, path in export.files.items()}
    summary = {k: export.summary[k] for k in _HEADER_KEYS if k in export.summary}
    headers = {SUMMARY_HEADER: json.dumps(summary, separators=(",", ":"))}
    single = {"crazyflie": "trajectory.csv", "csv": "setpoints.csv"}.get(format)
    if single is not None and not zip:
        headers["Content-Disposition"] = f'attachment; filename="run-{run_id}-{single}"'
        return Response(contents[single], media_type="text/csv", headers=headers)
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as archive:
        for name, data in contents.items():
            archive.writestr(name, data)
    headers["Content-Disposition"] = f'attachment; filename="run-{run_id}-flight-{format}.zip"'
    return Response(buffer.getvalue(), media_type="application/zip", headers=headers)
