"""What a run's results tell the user, checked against what the server stored: the emulation
verdict's colour (faithful green, degraded amber, infeasible red), nothing of the previous run on
screen while the next computes, axis labels that are distinct and fit, no horizontal overflow at
1400 px and 420 px, the compare table's "best" only for clear winners, and ``/docs`` rendering its
operations with every request to anything but the server blocked."""
from __future__ import annotations

import re

import pytest

from page_helpers import LAB, SAT, field, run_and_fetch, settle

LOWER_IS_BETTER = re.compile(r"error|energy|saturation|rotor_speed|deviation|lag|overshoot|settling")
COLOUR_CLASS = {"faithful": "ok", "degraded": "warn", "infeasible": "bad"}


def no_horizontal_overflow(page) -> tuple[int, int]:
    return page.evaluate("() => [document.documentElement.scrollWidth, window.innerWidth]")


def test_verdict_colour_follows_the_stored_verdict(page, open_form, server, tmp_path):
    open_form(page)
    field(page, f"{LAB}.flight_time_budget_s").fill("30")
    settle(page)
    good = run_and_fetch(page, server)
    verdict = good["metrics"]["emulation"]["verdict"]
    assert verdict == "faithful"
    assert page.get_attribute("#run-verdict", "data-verdict") == "faithful"
    assert "ok" in page.get_attribute("#run-verdict", "class").split()
    assert page.inner_text("#run-verdict").startswith("Faithful")
    colour = page.eval_on_selector("#run-verdict", "e => getComputedStyle(e).color")
    assert colour == "rgb(30, 123, 52)"  # --ok, green
    # A 5 s budget squeezes the maneuver past the quadrotor's limits: not a green "Completed".
    field(page, f"{LAB}.flight_time_budget_s").fill("5")
    settle(page)
    page.wait_for_function("() => document.querySelector('#mapping-verdict').textContent.includes('Not feasible')")
    bad = run_and_fetch(page, server)
    verdict = bad["metrics"]["emulation"]["verdict"]
    assert verdict in ("degraded", "infeasible")
    assert page.get_attribute("#run-verdict", "data-verdict") == verdict
    assert COLOUR_CLASS[verdict] in page.get_attribute("#run-verdict", "class").split()
    assert "ok" not in page.get_attribute("#run-verdict", "class").split()
    assert page.inner_text("#run-verdict").startswith(verdict.capitalize())
    if bad["metrics"]["emulation"].get("verdict_reason"):
        assert bad["metrics"]["emulation"]["verdict_reason"] in page.inner_text("#run-verdict")
    # The orbit-track plot's range holds both tracks, the deviating flown one included.
    series = server.get(f"/api/runs/{bad['id']}/series")["series"]
    home = page.evaluate("() => document.querySelector('#plot-orbit').xy.home()")
    along, radial = series["lvlh_y_m"], series["lvlh_x_m"]
    assert home["x0"] <= min(along) and max(along) <= home["x1"]
    assert home["y0"] <= min(radial) and max(radial) <= home["y1"]
    page.screenshot(path=str(tmp_path / "verdict.png"))


def test_old_results_leave_while_a_run_computes(page, open_form, server):
    open_form(page)
    settle(page)
    first = run_and_fetch(page, server)
    assert page.locator("#result-plots canvas").count() > 5
    # Hold the next POST /api/runs until the page has been looked at.
    held = []
    page.route("**/api/runs", lambda route: held.append(route) if route.request.method == "POST" else route.continue_())
    page.click("#run-button")
    page.wait_for_function("() => document.querySelector('#tab-results').dataset.state === 'busy'")
    page.wait_for_function("() => document.querySelector('#run-state').textContent.includes('simulating')")
    assert page.is_hidden("#run-summary") and page.is_hidden("#metrics-table")
    assert page.locator("#result-plots *").count() == 0
    assert page.get_attribute("#tab-results", "data-run-id") is None
    assert first["id"] not in page.inner_text("#tab-results")
    assert len(held) == 1
    held[0].continue_()
    page.wait_for_selector("#tab-results[data-state=ready]", timeout=120_000)
    assert page.get_attribute("#tab-results", "data-run-id") != first["id"]


def test_axis_labels_are_distinct_and_zero_signals_stay_flat(page, open_form, server):
    open_form(page)
    settle(page)
    stored = run_and_fetch(page, server)
    series = server.get(f"/api/runs/{stored['id']}/series")["series"]
    cross_track = max(abs(v) for v in series["lvlh_z_m"])
    axes = page.evaluate("""() => [...document.querySelectorAll('#result-plots .plot-box')].filter(b => b.uplot).map(b => ({
        id: b.id, labels: b.uplot.axes.map(a => a._values || []), y: [b.uplot.scales.y.min, b.uplot.scales.y.max],
        size: b.uplot.axes[1]._size, width: (() => { const c = document.createElement('canvas').getContext('2d');
          c.font = b.uplot.axes[1].font[0]; return Math.max(0, ...(b.uplot.axes[1]._values || []).map(v => c.measureText(v).width)); })() }))""")
    assert len(axes) >= 8
    for a in axes:
        for labels in a["labels"]:
            assert len(set(labels)) == len(labels), (a["id"], labels)
        assert a["size"] >= a["width"], a  # the axis is as wide as its widest label: nothing clipped
    # The default circumnavigation plans no cross-track motion; with the real vehicle (rotor drag,
    # motor lag) its flown cross-track track is tiny but not numerically zero, and is drawn as it is.
    # A numerically zero signal is drawn flat in [-1, 1], not magnified to fill the plot.
    cross = [a for a in axes if a["id"] == "plot-orbit-cross"]
    assert cross
    if cross_track < 1e-12:
        assert cross[0]["y"] == [-1, 1]
    assert page.evaluate("() => import('/js/plots.js').then(m => m.seriesRange(-1e-15, 2e-15))") == [-1, 1]
    labels = page.evaluate("() => import('/js/plots.js').then(m => [m.tickLabels([1.6495, 1.65, 1.6505]), m.tickLabels([6.377, 6.3771, 6.3772]), m.tickLabels([-2.5e-4, 0, 2.5e-4])])")
    assert labels == [["1.6495", "1.6500", "1.6505"], ["6.3770", "6.3771", "6.3772"], ["-2.5e-4", "0", "2.5e-4"]]


@pytest.mark.parametrize("width", [1400, 420])
def test_no_horizontal_overflow(page, open_form, server, width, tmp_path):
    page.set_viewport_size({"width": width, "height": 900})
    open_form(page)
    settle(page)
    run_and_fetch(page, server)
    scroll, inner = no_horizontal_overflow(page)
    assert scroll <= inner, (scroll, inner)
    # Inputs keep a usable width (the thrust vector's components are no slivers).
    narrowest = page.eval_on_selector_all(f'[name^="{SAT}.thrust_max_n."]', "els => Math.min(...els.map(e => e.getBoundingClientRect().width))")
    assert narrowest >= 60
    page.click("button[data-tab=compare]")
    for box in page.locator("input[name=compare-controller]").all():
        box.set_checked(box.get_attribute("value") in ("pd", "lqr", "integral_lqr", "fuzzy", "geometric"))
    page.click("#compare-button")
    page.wait_for_selector("#tab-compare[data-state=ready]", timeout=180_000)
    scroll, inner = no_horizontal_overflow(page)
    assert scroll <= inner, (scroll, inner)
    page.screenshot(path=str(tmp_path / f"compare-{width}.png"), full_page=True)


def test_compare_best_is_a_clear_winner_and_explained(page, open_form, server):
    open_form(page)
    settle(page)
    page.click("button[data-tab=compare]")
    for box in page.locator("input[name=compare-controller]").all():
        box.set_checked(box.get_attribute("value") in ("pd", "lqr", "integral_lqr", "geometric"))
    page.click("#compare-button")
    page.wait_for_selector("#tab-compare[data-state=ready]", timeout=180_000)
    note = page.inner_text("#compare-note")
    assert "1 %" in note and "lower is better" in note
    rows = page.locator("#compare-table tbody tr")
    marked = 0
    for i in range(rows.count()):
        row = rows.nth(i)
        cells = row.locator("td")
        texts = cells.all_inner_texts()
        values = []
        for t in texts:
            try:
                values.append(float(t))
            except ValueError:
                values.append(None)
        best = [j for j in range(cells.count()) if "best" in (cells.nth(j).get_attribute("class") or "")]
        finite = sorted(v for v in values if v is not None)
        if best:
            marked += 1
            assert len(best) == 1
            winner = values[best[0]]
            assert winner == finite[0]
            # shown values are rounded to 4 digits: a clear win survives the rounding
            assert finite[1] - winner > 0.009 * max(abs(winner), abs(finite[1])), (row.get_attribute("data-metric"), values)
        elif LOWER_IS_BETTER.search(row.get_attribute("data-metric")) and len(finite) >= 2:
            # no mark: then no clear winner either (2 % leaves room for the shown rounding)
            assert finite[1] - finite[0] <= 0.02 * max(abs(finite[0]), abs(finite[1])), (row.get_attribute("data-metric"), values)
    assert marked >= 1
    # A member of the comparison goes to the live view: flown again as a stored run with that controller.
    request = page.evaluate("() => window.quadsat.compare.lastRequest")
    page.click('#compare-table th button.compare-live[data-member="1"]')
    page.wait_for_function("() => document.querySelector('#tab-compare').dataset.liveRun")
    stored = server.get(f"/api/runs/{page.get_attribute('#tab-compare', 'data-live-run')}")
    assert stored["scenario"]["controller"] == request["controllers"][1]
    assert stored["scenario"]["reference"] == request["scenario"]["reference"]
    assert "playing in the live 3D view" in page.inner_text("#compare-state")


def test_api_docs_render_offline(page, server, tmp_path):
    blocked = []

    def only_the_server(route):
        if route.request.url.startswith(server.url):
            route.continue_()
        else:
            blocked.append(route.request.url)
            route.abort()

    page.route("**/*", only_the_server)
    page.goto(server.url + "/docs")
    page.wait_for_selector(".opblock", timeout=30_000)
    paths = page.locator(".opblock-summary-path").all_inner_texts()
    assert "/api/runs" in paths and "/api/scenarios/validate" in paths and "/api/mapping" in paths
    assert page.locator(".opblock").count() >= 15
    assert not [u for u in blocked if not u.startswith("data:")], blocked
    page.screenshot(path=str(tmp_path / "docs.png"))
