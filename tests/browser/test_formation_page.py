"""A formation on the page: the member list (add / remove a satellite, each with its preset,
maneuver and quadrotor) sends ``satellites`` / ``vehicles``; one satellite is the form and request
of a single emulation; a formation example loaded through Load JSON… fills the list, flies from
the page as one batch, and the results show what the server stored (every member's run, one lab
track per member, one range plot per pair); the live view shows one quadrotor per member.

Flights are kept short (a few lab seconds): compiled simulations are slow on the shared machine.
Screenshots go to ``$QUADSAT_SHOTS`` (default /tmp/f3shots) to be looked at.
"""
from __future__ import annotations

import json
import os
import re
import time
from itertools import combinations
from pathlib import Path

import numpy as np
from PIL import Image

from tests.browser.page_helpers import LAB, SAT, field, mapping_updates, run_and_fetch, settle, wait_mapping_after

REPO = Path(__file__).resolve().parents[2]
EXAMPLES = REPO / "examples" / "satellite"
SHOTS = Path(os.environ.get("QUADSAT_SHOTS", "/tmp/f3shots"))
SHORT_FLIGHT_S = 6.0  # lab seconds: the members' flights in these tests


def mapping_bodies(page) -> list[dict]:
    """Every POST /api/mapping body the page sends from now on (appended as they go)."""
    bodies: list[dict] = []
    page.on("request", lambda r: bodies.append(json.loads(r.post_data)) if r.method == "POST" and r.url.endswith("/api/mapping") else None)
    return bodies


def shot(page, name: str) -> Path:
    SHOTS.mkdir(parents=True, exist_ok=True)
    path = SHOTS / name
    page.screenshot(path=str(path), full_page=True)
    return path


def load_file(page, path: Path) -> None:
    before = page.get_attribute("#scenario-form", "data-validations") or "0"
    count = mapping_updates(page)
    page.set_input_files("#load-scenario", str(path))
    page.wait_for_function(f"() => Number(document.querySelector('#scenario-form').dataset.validations || 0) > {before}")
    wait_mapping_after(page, count)
    settle(page)


def member_rows(page) -> list[dict]:
    """What each row of the member list shows: preset, maneuver, quadrotor."""
    return page.evaluate("""() => [...document.querySelectorAll('#member-list .member')].map(r => ({
        preset: r.querySelector('.member-preset').value, maneuver: r.querySelector('.member-maneuver').value,
        vehicle: r.querySelector('.member-vehicle').value, active: r.classList.contains('active')}))""")


def validated(request: dict) -> dict:
    """The request as the server reads it (F1's schema), defaults filled in."""
    from sim_core.satellite.request import MappingRequest

    return MappingRequest.model_validate(request).model_dump(mode="json")


def test_adding_and_removing_a_satellite_switches_the_request(page, open_form):
    bodies = mapping_bodies(page)
    open_form(page)
    settle(page)
    single = dict(bodies[-1]) if bodies else page.evaluate("() => window.quadsat.mappingRequest()")
    assert "satellite" in single and "satellites" not in single
    assert page.locator("#member-list .member").count() == 0  # one satellite: today's form

    count = mapping_updates(page)
    page.click("#member-add")
    wait_mapping_after(page, count)
    assert page.get_attribute("#member-list", "data-members") == "2"
    sent = bodies[-1]
    assert "satellite" not in sent and len(sent["satellites"]) == 2 and "vehicles" not in sent
    # The new member is the shown one's bus holding station, and the fields now edit it.
    rows = member_rows(page)
    assert [r["maneuver"] for r in rows] == ["circumnavigation", "station_keeping"]
    assert rows[1]["active"] and page.input_value("#maneuver-select") == "station_keeping"
    assert page.get_attribute("#mapping", "data-formation") == "true"

    # Each member's own quadrotor goes out as `vehicles` (the other one the form's).
    count = mapping_updates(page)
    page.select_option("#member-list .member[data-member='1'] .member-vehicle", "crazyflie")
    wait_mapping_after(page, count)
    assert bodies[-1]["vehicles"] == [single["vehicle"], "crazyflie"]

    # Editing member 1 again shows its satellite in the fields; the list keeps member 2's.
    page.click("#member-list .member[data-member='0'] .member-edit")
    page.wait_for_function("() => document.querySelector('#maneuver-select').value === 'circumnavigation'")
    assert member_rows(page)[0]["active"]

    count = mapping_updates(page)
    page.click("#member-list .member[data-member='1'] .member-remove")
    wait_mapping_after(page, count)
    settle(page)
    assert page.locator("#member-list .member").count() == 0
    assert page.get_attribute("#mapping", "data-formation") == "false"
    assert bodies[-1] == single  # back to one satellite: exactly today's request


def test_a_loaded_formation_example_fills_the_member_list(page, open_form, server):
    path = EXAMPLES / "formation_inspection.json"
    data = json.loads(path.read_text())
    bodies = mapping_bodies(page)
    open_form(page)
    load_file(page, path)
    assert page.inner_text("#page-error") == ""
    rows = member_rows(page)
    assert len(rows) == len(data["satellites"])
    for row, sat in zip(rows, data["satellites"]):
        assert row["preset"] == (sat.get("preset") or "")
        assert row["maneuver"] == sat["maneuver"]["type"]
    # What the page asks the server to map is the file's formation (defaults filled in alike).
    sent = next(b for b in reversed(bodies) if "satellites" in b)
    want = validated({k: v for k, v in data.items() if k in ("satellites", "vehicles", "lab", "vehicle", "plants")})
    got = validated(sent)
    assert got == want
    # The preview is the formation's: one λ_L and λ_T, one reference track per member.
    status, mapping = server.post("/api/mapping", sent)
    assert status == 200 and mapping["is_formation"], mapping
    assert page.get_attribute("#mapping", "data-formation") == "true"
    assert float(page.inner_text("#mapping-length-scale")) == float(f"{mapping['length_scale']:.4g}")
    tracks = page.evaluate("() => document.querySelector('#mapping-top').xy.tracks.map(t => t.label)")
    assert [t for t in tracks if t.endswith("reference")] == [f"member {i + 1} reference" for i in range(len(rows))]
    shot(page, "formation-loaded.png")


def test_the_member_list_is_restored_with_the_form(page, open_form):
    """Reloaded, the page shows the formation as it was left: every member, the one being edited."""
    path = EXAMPLES / "formation_docking.json"
    open_form(page)
    load_file(page, path)
    page.click("#member-list .member[data-member='1'] .member-edit")
    page.wait_for_function("() => document.querySelector('#maneuver-select').value === 'v_bar_approach'")
    settle(page)
    before = member_rows(page)
    request = page.evaluate("() => window.quadsat.mappingRequest()")
    page.reload()
    page.wait_for_selector("body[data-ready=true]")
    page.wait_for_selector("#mapping[data-state=ready]")
    settle(page)
    assert member_rows(page) == before
    assert page.evaluate("() => window.quadsat.mappingRequest()") == request


def test_a_formation_too_close_in_the_lab_is_refused_in_the_preview(page, open_form, server, tmp_path):
    """λ_L fixed so small that the chaser passes 0.08 m from the target: the preview says which
    pair, when and how close (the server's reason), and the pair's row is marked too close."""
    request = {
        "satellites": [
            {"preset": "cubesat_3u", "maneuver": {"type": "station_keeping", "offset_m": [0, 0, 0]}},
            {"preset": "cubesat_3u", "maneuver": {"type": "circumnavigation", "radial_amplitude_m": 20, "cross_track_amplitude_m": 0}},
        ],
        "lab": {"length_scale": 0.01},
        "vehicle": "os4",
    }
    path = tmp_path / "too_close.json"
    path.write_text(json.dumps(request))
    status, mapping = server.post("/api/mapping", request)
    assert status == 200 and not mapping["feasible"], mapping
    expected = [r["message"] for r in mapping["reasons"] if r["limit"] == "min_separation"]
    assert expected
    open_form(page)
    load_file(page, path)
    assert page.inner_text("#mapping-verdict").startswith("Not feasible")
    shown = page.evaluate("() => [...document.querySelectorAll('#mapping-reasons li[data-limit=min_separation]')].map(li => li.textContent)")
    assert shown == expected
    row = page.locator("#mapping-checks tr[data-pair='0-1']")
    assert "too close" in row.inner_text()
    shot(page, "formation-too-close.png")


def test_docking_formation_flown_from_the_page_stores_every_member(page, open_form, server):
    path = EXAMPLES / "formation_docking.json"
    data = json.loads(path.read_text())
    open_form(page)
    load_file(page, path)
    n = len(data["satellites"])
    assert len(member_rows(page)) == n
    # A short lab flight: the members' maneuvers squeezed into a few seconds.
    count = mapping_updates(page)
    field(page, f"{LAB}.flight_time_budget_s").fill(str(SHORT_FLIGHT_S))
    wait_mapping_after(page, count)
    settle(page)
    stored = run_and_fetch(page, server, timeout_ms=600_000)  # asserts the results are ready
    assert page.get_attribute("#tab-results", "data-formation") == "true"
    formation_id = page.get_attribute("#tab-results", "data-run-id")
    assert stored["kind"] == "formation"
    # Every member of the list was flown and stored as a run of its own, with its own satellite.
    assert len(stored["members"]) == n == int(page.get_attribute("#tab-results", "data-members"))
    series = []
    for k, member in enumerate(stored["members"]):
        run = server.get(f"/api/runs/{member['run_id']}")
        sat = run["scenario"]["reference"]["satellite"]
        assert sat["maneuver"]["type"] == data["satellites"][k]["maneuver"]["type"]
        assert run["scenario"]["duration_s"] <= SHORT_FLIGHT_S + 1e-9
        series.append(server.get(f"/api/runs/{member['run_id']}/series")["series"])
    # The lab plot draws one flown track per member, each the member's stored series.
    tracks = page.evaluate("() => document.querySelector('#plot-formation-top').xy.tracks")
    flown = [t for t in tracks if t["label"].endswith(" flown")]
    assert [t["label"] for t in flown] == [f"member {k + 1} flown" for k in range(n)]
    assert [t["points"] for t in flown] == [len(s["t"]) for s in series]
    # One range plot per pair (flown vs twins vs plan), and the pairs table says the same pairs.
    pairs = [list(p) for p in combinations(range(n), 2)]
    plotted = page.evaluate("() => [...document.querySelectorAll('[id^=plot-pair-range-]')].map(b => b.dataset.pair)")
    assert plotted == ["-".join(map(str, p)) for p in pairs]
    assert [p["members"] for p in stored["pairs"]] == pairs
    labels = page.evaluate("() => document.querySelector('[id^=plot-pair-range-]').uplot.series.slice(1).map(s => s.label)")
    assert labels == ["planned (CW)", "satellite twins", "quadrotors, mapped back"]
    # The verdict, closest approach and smallest lab separation are the stored ones.
    f = stored["formation"]
    assert page.get_attribute("#run-verdict", "data-verdict") == f["formation_verdict"]
    assert page.inner_text("#formation-closest-approach").startswith(_fmt(f["closest_approach_m"]))
    assert page.inner_text("#formation-min-lab-separation").startswith(_fmt(f["min_lab_separation_m"]))
    # The smallest lab separation the page plots from the members' series is the stored one.
    ratio = stored["mapping"]["downwash_ratio"]
    separation = min(np.min(np.sqrt((np.asarray(a["x"]) - b["x"]) ** 2 + (np.asarray(a["y"]) - b["y"]) ** 2
                                    + ((np.asarray(a["z"]) - b["z"]) / ratio) ** 2)) for a, b in combinations(series, 2))
    assert abs(separation - f["min_lab_separation_m"]) <= 1e-6 * max(1.0, separation)
    shot(page, "formation-results.png")
    page.locator("#plot-formation-top").screenshot(path=str(SHOTS / "formation-lab-top.png"))
    # Opened again by its id (the page's #run= link, GET /api/runs/{id}), it shows the same members.
    page.evaluate("() => { document.querySelector('#tab-results').dataset.runId = ''; }")
    page.evaluate(f"() => window.quadsat.openRun('{formation_id}')")
    page.wait_for_function(f"() => document.querySelector('#tab-results').dataset.runId === '{formation_id}'"
                           " && document.querySelector('#tab-results').dataset.state === 'ready'")
    rows = page.evaluate("() => [...document.querySelectorAll('#formation-members tr[data-run-id]')].map(r => r.dataset.runId)")
    assert rows == [m["run_id"] for m in stored["members"]]


def _fmt(v: float) -> str:
    """The page's number format (fmtNumber: four significant digits)."""
    a = abs(v)
    if a != 0 and (a < 1e-3 or a >= 1e5):
        return f"{v:.3e}".replace("e-0", "e-").replace("e+0", "e+")
    return f"{float(f'{v:.4g}'):g}"


def wait_text(viewer, pattern: str, timeout_s: float = 120.0) -> str:
    """Poll the viewer's text until ``pattern`` (a regex) is in it; answers the text."""
    deadline = time.monotonic() + timeout_s
    while True:
        text = viewer.evaluate("() => document.body.innerText")
        if re.search(pattern, text):
            return text
        if time.monotonic() > deadline:
            raise AssertionError(f"{pattern!r} not in the live view within {timeout_s} s: {text[:500]}")
        time.sleep(0.5)


def colour_share(image: Image.Image, rgb, tolerance=40) -> float:
    pixels = np.asarray(image.convert("RGB"), dtype=int)
    return float(np.all(np.abs(pixels - np.array(rgb)) <= tolerance, axis=-1).mean())


def test_live_view_shows_one_quadrotor_per_member(page, server):
    from server.live_view import MEMBER_TRAIL_COLORS

    request = json.loads((EXAMPLES / "formation_inspection.json").read_text())
    request["lab"] = {**request.get("lab", {}), "flight_time_budget_s": SHORT_FLIGHT_S}
    status, run = server.post("/api/runs", {"formation": request, "controller": "integral_lqr", "name": "live formation"})
    assert status == 201, run
    n = len(run["members"])
    finals = [[server.get(f"/api/runs/{m['run_id']}/series")["series"][a][-1] for a in "xyz"] for m in run["members"]]
    live = server.get("/api/live")
    viewer = page.context.new_page()
    # A small window: chromium renders viser's WebGL in software here, and a large one starves the page.
    viewer.set_viewport_size({"width": 1000, "height": 640})
    viewer.goto(live["url"])
    # One entry for the formation, saying how many quadrotors it plays.
    wait_text(viewer, r"live formation · t = ")
    wait_text(viewer, rf"formation of {n} quadrotors")
    # It plays as it arrives ("show newest run"); no click (a software-rendered page answers slowly).
    wait_text(viewer, r"t = ([0-9.]+) / \1 s · paused")  # played to its end
    # One quadrotor per member, each where its stored flight ended.
    text = wait_text(viewer, r"member 1: p = ")
    shown = re.findall(r"member (\d+): p = \(([-+0-9.]+), ([-+0-9.]+), ([-+0-9.]+)\) m", text)
    assert [int(k) for k, *_ in shown] == list(range(1, n + 1)), text
    for (_, *xyz), final in zip(shown, finals):
        np.testing.assert_allclose([float(v) for v in xyz], final, atol=6e-4)
    # Each moving member's trail, in its own colour, is on screen (member 1 holds the origin).
    SHOTS.mkdir(parents=True, exist_ok=True)
    path = SHOTS / "live-formation.png"
    deadline = time.monotonic() + 20
    while True:
        viewer.screenshot(path=str(path))
        image = Image.open(path)
        shares = [colour_share(image, MEMBER_TRAIL_COLORS[k], tolerance=30) for k in range(1, n)]
        if all(v > 1e-4 for v in shares) or time.monotonic() > deadline:
            break
        time.sleep(0.5)
    assert all(v > 1e-4 for v in shares), shares
    viewer.close()
