"""The flight export's safety fixes: options named at the edge, infeasible emulations flagged, envelope messages
quoting the trajectory's own values, ASCII status text, the fit's bound, and the upload boundary in the envelope."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil

from sim_core.flight import crazyflie, mavlink
from sim_core.flight.export import FlightExportOptions, check_fit, export_flight, fit_scenario
from sim_core.flight.piecewise import PiecewisePolynomial, with_transitions
from sim_core.satellite.emulation import emulation_scenario
from sim_core.satellite.specification import LabSpec
from sim_core.scenario import load_scenario

EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "satellite"


def circle(radius: float = 3.0, period: float = 20.0, duration: float = 20.0):
    return load_scenario({"reference": {"type": "circle", "radius_m": radius, "period_s": period,
                                        "center_m": [0, 0, 1.5]}, "controller": {"type": "lqr"},
                          "duration_s": duration})


@pytest.mark.parametrize("pieces", ["40", "0"])
def test_fly_dry_run_names_a_bad_pieces_per_upload(pieces, tmp_path, capsys):
    from server.cli import main

    scenario = circle(1.0, 10.0, 10.0)
    export_flight(scenario, "crazyflie", tmp_path)
    assert main(["fly", "crazyflie", str(tmp_path), "--uri", "radio://0/80/2M/E7E7E7E7E7", "--dry-run",
                 "--pieces-per-upload", pieces]) == 2
    err = capsys.readouterr().err
    assert "--pieces-per-upload" in err and "Traceback" not in err


def test_an_infeasible_emulation_exports_with_a_warning_everywhere(tmp_path, capsys):
    from server.cli import main

    path = EXAMPLES / "v_bar_approach_6u_weak_thrusters.json"
    data = json.loads(path.read_text())
    data["lab"]["emulation_mode"] = "replay"
    export = export_flight(emulation_scenario(data), "mavlink", tmp_path)
    warnings = export.summary["warnings"]
    assert any("infeasible" in w and "satellite_thrust" in w for w in warnings)
    assert export.summary["forced"] is False  # not outside the safety envelope
    assert json.loads((tmp_path / "export.json").read_text())["warnings"] == warnings
    assert "# WARNING: the emulation is infeasible" in (tmp_path / "setpoints.csv").read_text()
    log = mavutil.mavlink_connection(str(tmp_path / "setpoints.tlog"))
    text = log.recv_match(type="STATUSTEXT").text
    assert text.startswith("WARNING: the emulation is infeasible")
    # fly refuses such a file unless --force, naming why
    assert main(["fly", "mavlink", str(tmp_path), "--connection", "udp:127.0.0.1:1", "--dry-run"]) == 1
    assert "infeasible" in capsys.readouterr().err
    # and the feasible example exports without one
    ok = export_flight(emulation_scenario(json.loads((EXAMPLES / "v_bar_approach_6u.json").read_text())), "csv",
                       tmp_path / "ok")
    assert ok.summary["warnings"] == []


def test_envelope_quotes_the_trajectorys_own_value_and_the_transitions_separately():
    scenario = circle(3.0, 20.0, 20.0)
    fit = fit_scenario(scenario)
    lab = LabSpec(volume_min_m=(-2.0, -2.0, 0.3), volume_max_m=(2.0, 2.0, 3.0), flight_time_budget_s=100)
    report = check_fit(fit, scenario, lab)
    t = np.linspace(fit.polynomial.start_s, fit.polynomial.end_s, 20001)
    own_lowest_y = float(fit.polynomial.evaluate(t)[:, 1].min())
    flight, _ = with_transitions(fit.polynomial)
    tf = np.linspace(flight.start_s, flight.end_s, 40001)
    flown_lowest_y = float(flight.evaluate(tf)[:, 1].min())
    check = next(c for c in report.checks if c.name == "volume.y.min")
    assert not check.ok
    assert f"lowest y {own_lowest_y:.4g} m" in check.reason  # about −3 m: the circle's own
    if abs(flown_lowest_y - own_lowest_y) > 1e-3:
        assert f"{flown_lowest_y:.4g} m" in check.reason and "transitions" in check.reason
    print(check.reason)


def test_statustext_is_ascii_with_units_spelled_out(tmp_path):
    sp = mavlink.setpoints(fit_scenario(circle(0.5, 10.0, 2.0)).polynomial, 50.0)
    mavlink.write_tlog(sp, tmp_path / "w.tlog", ["peak acceleration 3.2 m/s² must be at most 2 m/s²"], start_unix_s=1.7e9)
    log = mavutil.mavlink_connection(str(tmp_path / "w.tlog"))
    texts = []
    while (msg := log.recv_match(type="STATUSTEXT")) is not None:
        texts.append(msg.text)
    joined = "".join(texts)
    assert "m/s^2" in joined and "\ufffd" not in joined and joined.isascii()


def test_fit_tolerance_is_the_bound_the_errors_meet(tmp_path):
    export = export_flight(circle(1.0, 10.0, 10.0), "csv", tmp_path, FlightExportOptions(max_error_m=0.002))
    s = export.summary
    assert s["fit_tolerance_m"] == 0.002 >= s["max_fit_error_m"]
    keys = list(s)
    assert keys.index("fit_tolerance_m") < keys.index("max_fit_error_m")
    assert s["knot_tolerance_m"] <= s["fit_tolerance_m"]


def test_upload_boundary_check_flags_an_upload_shorter_than_its_successors_write():
    # 40 pieces of 0.5 s on a straight line at 1 m/s: uploads of 15 pieces fly 7.5 s each (ok) ...
    pieces = 40
    coefficients = np.zeros((pieces, 4, 8))
    for k in range(pieces):
        coefficients[k, 0, 0], coefficients[k, 0, 1] = 0.5 * k, 1.0
    slow = PiecewisePolynomial(np.full(pieces, 0.5), coefficients)
    ok = crazyflie.upload_boundary_check(crazyflie.build_uploads(slow), slow)
    assert ok.ok and ok.value == pytest.approx(7.5)
    # ... but uploads of 1 piece fly 0.5 s: the next write may not be done; the speed there is named
    bad = crazyflie.upload_boundary_check(crazyflie.build_uploads(slow, 1), slow)
    assert not bad.ok and bad.value == pytest.approx(0.5) and "1 m/s" in bad.reason


def test_crazyflie_dry_run_alternates_the_halves_and_orders_the_writes():
    poly = fit_scenario(circle(3.0, 30.0, 200.0)).polynomial
    out = crazyflie.dry_run(poly, pieces_per_upload=10)
    offsets = [u["offset"] for u in out["uploads"]]
    assert offsets[:3] == [0, crazyflie.HALF_MEMORY_BYTES, 0]
    commands = out["commands"]
    takeoff = next(i for i, c in enumerate(commands) if c.startswith("takeoff"))
    writes = [i for i, c in enumerate(commands) if c.startswith("trajectory memory write")]
    starts = [i for i, c in enumerate(commands) if c.startswith("start_trajectory")]
    assert writes[:2] == [0, 2] and writes[1] < takeoff  # two uploads before take-off
    for k in range(2, len(writes)):  # upload k is written after upload k - 1 started
        assert starts[k - 1] < writes[k] < starts[k]
    assert out["upload_boundary"]["ok"]
