"""Flight export: the polynomial fit, the Crazyflie table and upload, MAVLink setpoints, the safety envelope."""
from __future__ import annotations

import json
import math
import struct
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink import mavutil

from sim_core.errors import ParameterError
from sim_core.flight import crazyflie, mavlink
from sim_core.flight.envelope import EnvelopeViolation
from sim_core.flight.export import FlightExportOptions, export_flight
from sim_core.flight.piecewise import PiecewisePolynomial, fit_piecewise, with_transitions
from sim_core.satellite.emulation import emulation_scenario
from sim_core.satellite.specification import LabSpec
from sim_core.scenario import load_scenario

EXAMPLE_DIR = Path(__file__).resolve().parents[1] / "examples" / "satellite"
EXAMPLES = [EXAMPLE_DIR / f"{name}.json" for name in ("circumnavigation_3u", "cross_track_oscillation_3u",
                                                      "r_bar_approach_smallsat", "station_keeping_1u", "v_bar_approach_6u")]
START_UNIX_S = 1.7e9


def emulation(path: Path, mode: str = "replay"):
    data = json.loads(path.read_text())
    data.setdefault("lab", {})["emulation_mode"] = mode
    return emulation_scenario(data)


def jumps_at_knots(poly: PiecewisePolynomial) -> np.ndarray:
    """Largest jump of position, velocity, acceleration (x, y, z) between the left and right limits at every knot."""
    knots = poly.knots_s[1:-1]
    out = np.zeros(3)
    for d in range(3):
        left = np.array([poly.coefficients[k, :3, d:] @ (np.array([math.perm(j, d) for j in range(d, 8)])
                                                         * poly.durations_s[k] ** np.arange(8 - d))
                         for k in range(knots.size)]).reshape(-1, 3)
        right = poly.evaluate(knots, d)[:, :3]
        out[d] = np.abs(left - right).max() if knots.size else 0.0
    return out


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: p.stem)
def test_exported_polynomials_match_the_reference_and_are_c2(path, tmp_path):
    scenario = emulation(path)
    export = export_flight(scenario, "crazyflie", tmp_path)
    summary = export.summary
    poly, warnings = crazyflie.read_trajectory_csv(tmp_path / "trajectory.csv")
    assert warnings == [] and poly.pieces == summary["pieces"] <= 31 and summary["uploads"] == 1
    t = np.arange(0.0, scenario.duration_s + 1e-9, 0.01)  # 100 Hz
    reference = scenario.reference.sample(t)
    for flown in (poly.evaluate(t), poly.evaluate(t, float32=True)):
        error = np.linalg.norm(flown[:, :3] - reference[:, :3], axis=1)
        assert error.max() <= summary["max_fit_error_m"] * (1 + 1e-6) + 1e-12
        assert np.abs(flown[:, 3] - reference[:, 9]).max() <= summary["max_yaw_fit_error_rad"] + 1e-9
    assert summary["max_fit_error_m"] <= 0.005
    assert math.isclose(summary["duration_s"], scenario.duration_s, rel_tol=1e-12)
    jumps = jumps_at_knots(poly)
    assert jumps[0] < 1e-9 and jumps[1] < 1e-9 and jumps[2] < 1e-8, jumps
    # velocity and acceleration of the fit follow the reference's too
    v = poly.evaluate(t, 1)[:, :3]
    assert np.abs(v - reference[:, 3:6]).max() < 0.01
    # the bytes fly crazyflie writes into the trajectory memory: the fit read back with the lead-in and
    # lead-out it adds (the fit's own pieces alone were reported before)
    flight, _ = with_transitions(poly)
    uploaded = sum(len(up.data) for up in crazyflie.build_uploads(flight))
    assert summary["bytes"] == uploaded == crazyflie.PIECE_BYTES * summary["flight_pieces"]
    assert summary["bytes"] == sum(summary["upload_bytes"])
    assert json.loads((tmp_path / "export.json").read_text())["pieces"] == poly.pieces


def test_a_hard_reference_needs_many_pieces_and_is_split_into_uploads():
    # a fast figure eight for a minute at a 20 µm tolerance: more pieces than one upload holds
    scenario = load_scenario({"reference": {"type": "figure_eight", "period_s": 3.0}, "duration_s": 60.0})
    fit = fit_piecewise(scenario.reference.sample, scenario.duration_s, max_error_m=2e-5, use_spare_pieces=False)
    poly = fit.polynomial
    assert poly.pieces > 31 and fit.max_position_error_m <= 2e-5
    t = np.linspace(0.0, 60.0, 6001)
    assert np.linalg.norm(poly.evaluate(t, float32=True)[:, :3] - scenario.reference.sample(t)[:, :3], axis=1).max() \
        <= fit.max_position_error_m * (1 + 1e-6)
    assert jumps_at_knots(poly)[:3].max() < 1e-8
    uploads = crazyflie.build_uploads(poly)
    # more than one upload: each fills at most half the memory, at offsets 0 and 1980 in turn
    assert len(uploads) == math.ceil(poly.pieces / crazyflie.HALF_MEMORY_PIECES)
    assert all(up.pieces <= 15 and up.offset == (up.index % 2) * crazyflie.HALF_MEMORY_BYTES
               and up.offset + len(up.data) <= crazyflie.TRAJECTORY_MEMORY_BYTES for up in uploads)
    assert sum(up.pieces for up in uploads) == poly.pieces
    assert math.isclose(sum(up.duration_s for up in uploads), 60.0, rel_tol=1e-12)
    # consecutive uploads join: each starts where the previous ends
    for a, b in zip(uploads, uploads[1:]):
        assert math.isclose(a.start_s + a.duration_s, b.start_s, rel_tol=1e-12)


def test_the_greedy_fit_uses_few_pieces_at_the_default_tolerance():
    scenario = load_scenario({"reference": {"type": "waypoints", "points_m": [[0, 0, 1], [1, 0, 1], [1, 1, 1.5]],
                                            "speed_m_s": 0.5}, "duration_s": 8.0})
    fit = fit_piecewise(scenario.reference.sample, scenario.duration_s, use_spare_pieces=False)
    assert 0.0 < fit.max_position_error_m <= 0.005
    spare = fit_piecewise(scenario.reference.sample, scenario.duration_s)
    assert spare.polynomial.pieces <= 31 and spare.max_position_error_m <= fit.max_position_error_m


def test_a_reference_that_jumps_cannot_be_fitted():
    scenario = load_scenario({"reference": {"type": "step", "from_m": [0, 0, 1], "to_m": [1.0, 0.0, 1.0], "at_s": 1.0},
                              "duration_s": 3.0})
    with pytest.raises(ParameterError) as err:
        export_flight(scenario, "crazyflie", "/nonexistent/never-written", FlightExportOptions(max_error_m=1e-3))
    assert err.value.field == "reference"


def test_cflib_upload_packs_the_table_as_float32():
    scenario = emulation(EXAMPLES[0])
    fit = fit_piecewise(scenario.reference.sample, scenario.duration_s)
    upload = crazyflie.build_uploads(fit.polynomial)[0]
    rows = fit.polynomial.rows()
    expected = b"".join(struct.pack("<32f", *row[1:]) + struct.pack("<f", row[0]) for row in rows)
    assert upload.data == expected and len(upload.data) == 132 * fit.polynomial.pieces
    assert type(upload.trajectory[0]).__name__ == "Poly4D"


def test_mavlink_tlog_decodes_to_the_setpoints_in_ned(tmp_path):
    scenario = emulation(EXAMPLES[3])  # station keeping, yawed −20°
    export = export_flight(scenario, "mavlink", tmp_path, FlightExportOptions(start_unix_s=START_UNIX_S))
    expected = int(math.floor(scenario.duration_s * 50 + 1e-9)) + 1
    assert export.summary["setpoints"] == expected == export.summary["messages"]
    log = mavutil.mavlink_connection(str(tmp_path / "setpoints.tlog"))
    messages = []
    while (msg := log.recv_match(blocking=False)) is not None:
        messages.append(msg)
    setpoints = [m for m in messages if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"]
    assert len(setpoints) == len(messages) == expected
    t = np.array([m.time_boot_ms for m in setpoints]) / 1000.0
    assert np.allclose(np.diff(t), 0.02)
    ref = scenario.reference.sample(t)
    tol = export.summary["max_fit_error_m"] + 1e-6  # float32 fields
    ned = np.array([[m.x, m.y, m.z] for m in setpoints])
    assert np.abs(ned[:, 2] + ref[:, 2]).max() <= tol            # down = −z
    assert np.abs(ned[:, 0] - ref[:, 1]).max() <= tol            # north = lab y
    assert np.abs(ned[:, 1] - ref[:, 0]).max() <= tol            # east = lab x
    yaw = np.array([m.yaw for m in setpoints])
    assert np.allclose(yaw, math.radians(90 + 20), atol=1e-5)  # held yaw −20° (CCW from east) = heading 110°
    assert all(m.coordinate_frame == 1 and m.type_mask == 2048 for m in setpoints)
    assert log.recv_match(blocking=False) is None
    assert abs(log.timestamp - (START_UNIX_S + scenario.duration_s)) < 1e-3
    table, warnings = mavlink.read_csv(tmp_path / "setpoints.csv")
    assert warnings == [] and table.count == expected and np.allclose(table.position_ned_m, ned, atol=1e-5)


def test_heading_offset_turns_the_lab_about_the_vertical():
    poly = PiecewisePolynomial(np.array([1.0]), np.zeros((1, 4, 8)))
    poly.coefficients[0, 0, 0], poly.coefficients[0, 1, 0], poly.coefficients[0, 2, 0] = 1.0, 2.0, 3.0
    poly.coefficients[0, 0, 1] = 0.5  # moving along lab x
    east = mavlink.setpoints(poly, 10.0, mavlink.NedConvention(90.0, (10.0, 0.0, 0.0)))
    # lab +y points east, so lab +x points south
    assert np.allclose(east.position_ned_m[0], [10.0 - 1.0, 2.0, -3.0])
    assert np.allclose(east.velocity_ned_m_s[0], [-0.5, 0.0, 0.0])
    assert np.allclose(east.yaw_ned_rad, math.pi)  # lab yaw 0 (along lab x) = heading south


def test_envelope_refuses_with_the_reason_or_forces_with_a_warning(tmp_path):
    scenario = emulation(EXAMPLES[0])
    small = LabSpec(volume_min_m=(-1.0, -2.0, 0.3), volume_max_m=(1.0, 2.0, 3.0), max_speed_m_s=0.2)
    with pytest.raises(EnvelopeViolation) as err:
        export_flight(scenario, "crazyflie", tmp_path / "refused", FlightExportOptions(lab=small))
    names = {c.name for c in err.value.report.violations}
    assert {"volume.x.min", "volume.x.max", "speed"} <= names and "tilt" not in names
    assert "peak speed" in str(err.value) and not (tmp_path / "refused").exists()
    forced = export_flight(scenario, "mavlink", tmp_path / "forced", FlightExportOptions(lab=small, force=True))
    assert forced.summary["forced"] and len(forced.summary["warnings"]) == len(names)
    text = (tmp_path / "forced" / "setpoints.csv").read_text()
    assert text.startswith("# WARNING: forced export outside the safety envelope: lowest x")
    log = mavutil.mavlink_connection(str(tmp_path / "forced" / "setpoints.tlog"))
    first = log.recv_match(blocking=False)
    assert first.get_type() == "STATUSTEXT" and first.severity == 4 and "WARNING" in first.text
    export_flight(scenario, "crazyflie", tmp_path / "cf", FlightExportOptions(lab=small, force=True))
    poly, warnings = crazyflie.read_trajectory_csv(tmp_path / "cf" / "trajectory.csv")
    assert len(warnings) == len(names) and poly.pieces == forced.summary["pieces"]
    # readers that skip one header row and '#' comments read the table unchanged
    assert np.loadtxt(tmp_path / "cf" / "trajectory.csv", delimiter=",", skiprows=1, ndmin=2).shape == (poly.pieces, 33)


def test_envelope_checks_tilt_and_thrust_from_the_vehicle():
    # a fast circle: 1 m radius in 2 s needs ~9.9 m/s² sideways, far past a 10° tilt limit and the os4's climb margin
    scenario = load_scenario({"reference": {"type": "circle", "radius_m": 1.0, "period_s": 2.0, "center_m": [0, 0, 1.5]},
                              "duration_s": 4.0})
    with pytest.raises(EnvelopeViolation) as err:
        export_flight(scenario, "crazyflie", "/nonexistent/never-written")
    names = {c.name for c in err.value.report.violations}
    assert {"speed", "tilt", "horizontal_acceleration"} <= names


def test_unknown_format_is_named():
    scenario = load_scenario({"reference": {"type": "hover", "position_m": [0, 0, 1]}, "duration_s": 1.0})
    with pytest.raises(ParameterError) as err:
        export_flight(scenario, "px4-ulog", "/nonexistent/never-written")
    assert err.value.field == "format" and "px4-ulog" in err.value.reason


def test_transitions_start_and_end_at_rest_and_join_smoothly():
    scenario = emulation(EXAMPLES[0])  # a natural motion: starts and ends moving
    fit = fit_piecewise(scenario.reference.sample, scenario.duration_s)
    flight, info = with_transitions(fit.polynomial)
    assert flight.pieces == fit.polynomial.pieces + 2 and info["start_speed_m_s"] > 0.1
    assert info["lead_in_s"] >= 2.0 and flight.start_s == pytest.approx(-info["lead_in_s"])
    first = np.array([flight.start_s])
    assert np.abs(flight.evaluate(first, 1)).max() < 1e-12 and np.abs(flight.evaluate(first, 2)).max() < 1e-12
    inside_end = np.array([flight.end_s - 1e-9])
    assert np.abs(flight.evaluate(inside_end, 1)[:, :3]).max() < 1e-6
    p0, v0 = fit.polynomial.evaluate(np.array([0.0]))[0, :3], fit.polynomial.evaluate(np.array([0.0]), 1)[0, :3]
    assert np.allclose(flight.evaluate(first)[0, :3], p0 - 0.5 * info["lead_in_s"] * v0)
    assert jumps_at_knots(flight).max() < 1e-8  # the transitions join in position, velocity and acceleration
    t = np.linspace(0.0, scenario.duration_s, 3001)  # the emulation itself is unchanged
    assert np.allclose(flight.evaluate(t), fit.polynomial.evaluate(t), rtol=0, atol=1e-12)
    acceleration = np.linalg.norm(flight.evaluate(np.linspace(flight.start_s, 0.0, 500), 2)[:, :3], axis=1)
    assert acceleration.max() < 0.5
    # the same in NED for streamed setpoints
    sp = mavlink.setpoints(fit.polynomial, 50.0)
    flown, ned_info = mavlink.with_transitions(sp)
    assert flown.count == sp.count + ned_info["lead_in_setpoints"] + ned_info["lead_out_setpoints"]
    assert np.abs(flown.velocity_ned_m_s[[0, -1]]).max() < 1e-9
    k = ned_info["lead_in_setpoints"]
    assert np.array_equal(flown.position_ned_m[k:k + sp.count], sp.position_ned_m)
    step = np.abs(np.diff(flown.velocity_ned_m_s, axis=0)).max()
    assert step < 0.01  # no velocity step anywhere at 50 Hz
    assert np.allclose(flown.position_lab_m[k:k + sp.count], sp.position_lab_m)


def test_an_emulation_the_lab_cannot_fly_is_refused(tmp_path):
    scenario = emulation(EXAMPLE_DIR / "circumnavigation_3u_rushed.json")  # 30 orbit-minutes in 5 lab seconds
    with pytest.raises(EnvelopeViolation) as err:
        export_flight(scenario, "crazyflie", tmp_path)
    violations = {c.name: c for c in err.value.report.violations}
    assert {"speed", "tilt", "horizontal_acceleration"} <= set(violations)
    # the emulation itself is too fast (its own peak quoted first), and the lead-in from rest faster still
    speed = violations["speed"]
    own = float(speed.reason.split("peak speed ")[1].split(" ")[0])
    assert 2.0 < own < speed.value and "transitions" in speed.reason.split("; ")[1]
    assert "transition" in violations["volume.z.min"].reason  # reaching its speed from rest leaves the room


@settings(max_examples=12, deadline=None, derandomize=True, database=None)
@given(amplitudes=st.lists(st.floats(0.0, 1.0), min_size=3, max_size=3),
       periods=st.lists(st.floats(2.0, 20.0), min_size=3, max_size=3),
       phases=st.lists(st.floats(0.0, 6.3), min_size=3, max_size=3),
       duration=st.floats(1.0, 15.0), tolerance=st.sampled_from([1e-4, 1e-3, 5e-3]))
def test_any_smooth_reference_is_fitted_within_the_tolerance_and_c2(amplitudes, periods, phases, duration, tolerance):
    a, w, phi = np.array(amplitudes), 2 * np.pi / np.array(periods), np.array(phases)

    def sample(t):
        t = np.asarray(t, dtype=float)[:, None]
        out = np.zeros((t.shape[0], 15))
        out[:, 0:3] = a * np.sin(w * t + phi) + np.array([0.0, 0.0, 1.5])
        out[:, 3:6] = a * w * np.cos(w * t + phi)
        out[:, 6:9] = -a * w**2 * np.sin(w * t + phi)
        out[:, 9] = 0.3
        return out

    fit = fit_piecewise(sample, duration, max_error_m=tolerance, use_spare_pieces=False)
    poly = fit.polynomial
    assert fit.max_position_error_m <= tolerance
    t = np.linspace(0.0, duration, 2001)
    assert np.linalg.norm(poly.evaluate(t, float32=True)[:, :3] - sample(t)[:, :3], axis=1).max() \
        <= fit.max_position_error_m * (1 + 1e-6) + 1e-12
    assert jumps_at_knots(poly).max() < 1e-8
    assert np.allclose(poly.evaluate(np.array([0.0, duration - 1e-12]), 1)[:, :3], sample(np.array([0.0, duration]))[:, 3:6],
                       atol=1e-6)  # the ends take the reference's own velocity
    assert poly.duration_s == pytest.approx(duration, rel=1e-12)
