"""The page shows what flies and can be used without a mouse (issue 26).

- the controller's feed-forward boxes equal the stored scenario; the Bryson maxima are editable and
  reach it;
- the mapping headline agrees with its tables on every example;
- runs with different row spacings all draw in the history overlay, under names that differ;
- Tuning's default request is accepted for every tunable controller;
- each select has an accessible name, Load JSON… and the tabs are reachable by keyboard, every
  canvas has a text alternative;
- a server that stops answering is not blamed on the form;
- no console error on the way.
"""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.browser.page_helpers import SAT, field, run_and_fetch, settle, wait_mapping_after, mapping_updates

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


@pytest.fixture()
def console_errors(page):
    """Console errors of the page (a failed request, an uncaught rejection …), collected."""
    errors: list[str] = []
    page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
    return errors


def pick_controller(page, kind: str) -> None:
    page.select_option("#controller-select", kind)
    page.wait_for_function(f"() => !!document.querySelector('[name^=\"controller.\"]') && document.querySelector('#controller-select').value === '{kind}'")
    settle(page)


@pytest.mark.parametrize("kind", ["integral_lqr", "lqr", "pd", "fuzzy", "geometric"])
def test_feedforward_boxes_equal_the_stored_scenario(page, open_form, server, console_errors, kind):
    open_form(page)
    if kind != "integral_lqr":
        pick_controller(page, kind)
    settle(page)
    boxes = page.eval_on_selector_all('#controller-fields input[type=checkbox]', "els => els.map(e => [e.name, e.checked])")
    assert boxes, "the controller has boolean settings"
    stored = run_and_fetch(page, server)["scenario"]["controller"]
    shown = {}
    for name, checked in boxes:
        parts = name.split(".")
        if len(parts) == 2:
            shown[parts[1]] = checked
        else:  # one choice of a set (integral_axes.z): ticked when the stored list holds it
            assert checked == (parts[2] in stored[parts[1]]), (name, stored[parts[1]])
    assert shown == {k: stored[k] for k in shown}, (shown, stored)
    ff = [k for k in shown if k.endswith("feedforward")]
    assert ff and all(shown[k] for k in ff), shown  # emulation flies them on, and the boxes say so
    assert not console_errors


def test_bryson_maxima_are_editable_and_flown(page, open_form, server):
    open_form(page)
    pick_controller(page, "lqr")
    page.click('details[data-group="u_max"] > summary')
    field(page, "controller.u_max.U1").fill("7.5")
    page.click('details[data-group="zeta_max"] > summary')
    field(page, "controller.zeta_max.z").fill("0.4")
    settle(page)
    stored = run_and_fetch(page, server)["scenario"]["controller"]
    assert stored["u_max"] == {"U1": 7.5}
    assert stored["zeta_max"] == {"z": 0.4}
    # Emptied again: the design's defaults (null), not an empty override.
    field(page, "controller.u_max.U1").fill("")
    field(page, "controller.zeta_max.z").fill("")
    settle(page)
    stored = run_and_fetch(page, server)["scenario"]["controller"]
    assert stored["u_max"] is None and stored["zeta_max"] is None


@pytest.mark.parametrize("name", sorted(p.name for p in EXAMPLES.glob("satellite/*.json")))
def test_mapping_headline_agrees_with_its_tables(page, open_form, server, name):
    open_form(page)
    before = mapping_updates(page)
    page.set_input_files("#load-scenario", str(EXAMPLES / "satellite" / name))
    wait_mapping_after(page, before)
    settle(page)
    page.wait_for_function("() => document.querySelector('#mapping').dataset.state === 'ready'")
    headline = page.inner_text("#mapping-verdict")
    over_rows = page.eval_on_selector_all("#mapping-checks tbody tr.over td:first-child, #mapping-parameters tbody tr.over td:first-child",
                                          "els => els.map(e => e.textContent)")
    request = json.loads((EXAMPLES / "satellite" / name).read_text())
    _, mapping = server.post("/api/mapping", request)
    if over_rows:
        assert "within every limit" not in headline, (headline, over_rows)
        for row in over_rows[:3]:
            assert row.replace("satellite: ", "satellite ") in headline, (row, headline)
    else:
        assert mapping["feasible"] == ("within every limit" in headline), headline
    if not mapping["feasible"]:
        assert headline.startswith("Not feasible"), headline


def two_runs_with_different_row_spacing(server) -> list[dict]:
    request = json.loads((EXAMPLES / "satellite" / "circumnavigation_3u.json").read_text())
    base = {"reference": {"type": "satellite", "satellite": request["satellite"], "lab": request["lab"]},
            "vehicle": {"preset": "os4"}, "controller": {"type": "integral_lqr"}}
    runs = []
    for rate in (1000, 400):
        status, body = server.post("/api/scenarios/validate", {**base, "physics_rate_hz": rate, "name": f"overlay {rate} Hz"})
        assert status == 200, body
        status, run = server.post("/api/runs", body["scenario"])
        assert status in (200, 201), run
        runs.append(run)
    # Same auto-like name on purpose: the legend must still tell them apart.
    return runs


def test_history_overlay_draws_runs_with_different_row_spacing(page, open_form, server, tmp_path):
    runs = two_runs_with_different_row_spacing(server)
    series = [server.get(f"/api/runs/{r['id']}/series")["series"]["t"] for r in runs]
    spacing = [round((t[-1] - t[0]) / (len(t) - 1), 6) for t in series]
    assert spacing[0] != spacing[1], spacing
    open_form(page)
    page.click("button[data-tab=history]")
    page.wait_for_selector("#tab-history[data-state=ready]")
    for r in runs:
        page.check(f'input[name=history-pick][value="{r["id"]}"]')
    page.click("#history-overlay")
    page.wait_for_function("() => document.querySelector('#tab-history').dataset.overlay === '2'")
    for plot in ("history-position-x", "history-error"):
        drawn = page.evaluate(f"""() => {{
          const u = document.querySelector('#{plot}').uplot;
          return u.data.slice(1).map(values => {{
            let segments = 0;
            for (let i = 1; i < values.length; i++) if (values[i] != null && values[i - 1] != null) segments++;
            return [segments, values.length];
          }});
        }}""")
        for segments, points in drawn:
            assert segments > 0.9 * points, (plot, drawn)
    legend = page.eval_on_selector_all("#history-position-x .u-legend .u-series th", "els => els.slice(1).map(e => e.textContent.trim())")
    assert len(set(legend)) == len(legend) == 2, legend
    page.screenshot(path=str(tmp_path / "history-overlay.png"), full_page=True)


def test_tuning_default_request_is_accepted_for_every_controller(page, open_form, server, console_errors):
    open_form(page)
    page.click("button[data-tab=tuning]")
    kinds = page.eval_on_selector_all("#tuning-controller option", "els => els.map(e => e.value)")
    assert {"lqr", "integral_lqr", "fuzzy", "geometric"} <= set(kinds), kinds
    for kind in kinds:
        page.select_option("#tuning-controller", kind)
        offered = page.eval_on_selector_all("#tuning-parameters input[data-parameter]", "els => els.map(e => e.dataset.parameter)")
        assert offered, kind
        if kind == "integral_lqr":  # the form's default integrates z only
            assert "integral_max.z" in offered and "integral_max.xy" not in offered and "integral_max.yaw" not in offered
        with page.expect_response(lambda r: r.url.endswith("/api/tuning") and r.request.method == "POST") as answer:
            page.click("#tuning-button")
        assert answer.value.status in (200, 201, 202), (kind, answer.value.text())
        job = answer.value.json()["id"]
        page.click("#tuning-cancel")
        page.wait_for_function("() => !document.querySelector('#tuning-button').disabled", timeout=120_000)
        assert server.get(f"/api/tuning/{job}")["status"] in ("cancelled", "done", "running", "queued")
    assert page.inner_text("#tuning-errors") == ""
    assert not console_errors


def test_selects_have_names_and_the_keyboard_reaches_load_and_tabs(page, open_form, console_errors):
    open_form(page)
    for name in ("Preset", "Maneuver", "Emulation mode", "Controller", "Quadrotor preset"):
        assert page.get_by_role("combobox", name=name, exact=True).count() == 1, name
    unnamed = page.evaluate("""() => [...document.querySelectorAll('#scenario-form select, #tab-tuning select, #tab-batch select')]
        .filter(s => !(s.labels && [...s.labels].some(l => l.textContent.trim())) && !s.getAttribute('aria-label')).map(s => s.name || s.id)""")
    assert not unnamed, unnamed
    # Load JSON…: Tab from the download button lands on the file input.
    page.focus("#download-scenario")
    page.keyboard.press("Tab")
    assert page.evaluate("() => document.activeElement.id") == "load-scenario"
    # Tabs: each controls its panel, the panel is labelled by it, arrows move between them.
    pairs = page.eval_on_selector_all("[role=tab]", "els => els.map(b => [b.id, b.getAttribute('aria-controls')])")
    for tab_id, panel in pairs:
        assert panel and page.get_attribute(f"#{panel}", "aria-labelledby") == tab_id
    page.focus("#tabbtn-results")
    page.keyboard.press("ArrowRight")
    assert page.evaluate("() => document.activeElement.id") == "tabbtn-compare"
    assert page.get_attribute("#tabbtn-compare", "aria-selected") == "true"
    assert page.is_visible("#tab-compare") and not page.is_visible("#tab-results")
    page.keyboard.press("End")
    assert page.evaluate("() => document.activeElement.id") == "tabbtn-live"
    assert not console_errors


def test_every_canvas_has_a_text_alternative(page, open_form, server):
    open_form(page)
    settle(page)
    run_and_fetch(page, server)
    missing = page.eval_on_selector_all("canvas", "els => els.filter(c => c.getAttribute('role') !== 'img' || !c.getAttribute('aria-label')).length")
    total = page.eval_on_selector_all("canvas", "els => els.length")
    assert total > 10 and missing == 0, (missing, total)
    small = page.evaluate("""() => [...document.querySelectorAll('.need-bar small')].map(e => parseFloat(getComputedStyle(e).fontSize)).filter(s => s < 12)""")
    assert not small, small


def test_a_server_that_stops_answering_is_not_the_forms_fault(page, open_form, server):
    open_form(page)
    settle(page)
    page.route("**/api/**", lambda route: route.abort())
    field(page, f"{SAT}.mass_kg").fill("4.5")  # a new document: the page must ask the server again
    page.click("#run-button")
    page.wait_for_function("() => document.querySelector('#tab-results').dataset.state === 'error'")
    text = page.inner_text("#run-state")
    assert "error in the form" not in text and "errors in the form" not in text, text
    assert "server" in text, text
    assert page.locator(".field.invalid").count() == 0
    assert "bad" in page.get_attribute("#server-status", "class")
    page.unroute("**/api/**")
    field(page, f"{SAT}.mass_kg").fill("4")
    settle(page)
    assert "ok" in page.get_attribute("#server-status", "class")
