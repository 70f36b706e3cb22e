"""The stored-runs panel against ``GET /api/runs``: it lists the runs with the maneuver, controller
and verdict they were stored with, opens one in the results tab (and links to it), overlays two,
deletes one (gone from the server); a reload restores the form as it was left."""
from __future__ import annotations

import urllib.error

import pytest

from page_helpers import LAB, SAT, field, run_and_fetch, settle


def test_history_lists_opens_overlays_and_deletes(page, open_form, server, tmp_path):
    open_form(page)
    field(page, f"{LAB}.flight_time_budget_s").fill("6")
    settle(page)
    first = run_and_fetch(page, server)
    page.select_option("#maneuver-select", "v_bar_approach")
    page.select_option("#controller-select", "geometric")
    settle(page)
    second = run_and_fetch(page, server)
    page.click("button[data-tab=history]")
    page.wait_for_selector("#tab-history[data-state=ready]")
    for run, maneuver, controller in ((first, "circumnavigation", "integral lqr"), (second, "v bar approach", "geometric")):
        row = page.locator(f'#history-table tr[data-run-id="{run["id"]}"]')
        assert row.count() == 1
        assert row.locator('[data-field="maneuver"]').inner_text() == maneuver
        assert row.locator('[data-field="controller"]').inner_text() == controller
        assert run["scenario"]["controller"]["type"].replace("_", " ") == controller
        assert row.locator('[data-field="verdict"]').inner_text() == run["metrics"]["emulation"]["verdict"]
        assert run["name"] in row.inner_text()
    total = server.get("/api/runs?limit=1")["total"]
    assert f"{total} stored run" in page.inner_text("#history-state")

    # Open the first: the results tab shows that stored run, and the URL links to it.
    page.locator(f'#history-table tr[data-run-id="{first["id"]}"] .history-open').click()
    page.wait_for_function(f"() => document.querySelector('#tab-results').dataset.runId === '{first['id']}'")
    assert page.url.endswith(f"#run={first['id']}")
    assert page.locator("#plot-orbit canvas").count() == 1

    # Overlay both: one plot per axis with a line per run.
    page.click("button[data-tab=history]")
    page.wait_for_selector("#tab-history[data-state=ready]")
    for run in (first, second):
        page.check(f'#history-table tr[data-run-id="{run["id"]}"] input[name=history-pick]')
    page.click("#history-overlay")
    page.wait_for_selector("#tab-history[data-overlay='2']")
    legend = page.locator("#history-position-x .u-legend .u-series").all_inner_texts()
    assert any(first["name"] in t for t in legend) and any(second["name"] in t for t in legend)
    assert page.locator("#history-orbit canvas").count() == 1
    page.screenshot(path=str(tmp_path / "history.png"), full_page=True)

    # Delete the second: gone from the server and from the list.
    page.locator(f'#history-table tr[data-run-id="{second["id"]}"] .history-delete').click()
    page.wait_for_function(f"() => !document.querySelector('#history-table tr[data-run-id=\"{second['id']}\"]')")
    with pytest.raises(urllib.error.HTTPError) as missing:
        server.get(f"/api/runs/{second['id']}")
    assert missing.value.code == 404
    assert server.get(f"/api/runs/{first['id']}")["id"] == first["id"]


def test_a_link_to_a_run_opens_it(page, server, open_form):
    open_form(page)
    settle(page)
    run = run_and_fetch(page, server)
    page.goto(f"{server.url}/#run={run['id']}")
    page.reload()
    page.wait_for_function(f"() => document.querySelector('#tab-results').dataset.runId === '{run['id']}'")
    assert run["name"] in page.inner_text("#run-state")


def test_reload_restores_the_form(page, open_form, server):
    open_form(page)
    page.select_option("#maneuver-select", "station_keeping")
    field(page, f"{SAT}.maneuver.offset_m.1").fill("-33")
    page.select_option("#controller-select", "lqr")
    field(page, f"{LAB}.flight_time_budget_s").fill("12")
    field(page, f"{SAT}.mass_kg").fill("3.5")
    settle(page)
    page.wait_for_function("""() => { const s = localStorage.getItem('quadsat.form') || '';
        return s.includes('-33') && s.includes('"flight_time_budget_s":12') && s.includes('"mass_kg":3.5') && s.includes('"type":"lqr"'); }""")
    page.reload()
    page.wait_for_selector("body[data-ready=true]")
    page.wait_for_selector("#mapping[data-state=ready]")
    assert page.input_value("#maneuver-select") == "station_keeping"
    assert field(page, f"{SAT}.maneuver.offset_m.1").input_value() == "-33"
    assert page.input_value("#controller-select") == "lqr"
    assert field(page, f"{LAB}.flight_time_budget_s").input_value() == "12"
    assert field(page, f"{SAT}.mass_kg").input_value() == "3.5"
    # ... and the restored form is what a run flies.
    settle(page)
    stored = run_and_fetch(page, server)
    assert stored["scenario"]["reference"]["satellite"]["maneuver"]["offset_m"][1] == -33
    assert stored["scenario"]["reference"]["satellite"]["mass_kg"] == 3.5
    assert stored["scenario"]["controller"]["type"] == "lqr"
