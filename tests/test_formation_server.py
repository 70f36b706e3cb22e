"""A formation everywhere the server takes a single satellite: ``quadsat map``, ``POST /api/mapping``,
``POST /api/runs`` (stored in a real SQLite file), the live view, the Monte Carlo (``quadsat batch``,
``POST /api/batches``) and ``quadsat export-flight``.

Each check looks at what was flown and stored: the members' runs differ from one another and equal
an independent flight of the same request; the CSV's ``member`` column holds every member with
its rows; the exported files name their vehicle. Flights are short (a small lab flight-time budget
at a lower physics rate): these tests check the plumbing, the emulation's fidelity is sim_core's.
"""
from __future__ import annotations

import csv
import io
import json
import sqlite3
import time
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient
from hypothesis import given, settings
from hypothesis import strategies as st

from server.app import create_app
from server.cli import main
from server.settings import Settings

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "satellite" / "formation_inspection.json"
SINGLE = ROOT / "examples" / "satellite" / "circumnavigation_3u.json"
PINNED_SINGLE_BRIEF = ROOT / "tests" / "data" / "map_brief_circumnavigation_3u.json"
RATE_HZ = 500.0  # physics rate of these plumbing checks (the examples fly at 1 kHz; the control rate is 500 Hz)
BUDGET_S = 8.0  # lab flight-time budget: a short flight (the inspector needs 7.7 s within its limits)


def short_formation() -> dict:
    """The inspection example with a short lab flight."""
    data = json.loads(EXAMPLE.read_text())
    data["lab"] = {**data.get("lab", {}), "flight_time_budget_s": BUDGET_S}
    return data


@pytest.fixture(scope="module")
def formation_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("formation") / "formation.json"
    path.write_text(json.dumps(short_formation()))
    return path


@pytest.fixture(scope="module")
def flown():
    """The short formation flown here, independently of the server and the CLI."""
    from sim_core.satellite.formation import fly_formation
    from sim_core.satellite.request import MappingRequest

    return fly_formation(MappingRequest.model_validate(short_formation()), controller="integral_lqr",
                         physics_rate_hz=RATE_HZ)


def test_a_single_satellite_maps_to_the_same_json_as_before(tmp_path, capsys):
    """``quadsat map --brief`` of a single-satellite example: the JSON the tree before formations printed.

    The pin is ``quadsat map examples/satellite/circumnavigation_3u.json --brief`` of main before the
    formation branches; a change to the single-satellite mapping that is meant (another branch's)
    regenerates it with that command on a tree without the formation dispatch, in a commit of its own.
    """
    out = tmp_path / "r.json"
    assert main(["map", str(SINGLE), "--brief", "--out", str(out)]) == 0
    assert json.loads(out.read_text()) == json.loads(PINNED_SINGLE_BRIEF.read_text())


# --- quadsat map -----------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def cli_flight(formation_file, tmp_path_factory):
    folder = tmp_path_factory.mktemp("cli")
    result, series = folder / "r.json", folder / "s.csv"
    code = main(["map", str(formation_file), "--emulate", "--physics-rate", str(RATE_HZ), "--out", str(result),
                 "--series", str(series)])
    assert code == 0
    return json.loads(result.read_text()), series


def test_map_of_a_formation_answers_its_mapping_without_flying(formation_file, tmp_path, capsys):
    out = tmp_path / "r.json"
    assert main(["map", str(formation_file), "--brief", "--out", str(out)]) == 0
    body = json.loads(out.read_text())
    members = len(short_formation()["satellites"])
    assert body["is_formation"] is True and len(body["members"]) == members
    assert len(body["pairs"]) == members * (members - 1) // 2
    assert "formation" not in body and "members_run" not in body
    assert all("trajectory" not in m for m in body["members"])  # --brief, as for one satellite
    # one shared map: every member's mapping has the formation's scales
    assert {m["length_scale"] for m in body["members"]} == {body["length_scale"]}
    assert {m["time_scale"] for m in body["members"]} == {body["time_scale"]}


def test_map_emulate_gives_the_formation_metrics_and_every_members_emulation(cli_flight, flown):
    body, _ = cli_flight
    members = len(flown.runs)
    assert body["formation"]["formation_verdict"] == flown.metrics["formation_verdict"]
    assert body["formation"]["closest_approach_m"] == pytest.approx(flown.metrics["closest_approach_m"], rel=1e-12)
    assert len(body["members_run"]) == members
    for index, (member, run) in enumerate(zip(body["members_run"], flown.runs)):
        assert member["emulation"]["verdict"] == run.metrics["emulation"]["verdict"], index
        assert member["physics_rate_hz"] == RATE_HZ
        assert member["metrics"]["max_error_m"] == pytest.approx(run.metrics["max_error_m"], rel=1e-12)


def test_map_series_is_one_csv_with_every_member_and_its_rows(cli_flight, flown):
    _, series = cli_flight
    with series.open() as f:
        rows = list(csv.reader(f))
    header, data = rows[0], np.array(rows[1:], dtype=float)
    assert header[0] == "member"
    columns, _ = flown.runs[0].extended_series()
    assert header[1:] == list(columns)
    member = data[:, 0].astype(int)
    assert sorted(set(member)) == list(range(len(flown.runs)))
    x = header.index("x")
    for index, run in enumerate(flown.runs):
        mine = data[member == index]
        assert len(mine) == run.valid_rows
        np.testing.assert_allclose(mine[:, x:x + 3], run.states[:, :3], rtol=1e-9, atol=1e-9)
    # the members fly different tracks
    assert not np.allclose(data[member == 0][:, x:x + 3], data[member == 1][:, x:x + 3])


# --- the API ---------------------------------------------------------------------------------------
class RecordingView:
    """Stands in for the live view: records each formation it is given."""

    def __init__(self) -> None:
        self.formations: list[tuple[str, list, str]] = []

    def publish_formation(self, formation_id, members, name) -> None:
        self.formations.append((formation_id, list(members), name))

    def publish(self, run_id, result, label=None) -> None:
        raise AssertionError("a formation is published as one")

    def stop(self) -> None:
        """The app stops its live view on shutdown."""


@pytest.fixture(scope="module")
def app_client(tmp_path_factory):
    data = tmp_path_factory.mktemp("api")
    settings = Settings(data_dir=data, live_view=False, workers=1, max_duration_s=120)
    with TestClient(create_app(settings)) as client:
        client.app.state.quadsat.live_view = RecordingView()
        yield client, data


@pytest.fixture(scope="module")
def posted(app_client):
    client, _ = app_client
    response = client.post("/api/runs", json={"formation": short_formation(), "controller": "integral_lqr",
                                              "physics_rate_hz": RATE_HZ, "name": "inspection"})
    assert response.status_code == 201, response.text
    return response.json()


def test_post_mapping_answers_a_formation(app_client):
    client, _ = app_client
    response = client.post("/api/mapping", json=short_formation())
    assert response.status_code == 200, response.text
    body = response.json()
    assert body["is_formation"] is True and len(body["members"]) == len(short_formation()["satellites"])
    single = client.post("/api/mapping", json=json.loads(SINGLE.read_text())).json()
    assert "members" not in single and "pairs" not in single


def test_post_runs_flies_the_formation_and_stores_every_member(app_client, posted, flown):
    client, data = app_client
    members = len(flown.runs)
    assert posted["kind"] == "formation" and posted["name"] == "inspection"
    assert len(posted["member_run_ids"]) == members == len(posted["members"])
    assert len(set(posted["member_run_ids"])) == members
    assert posted["formation"]["formation_verdict"] == flown.metrics["formation_verdict"]
    assert len(posted["pairs"]) == members * (members - 1) // 2 and posted["pairs"][0]["members"] == [0, 1]
    positions = []
    for index, run_id in enumerate(posted["member_run_ids"]):
        run = client.get(f"/api/runs/{run_id}").json()
        assert run["scenario"]["physics_rate_hz"] == RATE_HZ
        series = client.get(f"/api/runs/{run_id}/series").json()["series"]
        stored = np.column_stack([series["x"], series["y"], series["z"]])
        # what was stored is what the same request flies (an independent flight of it here)
        np.testing.assert_array_equal(stored, flown.runs[index].states[:, :3])
        positions.append(stored)
    assert not np.allclose(positions[0], positions[1])  # two members, two tracks
    # the formation row links them in the SQLite file itself
    with sqlite3.connect(data / "quadsat.db") as db:
        rows = db.execute("SELECT members_json FROM formations WHERE id = ?", (posted["id"],)).fetchall()
    assert [m["run_id"] for m in json.loads(rows[0][0])] == posted["member_run_ids"]


def test_reading_the_formation_back_gives_the_same(app_client, posted):
    client, _ = app_client
    again = client.get(f"/api/runs/{posted['id']}")
    assert again.status_code == 200
    assert again.json() == posted


def _clear_judge_caches() -> None:
    """Forget the mappings the judge cached (the members of earlier flights)."""
    from sim_core.satellite import judge

    for cached in ("_mapping_verdict", "_brief_mapping"):
        if hasattr(judge, cached):
            getattr(judge, cached).cache_clear()


MAPPING_SUMMARY = ("feasible", "length_scale", "time_scale", "min_separation_m", "downwash_ratio", "placement", "reasons")


def test_the_stored_mapping_summary_is_the_formations_mapping(app_client, posted):
    from sim_core.satellite.formation import map_formation
    from sim_core.satellite.request import MappingRequest

    client, data = app_client
    # an independent mapping of the same request (the route builds its summary from the plan it flew and
    # the members' mappings its flight's judge made): nothing cached from the route
    _clear_judge_caches()
    mapped = map_formation(MappingRequest.model_validate(short_formation()), samples=2).model_dump(mode="json")
    expected = {key: mapped[key] for key in MAPPING_SUMMARY}
    assert expected["placement"]["size_m"] > 0 and len(expected["placement"]["origin_lab_m"]) == 3
    assert posted["mapping"] == expected
    with sqlite3.connect(data / "quadsat.db") as db:
        (stored,) = db.execute("SELECT mapping_json FROM formations WHERE id = ?", (posted["id"],)).fetchone()
    assert json.loads(stored) == expected


def _count_twin_tracks(monkeypatch) -> list:
    """Count the members' twin tracks the formation's plan flies (once per member per plan built)."""
    from sim_core.satellite import formation

    calls = []
    original = formation.planned_twin_track_m

    def counted(*args, **kwargs):
        calls.append(args[0].name)
        return original(*args, **kwargs)

    monkeypatch.setattr(formation, "planned_twin_track_m", counted)
    return calls


def test_a_formation_run_plans_the_formation_once(app_client, monkeypatch):
    """Building the plan flies every member's twin track: the route builds it once, for the members'
    scenarios, and builds the stored mapping summary from it (it planned again after the flight)."""
    from sim_core.satellite import formation

    client, _ = app_client
    monkeypatch.setattr(client.app.state.quadsat, "live_view", None)  # the module's recording view keeps `posted`
    twins = _count_twin_tracks(monkeypatch)
    mappings = []
    original = formation.map_formation

    def counted(*args, **kwargs):
        mappings.append(kwargs.get("plan"))
        return original(*args, **kwargs)

    monkeypatch.setattr(formation, "map_formation", counted)
    response = client.post("/api/runs", json={"formation": short_formation(), "physics_rate_hz": RATE_HZ})
    assert response.status_code == 201, response.text
    satellites = [s["name"] for s in short_formation()["satellites"]]
    assert twins == satellites  # one plan: each member's twin once (twice before)
    assert len(mappings) == 1 and mappings[0] is not None  # the summary is mapped from the flown plan
    assert client.delete(f"/api/runs/{response.json()['id']}").status_code == 204


def test_a_formation_runs_summary_reuses_the_member_mappings_its_flight_was_judged_on(app_client, monkeypatch):
    """The judge maps every flown member (map_emulation, 2 samples) to check it; the stored summary
    needs the same mapping of each member and takes it from the judge's cache (it mapped them again)."""
    from sim_core.satellite import formation, judge

    client, _ = app_client
    monkeypatch.setattr(client.app.state.quadsat, "live_view", None)  # the module's recording view keeps `posted`
    _clear_judge_caches()  # nothing left from the module's earlier flights
    mapped = []
    for module in (formation, judge):
        def counted(satellite, *args, _original=module.map_emulation, **kwargs):
            mapped.append(satellite.name)
            return _original(satellite, *args, **kwargs)

        monkeypatch.setattr(module, "map_emulation", counted)
    response = client.post("/api/runs", json={"formation": short_formation(), "physics_rate_hz": RATE_HZ})
    assert response.status_code == 201, response.text
    assert sorted(mapped) == sorted(s["name"] for s in short_formation()["satellites"])  # once each (twice before)
    assert client.delete(f"/api/runs/{response.json()['id']}").status_code == 204


def test_the_judges_cached_mapping_is_a_fresh_mapping():
    from sim_core.satellite import judge
    from sim_core.satellite.formation import member_requests
    from sim_core.satellite.mapping import map_emulation
    from sim_core.satellite.request import MappingRequest

    member = member_requests(MappingRequest.model_validate(short_formation()))[1]
    cached = judge.brief_mapping(member.satellite, member.lab, member.vehicle, member.satellite_controller)
    cached.time_scale = -1.0  # a copy: changing it changes nothing cached
    again = judge.brief_mapping(member.satellite, member.lab, member.vehicle, member.satellite_controller)
    fresh = map_emulation(member.satellite, member.lab, member.quadrotor(), member.satellite_controller, samples=2)
    assert again.model_dump(mode="json") == fresh.model_dump(mode="json")


def test_post_mapping_plans_a_formation_once(app_client, monkeypatch):
    client, _ = app_client
    calls = _count_twin_tracks(monkeypatch)
    response = client.post("/api/mapping", json=short_formation())
    assert response.status_code == 200, response.text
    members = len(short_formation()["satellites"])
    assert len(calls) == members  # one plan (twice before: the members' responses, then the mapping)
    from sim_core.satellite.formation import map_formation
    from sim_core.satellite.request import MappingRequest

    alone = map_formation(MappingRequest.model_validate(short_formation()))
    assert response.json()["placement"] == alone.model_dump(mode="json")["placement"]


def test_map_plans_a_formation_once(formation_file, tmp_path, monkeypatch, capsys):
    calls = _count_twin_tracks(monkeypatch)
    assert main(["map", str(formation_file), "--brief", "--out", str(tmp_path / "r.json")]) == 0
    assert len(calls) == len(short_formation()["satellites"])  # twice before: the scenarios, then the mapping


def test_the_formation_series_has_a_member_column(app_client, posted):
    client, _ = app_client
    text = client.get(f"/api/runs/{posted['id']}/series", params={"format": "csv"}).text
    rows = list(csv.reader(io.StringIO(text)))
    member = np.array([float(r[0]) for r in rows[1:]]).astype(int)
    assert rows[0][0] == "member" and sorted(set(member)) == list(range(len(posted["members"])))
    for index, run_id in enumerate(posted["member_run_ids"]):
        assert (member == index).sum() == client.get(f"/api/runs/{run_id}").json()["series_rows"]


def test_the_live_view_gets_every_member_together(app_client, posted):
    client, _ = app_client
    view = client.app.state.quadsat.live_view
    deadline = time.monotonic() + 10
    while not view.formations and time.monotonic() < deadline:
        time.sleep(0.05)
    formation_id, members, name = view.formations[-1]
    assert formation_id == posted["id"] and name == "inspection"
    assert [run_id for run_id, _ in members] == posted["member_run_ids"]
    assert all(result.scenario.physics_rate_hz == RATE_HZ for _, result in members)


def test_a_live_view_without_formations_gets_each_member_with_its_label(posted, flown):
    from types import SimpleNamespace

    from server.routers.runs import _publish_formation

    class PlainView:
        def __init__(self) -> None:
            self.published: list[tuple[str, object, str]] = []

        def publish(self, run_id, result, label=None) -> None:
            self.published.append((run_id, result, label))

    view = PlainView()
    stored = SimpleNamespace(id=posted["id"], name="inspection", member_run_ids=tuple(posted["member_run_ids"]))
    _publish_formation(SimpleNamespace(live_view=view), stored, flown)
    assert [(run_id, label) for run_id, _, label in view.published] == [
        (run_id, f"inspection/member {i}") for i, run_id in enumerate(posted["member_run_ids"])]
    assert all(result is run for (_, result, _), run in zip(view.published, flown.runs))


def test_formation_errors_name_their_fields(app_client):
    client, _ = app_client
    single = json.loads(SINGLE.read_text())
    cases = [({"formation": single}, "formation.satellites"),
             ({"formation": short_formation(), "controller": "no_such_controller"}, "controller"),
             ({"formation": {**short_formation(), "satellites": [{"mass_kg": -1}, {}]}}, "formation.satellites[0].mass_kg"),
             ({"formation": short_formation(), "physics_rate_hz": -5}, "physics_rate_hz")]
    for body, field in cases:
        response = client.post("/api/runs", json=body)
        assert response.status_code == 422, (field, response.text)
        fields = [e["field"] for e in response.json()["errors"]]
        assert any(f.startswith(field) for f in fields), (field, fields)


def test_formation_runs_meet_the_servers_duration_and_memory_limits(tmp_path):
    body = {"formation": short_formation(), "physics_rate_hz": RATE_HZ}
    with TestClient(create_app(Settings(data_dir=tmp_path / "a", live_view=False, max_duration_s=1.0))) as client:
        response = client.post("/api/runs", json=body)
        assert response.status_code == 422
        assert response.json()["errors"][0]["field"] == "formation.lab.flight_time_budget_s"
    with TestClient(create_app(Settings(data_dir=tmp_path / "b", live_view=False, max_memory_mb=0.01))) as client:
        response = client.post("/api/runs", json=body)
        assert response.status_code == 422
        error = response.json()["errors"][0]
        assert error["field"] == "formation.satellites" and "members" in error["message"]


def test_deleting_the_formation_deletes_its_member_runs(app_client):
    client, _ = app_client
    body = client.post("/api/runs", json={"formation": short_formation(), "physics_rate_hz": RATE_HZ}).json()
    assert client.delete(f"/api/runs/{body['id']}").status_code == 204
    assert client.get(f"/api/runs/{body['id']}").status_code == 404
    assert all(client.get(f"/api/runs/{run_id}").status_code == 404 for run_id in body["member_run_ids"])


def test_a_member_run_is_not_deleted_on_its_own(app_client):
    """A formation's pairs are judged on its member runs: deleting one alone would leave the stored
    formation pointing at a run that is gone (its series then answered 503). 409, and nothing changes."""
    client, _ = app_client
    body = client.post("/api/runs", json={"formation": short_formation(), "physics_rate_hz": RATE_HZ}).json()
    member = body["member_run_ids"][1]
    answer = client.delete(f"/api/runs/{member}")
    assert answer.status_code == 409
    assert body["id"] in answer.json()["detail"] and answer.json()["errors"][0]["field"] == "run_id"
    assert client.get(f"/api/runs/{member}").status_code == 200
    assert client.get(f"/api/runs/{body['id']}").json()["member_run_ids"] == body["member_run_ids"]
    assert client.get(f"/api/runs/{body['id']}/series").status_code == 200
    assert client.delete(f"/api/runs/{body['id']}").status_code == 204


def test_the_run_list_names_each_member_runs_formation(app_client, posted):
    """``GET /api/runs``: a member run names its formation and its index in it (what the SQLite
    file's ``formations`` row links), a run of its own null for both; one query of the
    ``formations`` table for the page, whatever its size, and the ``runs`` table as before."""
    from sqlalchemy import event

    client, data = app_client
    own = client.post("/api/runs", json={"controller": {"type": "pd"}, "name": "a run of its own",
                                         "reference": {"type": "hover", "position_m": [0, 0, 1]}, "duration_s": 0.5})
    assert own.status_code == 201, own.text
    storage = client.app.state.quadsat.storage
    statements: list[str] = []

    def listener(conn, cursor, statement, *rest) -> None:
        statements.append(statement)

    event.listen(storage.engine, "before_cursor_execute", listener)
    try:
        page = client.get("/api/runs", params={"limit": 500}).json()
    finally:
        event.remove(storage.engine, "before_cursor_execute", listener)
    assert page["total"] == len(page["items"]) >= len(posted["member_run_ids"]) + 1
    assert sum("FROM formations" in s for s in statements) == 1, statements
    items = {item["id"]: item for item in page["items"]}
    assert items[own.json()["id"]]["formation_id"] is None and items[own.json()["id"]]["member"] is None
    # What the SQLite file links: every formation's members, each named in the list as its member.
    with sqlite3.connect(data / "quadsat.db") as db:
        linked = {run_id: (formation_id, index) for formation_id, members in
                  db.execute("SELECT id, members_json FROM formations").fetchall()
                  for index, run_id in enumerate(m["run_id"] for m in json.loads(members))}
        run_columns = [row[1] for row in db.execute("PRAGMA table_info(runs)").fetchall()]
    assert {linked[i] for i in posted["member_run_ids"]} == {(posted["id"], k) for k in range(len(posted["members"]))}
    for run_id, item in items.items():
        assert (item["formation_id"], item["member"]) == linked.get(run_id, (None, None)), run_id
    assert not any("formation" in c or "member" in c for c in run_columns), run_columns  # runs table unchanged
    # A page of one run still names its formation; reading a member run alone says it too.
    for offset, item in enumerate(page["items"]):
        alone = client.get("/api/runs", params={"offset": offset, "limit": 1}).json()["items"]
        assert [(a["id"], a["formation_id"], a["member"]) for a in alone] == [(item["id"], item["formation_id"], item["member"])]
    member = client.get(f"/api/runs/{posted['member_run_ids'][1]}").json()
    assert (member["formation_id"], member["member"]) == (posted["id"], 1)
    assert client.get(f"/api/runs/{own.json()['id']}").json()["formation_id"] is None
    assert client.delete(f"/api/runs/{own.json()['id']}").status_code == 204


def test_the_openapi_document_publishes_both_bodies_of_post_runs(app_client):
    client, _ = app_client
    spec = client.get("/openapi.json").json()
    body = spec["paths"]["/api/runs"]["post"]["requestBody"]["content"]["application/json"]["schema"]
    refs = {item["$ref"].rsplit("/", 1)[1] for item in body["oneOf"]}
    assert refs == {"Scenario", "FormationRunRequest"}
    schemas = spec["components"]["schemas"]
    assert "FormationRunRequest" in schemas and "FormationRunOut" in schemas
    assert "formation" in schemas["FormationRunRequest"]["required"]
    batches = spec["paths"]["/api/batches"]["post"]["requestBody"]["content"]["application/json"]["schema"]
    assert {item["$ref"].rsplit("/", 1)[1] for item in batches["oneOf"]} == {"BatchSpec", "FormationBatchSpec"}
    assert {"formation", "monte_carlo"} <= set(schemas["FormationBatchSpec"]["required"])


# --- Monte Carlo -----------------------------------------------------------------------------------
MC = {"runs": 3, "seed": 7, "mass_scale": {"std": 0.05}, "satellite_mass_scale": {"std": 0.05}}


def test_monte_carlo_draws_every_members_quadrotor_and_satellite_and_flies_them_as_one_batch():
    from sim_core.satellite.formation import formation_scenarios
    from sim_core.satellite.formation_batch import FormationBatchSpec, expand_formation, run_formation_chunk

    spec = FormationBatchSpec.model_validate({"formation": short_formation(), "physics_rate_hz": RATE_HZ,
                                              "monte_carlo": MC})
    draws = expand_formation(spec)
    masses = [[m.plant.mass_scale for m in members] for members in draws]
    satellites = [[m.reference.perturbation.mass_scale for m in members] for members in draws]
    assert len({x for row in masses for x in row}) == spec.size * spec.member_count  # every member drawn
    assert len({x for row in satellites for x in row}) == spec.size * spec.member_count
    seeds = [m.seed for members in draws for m in members]  # every quadrotor of every draw its own noise
    assert len(set(seeds)) == len(seeds)
    assert [m.seed for m in draws[2]] == [s.seed for s in formation_scenarios(spec.formation, seed=2,
                                                                              physics_rate_hz=RATE_HZ)]
    records = run_formation_chunk(spec, 0, spec.size)
    assert [r["draw"] for r in records] == list(range(spec.size))
    for record, members in zip(records, draws):
        assert [record["members"][str(m)]["plant"]["mass_scale"] for m in range(spec.member_count)] == \
            [m.plant.mass_scale for m in members]
    # a draw is the same whichever chunk flies it
    alone = run_formation_chunk(spec, 2, 3)[0]
    assert alone["closest_approach_m"] == pytest.approx(records[2]["closest_approach_m"], rel=1e-12)
    assert alone["formation_verdict"] == records[2]["formation_verdict"]


def test_monte_carlo_over_the_api_summarises_the_draws(app_client):
    client, _ = app_client
    response = client.post("/api/batches", json={"formation": short_formation(), "physics_rate_hz": RATE_HZ,
                                                 "monte_carlo": MC})
    assert response.status_code == 202, response.text
    batch = response.json()
    assert batch["kind"] == "formation_monte_carlo" and batch["total"] == MC["runs"]
    deadline = time.monotonic() + 600
    while batch["status"] not in ("done", "failed", "cancelled") and time.monotonic() < deadline:
        time.sleep(0.5)
        batch = client.get(f"/api/batches/{batch['id']}").json()
    assert batch["status"] == "done", batch
    summary = batch["summary"]
    assert summary["faithful"]["count"] == MC["runs"]
    assert sum(summary["formation_verdict"]["counts"].values()) == MC["runs"]
    assert summary["closest_approach_m"]["count"] == MC["runs"]
    members = client.get(f"/api/batches/{batch['id']}/runs").json()
    assert [item["index"] for item in members["items"]] == list(range(MC["runs"]))
    approaches = [item["metrics"]["closest_approach_m"] for item in members["items"]]
    assert summary["closest_approach_m"]["min"] == pytest.approx(min(approaches))


@pytest.fixture(scope="module")
def nominal_members():
    from sim_core.satellite.formation_batch import FormationBatchSpec, nominal_scenarios

    return nominal_scenarios(FormationBatchSpec.model_validate({"formation": short_formation(),
                                                                "physics_rate_hz": RATE_HZ, "monte_carlo": MC}))


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), runs=st.integers(1, 40), mass_high=st.floats(1.0, 3.5))
def test_a_formation_monte_carlos_first_impossible_plant_is_named_as_one_by_one_checks_find_it(
        nominal_members, seed, runs, mass_high):
    """check_formation_draws (POST /api/batches, quadsat batch) checks the draws without building them:
    it names the same draw and member, in draw order then member order, as building each member's
    plant on its own does."""
    from sim_core.errors import ParameterError
    from sim_core.satellite.formation_batch import FormationBatchSpec, check_formation_draws
    from sim_core.uncertainty import _draw_plants

    spec = FormationBatchSpec.model_validate({
        "formation": short_formation(), "physics_rate_hz": RATE_HZ,
        "monte_carlo": {"runs": runs, "seed": seed, "mass_scale": {"distribution": "uniform", "low": 0.6,
                                                                   "high": mass_high}}})
    count = len(nominal_members)
    drawn = _draw_plants(spec.monte_carlo.model_copy(update={"runs": runs * count}))[0]["mass_scale"]
    first = None
    for draw in range(runs):
        for m, base in enumerate(nominal_members):
            member = base.model_copy(update={"plant": base.plant.model_copy(
                update={"mass_scale": float(drawn[draw * count + m])})})
            try:
                member.plant_vehicle  # noqa: B018
            except ParameterError as exc:
                first = (draw, m, exc.message)
                break
        if first is not None:
            break
    if first is None:
        check_formation_draws(spec, nominal=nominal_members)
        return
    with pytest.raises(ParameterError) as info:
        check_formation_draws(spec, nominal=nominal_members)
    assert info.value.location == ("monte_carlo", "mass_scale")
    assert info.value.message == f"draw {first[0]}, member {first[1]}: {first[2]}"


def test_quadsat_batch_runs_a_formation_monte_carlo(tmp_path, capsys):
    spec = tmp_path / "mc.json"
    spec.write_text(json.dumps({"formation": short_formation(), "physics_rate_hz": RATE_HZ,
                                "monte_carlo": {**MC, "runs": 2}}))
    assert main(["batch", str(spec), "--no-progress", "--out", str(tmp_path / "o.json")]) == 0
    out = json.loads((tmp_path / "o.json").read_text())
    assert out["kind"] == "formation_monte_carlo" and out["total"] == 2
    assert out["summary"]["faithful"]["count"] == 2


# --- export-flight ---------------------------------------------------------------------------------
def test_export_flight_writes_one_crazyflie_table_per_vehicle(formation_file, tmp_path, capsys):
    from sim_core.flight.crazyflie import read_trajectory_csv

    out = tmp_path / "cf"
    assert main(["export-flight", str(formation_file), "--format", "crazyflie", "--out", str(out), "--no-fly",
                 "--controller", "integral_lqr", "--force"]) == 0
    summary = json.loads(capsys.readouterr().out)
    members = len(short_formation()["satellites"])
    assert [m["member"] for m in summary["members"]] == list(range(members))
    starts = []
    for member in summary["members"]:
        name = f"member{member['member']}-{member['vehicle']}-trajectory.csv"
        path = out / name
        assert name in member["files"] and path.is_file()
        assert path.read_text().splitlines()[1].startswith(f"# vehicle: member {member['member']} ({member['vehicle']})")
        polynomial, _ = read_trajectory_csv(path)
        starts.append(polynomial.evaluate(np.array([0.0]))[0, :3])
    assert not np.allclose(starts[0], starts[1])  # each vehicle its own flight


def test_export_flight_writes_one_mavlink_stream_per_vehicle(formation_file, tmp_path, capsys):
    from pymavlink import mavutil

    out = tmp_path / "mav"
    assert main(["export-flight", str(formation_file), "--format", "mavlink", "--out", str(out), "--no-fly",
                 "--controller", "integral_lqr", "--force"]) == 0
    summary = json.loads(capsys.readouterr().out)
    for member in summary["members"]:
        path = out / f"member{member['member']}-{member['vehicle']}-setpoints.tlog"
        log = mavutil.mavlink_connection(str(path))
        messages = []
        while (msg := log.recv_match(blocking=False)) is not None:
            messages.append(msg)
        first = messages[0]
        assert first.get_type() == "STATUSTEXT" and f"member {member['member']}" in first.text
        targets = {m.target_system for m in messages if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"}
        assert targets == {member["member"] + 1}
        assert (out / f"member{member['member']}-{member['vehicle']}-setpoints.csv").read_text().startswith(
            f"# vehicle: member {member['member']}")


def test_retention_prunes_a_formation_with_its_member_runs(tmp_path):
    from server.storage import Storage

    storage = Storage(f"sqlite:///{tmp_path / 'q.db'}")
    try:
        def run(run_id: str) -> None:
            storage.add_run(run_id, name=run_id, status="completed", scenario={}, metrics={}, controller={},
                            wall_time_s=0.0, record_every=1, series=np.ones((10, 2)), columns=("t", "x"))

        run("a")
        run("b")
        run("c")
        storage.add_formation("f", name="f", status="completed", request={}, controller="pd", mapping={}, metrics={},
                              pairs=[], wall_time_s=0.0,
                              members=[{"index": i, "run_id": r, "name": r, "vehicle": "os4", "status": "completed"}
                                       for i, r in enumerate(("b", "c"))])
        run("d")
        assert storage.prune(max_items=3) == [("run", "a")]  # a, the formation's two runs, d: four
        assert storage.get_formation("f") is not None and storage.get_run("b") is not None
        assert storage.prune(max_items=1) == [("formation", "f")]
        assert storage.get_formation("f") is None
        assert storage.get_run("b") is None and storage.get_run("c") is None and storage.get_run("d") is not None
    finally:
        storage.close()


@given(length=st.integers(0, 5000), points=st.integers(2, 600))
def test_thinning_keeps_both_ends_evenly_within_the_limit(length, points):
    from server.formations import thinned

    values = list(range(length))
    out = thinned(values, points)
    if length <= points:
        assert out == values
        return
    assert out[0] == 0 and out[-1] == length - 1 and len(out) <= points
    steps = np.diff(out[:-1])
    assert len(set(steps.tolist())) <= 1  # evenly spaced but for the kept last sample


@given(rows=st.lists(st.integers(1, 40), min_size=1, max_size=6))
def test_member_series_stacks_every_members_rows_under_its_index(rows):
    from server.formations import member_series

    class Run:
        def __init__(self, index: int, count: int) -> None:
            self.table = np.column_stack([np.arange(count, dtype=float), np.full(count, 10.0 * index)])

        def extended_series(self):
            return ("t", "x"), self.table

    runs = [Run(i, n) for i, n in enumerate(rows)]
    columns, table = member_series(runs)
    assert columns == ("member", "t", "x")
    assert table.shape == (sum(rows), 3)
    for index, count in enumerate(rows):
        mine = table[table[:, 0] == index]
        assert len(mine) == count and (mine[:, 2] == 10.0 * index).all()
        np.testing.assert_array_equal(mine[:, 1:], runs[index].table)


def test_export_flight_of_a_formation_stored_on_a_server(app_client, posted, tmp_path, capsys, monkeypatch):
    import urllib.error

    from sim_core.flight.crazyflie import read_trajectory_csv

    client, _ = app_client

    def urlopen(request, timeout):  # the CLI's HTTP client, answered by the test server
        answer = client.get(request.full_url.split("http://quadsat.test", 1)[1])
        if answer.status_code != 200:
            raise urllib.error.HTTPError(request.full_url, answer.status_code, "error", {}, None)
        return io.BytesIO(answer.content)

    monkeypatch.setattr("server.commands.export_flight.urllib.request.urlopen", urlopen)
    out = tmp_path / "stored"
    assert main(["export-flight", posted["id"], "--server", "http://quadsat.test", "--format", "crazyflie",
                 "--out", str(out), "--force"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["formation_id"] == posted["id"]
    assert [m["run_id"] for m in summary["members"]] == posted["member_run_ids"]
    for member in posted["members"]:
        path = out / f"member{member['index']}-{member['vehicle']}-trajectory.csv"
        assert path.read_text().splitlines()[1].startswith(f"# vehicle: member {member['index']} ({member['vehicle']})")
        polynomial, _ = read_trajectory_csv(path)
        stored = client.get(f"/api/runs/{member['run_id']}").json()["scenario"]
        # the stored member's own reference is what was fitted: it starts where that member starts
        np.testing.assert_allclose(polynomial.evaluate(np.array([0.0]))[0, :3],
                                   stored["initial_state"]["position_m"], atol=0.01)
