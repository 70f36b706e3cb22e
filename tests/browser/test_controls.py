"""Every control of the form reaches the server: for each maneuver type and each controller the
server lists, pick it in the page, run, and read back from ``GET /api/runs/{id}`` that the stored
scenario flew that maneuver (with an edited field) and that controller; "Load JSON" takes every file
in ``examples/`` (scenarios and mapping requests) or says why not."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from page_helpers import LAB, SAT, field, mapping_updates, run_and_fetch, wait_mapping_after

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def short_flight(page) -> None:
    before = mapping_updates(page)
    field(page, f"{LAB}.flight_time_budget_s").fill("4")
    wait_mapping_after(page, before)


def emulating_controllers(server) -> list[str]:
    rows = server.get("/api/presets")["controllers"]
    out = []
    for row in rows:
        caps = row.get("capabilities")
        if caps is not None:
            if caps.get("satellite_emulation"):
                out.append(row["type"])
        elif "tilt_max_deg" in (row.get("defaults") or {}):
            out.append(row["type"])
    return out


def test_every_maneuver_type_is_flown_as_selected(page, open_form, server):
    open_form(page)
    short_flight(page)
    maneuvers = server.get("/api/presets")["maneuvers"]
    assert len(maneuvers) >= 5
    # Start from the last so that the first selection is a change away from the default.
    for kind in reversed(list(maneuvers)):
        defaults = maneuvers[kind]["defaults"]
        before = mapping_updates(page)
        page.select_option("#maneuver-select", kind)
        wait_mapping_after(page, before)
        assert page.locator(f'.field[data-path="{SAT}.maneuver.type"] .field-error').inner_text() == ""
        # The maneuver's own fields are shown, filled with its defaults; edit one of them.
        numeric = [k for k, v in defaults.items() if isinstance(v, (int, float)) and not isinstance(v, bool) and v != 0]
        edited = None
        if numeric:
            edited = numeric[0]
            new_value = defaults[edited] * 0.8
            before = mapping_updates(page)
            field(page, f"{SAT}.maneuver.{edited}").fill(repr(new_value))
            wait_mapping_after(page, before)
        else:  # station keeping: a vector offset
            before = mapping_updates(page)
            field(page, f"{SAT}.maneuver.offset_m.0").fill("-12")
            wait_mapping_after(page, before)
        assert kind.replace("_", " ") in page.inner_text("#mapping-scales")
        stored = run_and_fetch(page, server)
        maneuver = stored["scenario"]["reference"]["satellite"]["maneuver"]
        assert maneuver["type"] == kind, maneuver
        assert set(maneuver) == set(defaults), (kind, maneuver)
        if edited:
            assert maneuver[edited] == pytest.approx(defaults[edited] * 0.8)
            others = {k: v for k, v in defaults.items() if k != edited}
        else:
            assert maneuver["offset_m"][0] == -12
            others = {k: v for k, v in defaults.items() if k != "offset_m"}
        assert {k: maneuver[k] for k in others} == others
        assert stored["metrics"]["simulated_s"] == pytest.approx(4.0)


def test_every_controller_is_flown_as_selected(page, open_form, server):
    open_form(page)
    short_flight(page)
    types = emulating_controllers(server)
    assert {"pd", "lqr", "integral_lqr", "fuzzy", "geometric"} <= set(types)
    offered = page.eval_on_selector_all("#controller-select option", "els => els.map(e => e.value)")
    assert offered == types
    tilt = float(field(page, f"{LAB}.emulation_tilt_limit_deg").input_value())
    for kind in reversed(types):
        page.select_option("#controller-select", kind)
        stored = run_and_fetch(page, server)
        controller = stored["scenario"]["controller"]
        assert controller["type"] == kind
        assert stored["controller"]["type"] == kind
        assert controller["tilt_max_deg"] == pytest.approx(tilt)


def test_changed_maneuver_survives_download_and_load(page, open_form, server, tmp_path):
    open_form(page)
    before = mapping_updates(page)
    page.select_option("#maneuver-select", "r_bar_approach")
    wait_mapping_after(page, before)
    field(page, f"{SAT}.maneuver.start_radial_m").fill("-70")
    with page.expect_download() as download:
        page.click("#download-scenario")
    saved = json.loads(Path(download.value.path()).read_text())
    assert saved["reference"]["satellite"]["maneuver"] == {"type": "r_bar_approach", "start_radial_m": -70, "end_radial_m": -10}
    # Change everything away, then load the file back: the dropdown and the fields follow the file.
    page.select_option("#maneuver-select", "station_keeping")
    page.select_option("#controller-select", "geometric")
    page.set_input_files("#load-scenario", download.value.path())
    page.wait_for_function("() => document.querySelector('#maneuver-select').value === 'r_bar_approach'")
    assert field(page, f"{SAT}.maneuver.start_radial_m").input_value() == "-70"
    assert page.input_value("#controller-select") == saved["controller"]["type"]
    assert page.locator(f'[name="{SAT}.maneuver.offset_m.0"]').count() == 0


def test_load_every_mapping_request_example(page, open_form, server):
    """examples/satellite/*.json are mapping requests {satellite, lab, vehicle}: each fills the form
    (a formation's, {satellites, …}: its first member fills the fields, every member the member list)."""
    open_form(page)
    presets = server.get("/api/presets")["satellites"]
    paths = sorted(EXAMPLES.glob("satellite/*.json"))
    assert len(paths) >= 5
    for path in paths:
        request = json.loads(path.read_text())
        members = request.get("satellites") or [request["satellite"]]
        sat = members[0]
        preset = presets[sat["preset"]]
        before = mapping_updates(page)
        page.set_input_files("#load-scenario", str(path))
        kind = sat["maneuver"]["type"]
        page.wait_for_function(f"() => document.querySelector('#maneuver-select').value === '{kind}'")
        assert page.inner_text("#page-error") == "", path.name
        rows = page.evaluate("() => [...document.querySelectorAll('#member-list .member .member-maneuver')].map(s => s.value)")
        assert rows == ([m["maneuver"]["type"] for m in members] if len(members) > 1 else []), path.name
        assert page.input_value("#satellite-preset") == sat["preset"], path.name
        assert float(field(page, f"{SAT}.mass_kg").input_value()) == pytest.approx(preset["mass_kg"])
        assert float(field(page, f"{LAB}.flight_time_budget_s").input_value()) == request["lab"]["flight_time_budget_s"]
        for name, value in sat["maneuver"].items():
            if name == "type":
                continue
            if isinstance(value, list):
                got = [float(field(page, f"{SAT}.maneuver.{name}.{i}").input_value()) for i in range(len(value))]
            else:
                got = float(field(page, f"{SAT}.maneuver.{name}").input_value())
            assert got == pytest.approx(value), (path.name, name)
        for axis, value in (sat.get("attitude") or {}).items():
            assert float(field(page, f"{SAT}.attitude.{axis}").input_value()) == pytest.approx(value), (path.name, axis)
        # The mapping preview shows what the server maps for the file itself.
        wait_mapping_after(page, before)
        assert kind.replace("_", " ") in page.inner_text("#mapping-scales"), path.name
        status, expected = server.post("/api/mapping", request)
        assert status == 200
        shown = float(page.inner_text("#mapping-length-scale").split()[0])
        assert shown == pytest.approx(expected["length_scale"], rel=1e-3), path.name


def test_load_every_scenario_example_that_is_not_an_emulation(page, open_form, server):
    """examples/*.json fly other references: Load JSON says so, names the file and leaves the form."""
    open_form(page)
    paths = sorted(EXAMPLES.glob("*.json"))
    assert len(paths) >= 5
    for path in paths:
        scenario = json.loads(path.read_text())
        assert scenario["reference"]["type"] != "satellite"
        before = page.input_value("#maneuver-select")
        page.set_input_files("#load-scenario", str(path))
        page.wait_for_function(f"() => document.querySelector('#page-error').textContent.includes('{path.name}')")
        text = page.inner_text("#page-error")
        assert scenario["reference"]["type"] in text and "quadsat simulate" in text, text
        assert page.input_value("#maneuver-select") == before
