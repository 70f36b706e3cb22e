"""Flight export through HTTP (GET /api/runs/{id}/flight) and the command line (export-flight, fly --dry-run)."""
from __future__ import annotations

import io
import json
import socket
import urllib.error
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient

from server.app import create_app
from server.cli import main
from server.settings import Settings
from sim_core.flight import crazyflie
from sim_core.flight.piecewise import with_transitions

EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "satellite"
CIRCLE = {"name": "slow circle", "controller": {"type": "pd"},
          "reference": {"type": "circle", "radius_m": 0.5, "period_s": 8.0, "center_m": [0, 0, 1.2]},
          "initial_state": {"position_m": [0.5, 0, 1.2]}, "duration_s": 4.0}
WIDE = {**CIRCLE, "name": "too wide", "reference": {**CIRCLE["reference"], "radius_m": 2.5, "period_s": 40.0},
        "initial_state": {"position_m": [2.5, 0, 1.2]}}


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    data = tmp_path_factory.mktemp("flight-api")
    settings = Settings(data_dir=data, live_view=False, workers=1, max_duration_s=120)
    with TestClient(create_app(settings)) as c:
        yield c


@pytest.fixture(scope="module")
def run_ids(client):
    ids = {}
    for scenario in (CIRCLE, WIDE):
        created = client.post("/api/runs", json=scenario)
        assert created.status_code == 201, created.text
        ids[scenario["name"]] = created.json()["id"]
    return ids


@pytest.fixture
def no_network(monkeypatch):
    """Any attempt to open a connection or a radio fails the test."""
    def refuse(*args, **kwargs):
        raise AssertionError("a dry run tried to connect")

    monkeypatch.setattr(socket.socket, "connect", refuse)
    monkeypatch.setattr(socket, "create_connection", refuse)
    import cflib.crtp
    from pymavlink import mavutil

    monkeypatch.setattr(cflib.crtp, "init_drivers", refuse)
    monkeypatch.setattr(mavutil, "mavlink_connection", refuse)


def test_route_answers_the_crazyflie_table_with_its_summary(client, run_ids):
    answer = client.get(f"/api/runs/{run_ids['slow circle']}/flight", params={"format": "crazyflie"})
    assert answer.status_code == 200, answer.text
    assert answer.headers["content-type"].startswith("text/csv")
    assert "attachment" in answer.headers["content-disposition"]
    summary = json.loads(answer.headers["x-quadsat-flight"])
    assert summary["format"] == "crazyflie" and 1 <= summary["pieces"] <= 31
    assert summary["max_fit_error_m"] <= 0.005 and summary["duration_s"] == pytest.approx(4.0)
    assert summary["bytes"] == crazyflie.PIECE_BYTES * summary["flight_pieces"]  # the fit and its transitions
    lines = answer.text.splitlines()
    assert lines[0] == crazyflie.CSV_HEADER and len(lines) == 1 + summary["pieces"]
    rows = np.array([[float(v) for v in line.split(",")] for line in lines[1:]])
    assert rows.shape == (summary["pieces"], 33) and rows[:, 0].sum() == pytest.approx(4.0)


def test_route_zips_mavlink_setpoints(client, run_ids):
    answer = client.get(f"/api/runs/{run_ids['slow circle']}/flight", params={"format": "mavlink", "rate_hz": 20})
    assert answer.status_code == 200 and answer.headers["content-type"] == "application/zip"
    archive = zipfile.ZipFile(io.BytesIO(answer.content))
    assert sorted(archive.namelist()) == ["export.json", "setpoints.csv", "setpoints.tlog"]
    summary = json.loads(archive.read("export.json"))
    assert summary["setpoints"] == summary["messages"] == 81 and summary["rate_hz"] == 20
    csv = archive.read("setpoints.csv").decode().splitlines()
    assert len([line for line in csv if not line.startswith("#")]) == 1 + 81


def test_route_refuses_bad_input_naming_it(client, run_ids):
    run_id = run_ids["slow circle"]
    unknown = client.get(f"/api/runs/{run_id}/flight", params={"format": "ulog"})
    assert unknown.status_code == 422 and unknown.json()["errors"][0]["field"] == "format"
    missing = client.get("/api/runs/0123456789abcdef/flight", params={"format": "crazyflie"})
    assert missing.status_code == 404 and "0123456789abcdef" in missing.json()["detail"]
    no_format = client.get(f"/api/runs/{run_id}/flight")
    assert no_format.status_code == 422 and no_format.json()["errors"][0]["field"] == "format"


def test_route_refuses_a_flight_outside_the_envelope_unless_forced(client, run_ids):
    url = f"/api/runs/{run_ids['too wide']}/flight"
    refused = client.get(url, params={"format": "crazyflie"})
    assert refused.status_code == 422
    fields = {e["field"] for e in refused.json()["errors"]}
    assert "envelope.volume.x.max" in fields  # the circle starts at x = 2.5 m, beyond the 2 m wall
    assert any("2.5 m must be at most 2 m" in e["message"] for e in refused.json()["errors"])
    forced = client.get(url, params={"format": "crazyflie", "force": "true"})
    assert forced.status_code == 200 and json.loads(forced.headers["x-quadsat-flight"])["forced"] is True
    assert forced.text.splitlines()[1].startswith("# WARNING: forced export outside the safety envelope")


def test_cli_exports_a_mapping_it_flies_first(tmp_path, capsys):
    out = tmp_path / "cf"
    assert main(["export-flight", str(EXAMPLES / "v_bar_approach_6u.json"), "--format", "crazyflie", "--out", str(out)]) == 0
    summary = json.loads(capsys.readouterr().out)
    for key in ("pieces", "max_fit_error_m", "duration_s", "bytes"):
        assert key in summary
    assert summary["max_fit_error_m"] <= 0.005 and summary["bytes"] == 132 * summary["flight_pieces"]
    assert summary["simulated_tracking"]["max_position_error_m"] < 0.05
    assert (out / "trajectory.csv").is_file() and (out / "export.json").is_file()


def test_cli_bad_input_exits_2_naming_it(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["export-flight", "x.json", "--format", "ulog", "--out", str(tmp_path)])
    assert exit_.value.code == 2 and "ulog" in capsys.readouterr().err
    assert main(["export-flight", str(tmp_path / "missing.json"), "--format", "csv", "--out", str(tmp_path)]) == 2
    assert "source" in capsys.readouterr().err
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"reference": {"type": "circle", "radius_m": -1}}))
    assert main(["export-flight", str(bad), "--format", "csv", "--out", str(tmp_path), "--no-fly"]) == 2
    assert "reference.radius_m" in capsys.readouterr().err
    assert main(["export-flight", str(bad), "--format", "csv", "--out", str(tmp_path), "--max-error", "0"]) == 2
    assert "max_error_m" in capsys.readouterr().err


def test_cli_refuses_outside_the_envelope_and_forces(tmp_path, capsys):
    wide = tmp_path / "wide.json"
    wide.write_text(json.dumps(WIDE))
    args = ["export-flight", str(wide), "--format", "mavlink", "--out", str(tmp_path / "out"), "--no-fly"]
    assert main(args) == 1
    err = capsys.readouterr().err
    assert "refused" in err and "volume.x.max" in err and "--force" in err
    assert main(args + ["--force"]) == 0
    assert json.loads(capsys.readouterr().out)["forced"] is True
    # fly refuses a forced export unless told again
    assert main(["fly", "mavlink", str(tmp_path / "out"), "--connection", "udp:127.0.0.1:14540", "--dry-run"]) == 1
    assert "outside the safety envelope" in capsys.readouterr().err


def test_cli_exports_a_stored_run_from_a_server(client, run_ids, tmp_path, capsys, monkeypatch):
    def urlopen(request, timeout):  # the CLI's HTTP client, answered by the test server
        path = request.full_url.split("http://quadsat.test", 1)[1]
        answer = client.get(path)
        if answer.status_code != 200:
            raise urllib.error.HTTPError(request.full_url, answer.status_code, "error", {}, None)
        return io.BytesIO(answer.content)

    monkeypatch.setattr("server.commands.export_flight.urllib.request.urlopen", urlopen)
    out = tmp_path / "run"
    code = main(["export-flight", run_ids["slow circle"], "--server", "http://quadsat.test", "--format", "csv",
                 "--out", str(out)])
    assert code == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["run_id"] == run_ids["slow circle"] and summary["setpoints"] == 201
    assert (out / "setpoints.csv").is_file() and not (out / "setpoints.tlog").exists()
    assert main(["export-flight", "feedbeef", "--server", "http://quadsat.test", "--format", "csv", "--out", str(out)]) == 2
    assert "no run with id 'feedbeef'" in capsys.readouterr().err


def test_fly_crazyflie_dry_run_prints_the_upload_without_a_radio(tmp_path, capsys, no_network):
    spec = EXAMPLES / "circumnavigation_3u.json"
    assert main(["export-flight", str(spec), "--format", "crazyflie", "--out", str(tmp_path), "--no-fly"]) == 0
    exported = json.loads(capsys.readouterr().out)
    assert main(["fly", "crazyflie", str(tmp_path), "--uri", "radio://0/80/2M/E7E7E7E7E7", "--dry-run"]) == 0
    dry = json.loads(capsys.readouterr().out)
    # the circumnavigation starts and ends moving: a lead-in from rest and a lead-out to rest are flown too
    assert dry["dry_run"] and dry["pieces"] == exported["pieces"] and dry["flight_pieces"] == exported["pieces"] + 2
    assert exported["lead_in_s"] > 0 and dry["transitions"]["lead_in_s"] == pytest.approx(exported["lead_in_s"])
    upload = dry["uploads"][0]
    assert upload["bytes"] == dry["bytes"] == exported["bytes"] == 132 * exported["flight_pieces"] and upload["fits_memory"]
    poly, _ = crazyflie.read_trajectory_csv(tmp_path / "trajectory.csv")
    flight, _ = with_transitions(poly)
    assert bytes.fromhex(upload["first_piece_hex"]) == crazyflie.build_uploads(flight)[0].data[:132]
    assert crazyflie.build_uploads(flight)[0].data[132:132 * (1 + poly.pieces)] == crazyflie.build_uploads(poly)[0].data
    assert main(["fly", "crazyflie", str(tmp_path), "--uri", "radio://0/80/2M/E7E7E7E7E7", "--dry-run",
                 "--no-transitions"]) == 0
    assert json.loads(capsys.readouterr().out)["bytes"] == 132 * poly.pieces  # the fit alone
    assert any(c.startswith("takeoff(") for c in dry["commands"]) and dry["commands"][-1] == "stop()"
    assert any(c.startswith("define_trajectory(trajectory_id=1, offset=0") for c in dry["commands"])
    # a JSON source is exported on the spot
    assert main(["fly", "crazyflie", str(spec), "--uri", "radio://0/80/2M/E7E7E7E7E7", "--dry-run"]) == 0
    assert json.loads(capsys.readouterr().out)["exported"]["pieces"] == exported["pieces"]


def test_fly_mavlink_dry_run_prints_the_first_messages_without_a_link(tmp_path, capsys, no_network):
    spec = EXAMPLES / "station_keeping_1u.json"
    assert main(["export-flight", str(spec), "--format", "mavlink", "--out", str(tmp_path), "--no-fly"]) == 0
    exported = json.loads(capsys.readouterr().out)
    assert main(["fly", "mavlink", str(tmp_path), "--connection", "udp:127.0.0.1:14540", "--dry-run",
                 "--messages", "3"]) == 0
    dry = json.loads(capsys.readouterr().out)
    assert dry["messages"] == exported["setpoints"] == 1001
    assert len(dry["first_messages"]) == 3
    assert all(m.startswith("SET_POSITION_TARGET_LOCAL_NED") for m in dry["first_messages"])
    assert "time_boot_ms : 0" in dry["first_messages"][0] and "time_boot_ms : 20" in dry["first_messages"][1]
    assert any("OFFBOARD" in step for step in dry["sequence"])


def test_cli_checks_a_plain_scenario_against_a_given_lab(tmp_path, capsys):
    long = tmp_path / "long.json"
    long.write_text(json.dumps({**CIRCLE, "duration_s": 70.0}))
    args = ["export-flight", str(long), "--format", "crazyflie", "--out", str(tmp_path / "out"), "--no-fly"]
    assert main(args) == 1  # the default lab's flight-time budget is 60 s
    assert "duration: flight time 70 s must be at most 60 s" in capsys.readouterr().err
    lab = tmp_path / "lab.json"
    lab.write_text(json.dumps({"flight_time_budget_s": 90, "volume_min_m": [-1, -1, 0.5], "volume_max_m": [1, 1, 2]}))
    assert main(args + ["--lab", str(lab)]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["envelope"]["ok"] and summary["duration_s"] == pytest.approx(70.0)
    lab.write_text(json.dumps({"flight_time_budget_s": -1}))
    assert main(args + ["--lab", str(lab)]) == 2
    assert "flight_time_budget_s" in capsys.readouterr().err
