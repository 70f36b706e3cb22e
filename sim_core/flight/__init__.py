"""Flight-ready export of an emulation: what a real quadrotor's flight stack flies.

Modules
-------
piecewise
    Piecewise 7th-order polynomials (x, y, z, yaw) and their C2-continuous fit of a reference.
envelope
    The safety envelope checked before an export: flight volume, speed, tilt, vehicle limits.
crazyflie
    The Crazyflie high-level commander's polynomial table (CSV) and its upload built with cflib.
mavlink
    ``SET_POSITION_TARGET_LOCAL_NED`` setpoints for PX4 / ArduPilot offboard flight, lab → NED,
    written as a telemetry log (.tlog, pymavlink) and as CSV.
export
    ``export_flight(scenario, format, out_dir)``: the fit, the envelope and the files, with a summary.

This package is a pure library: it imports nothing from the web layer, and nothing here, so
:mod:`sim_core.trajectories` can use :mod:`sim_core.flight.piecewise` without import cycles.
"""

FORMATS: tuple[str, ...] = ("crazyflie", "mavlink", "csv")
"""Export formats: the Crazyflie polynomial table, MAVLink setpoints (.tlog and CSV), setpoints as CSV."""
