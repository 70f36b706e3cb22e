"""The results tab shows what the emulation computes: the two verdicts (fidelity against the
satellite twin, maneuver against the plan) with their reasons, the twin's error, where the flight
left the volume, the twin's track beside the flown and planned ones in orbit units, and a run's
warnings; a diverged emulation reads as the emulation's own verdict word.

A real run is flown; the server's answer for it is then extended (``page.route``) with the fields
the trustworthy-emulation work adds (``emulation.fidelity``, ``maneuver``, ``reasons``,
``twin_error_percent``, ``twin_final_error_m``, ``left_flight_volume_at_s``, series
``twin_lvlh_*_m``, a run's ``warnings``), so these tests hold before and after that work lands.
"""
from __future__ import annotations

import json

from tests.browser.page_helpers import run_and_fetch, settle

FINDINGS = {
    "verdict": "degraded", "fidelity": "degraded", "maneuver": "achieved",
    "reasons": ["the flown track is 7.2 % of the maneuver size from the satellite twin (tolerance 5 %)",
                "the satellite's thrust saturated 12 % of the control steps"],
    "twin_error_percent": 7.2, "twin_final_error_m": 3.25, "left_flight_volume_at_s": 21.5,
}
WARNINGS = ["wind is set but the vehicle has no aerodynamic coefficients: it acts as a force only"]


def extend(page, run_id: str, emulation: dict, *, warnings=None, metrics=None, twin_offset_m=None) -> None:
    """Answer GET /api/runs/{id} (and its series) with the stored run plus the given fields."""
    def run_route(route):
        response = route.fetch()
        body = response.json()
        body["metrics"]["emulation"].update(emulation)
        body["metrics"].update(metrics or {})
        if warnings is not None:
            body["warnings"] = warnings
        route.fulfill(response=response, body=json.dumps(body), content_type="application/json")

    def series_route(route):
        response = route.fetch()
        body = response.json()
        s = body["series"]
        if twin_offset_m is not None:
            for axis, offset in zip("xyz", twin_offset_m):
                s[f"twin_lvlh_{axis}_m"] = [v + offset for v in s[f"lvlh_{axis}_m"]]
            body["columns"] = list(s)
        route.fulfill(response=response, body=json.dumps(body), content_type="application/json")

    page.route(f"**/api/runs/{run_id}", run_route)
    page.route(f"**/api/runs/{run_id}/series", series_route)


def open_run(page, run_id: str) -> None:
    page.evaluate(f"() => window.quadsat.openRun('{run_id}')")
    page.wait_for_function(f"() => document.querySelector('#tab-results').dataset.runId === '{run_id}'"
                           " && document.querySelector('#tab-results').dataset.state === 'ready'")


def test_findings_twin_track_and_warnings_are_shown(page, open_form, server, tmp_path):
    open_form(page)
    settle(page)
    run = run_and_fetch(page, server)
    assert page.locator("#run-findings li").count() == 0 or "fidelity" in run["metrics"]["emulation"]
    extend(page, run["id"], FINDINGS, warnings=WARNINGS, twin_offset_m=(0.5, -1.0, 0.25))
    open_run(page, run["id"])
    assert page.get_attribute("#run-verdict", "data-verdict") == "degraded"
    assert page.inner_text("#run-verdict").startswith("Degraded emulation")
    findings = page.inner_text("#run-findings")
    assert "Fidelity: degraded" in findings and "satellite twin" in findings
    assert "Maneuver: achieved" in findings
    assert "7.2 % of the maneuver size" in findings and "3.25 m" in findings
    assert "Left the flight volume at 21.5 s" in findings
    for reason in FINDINGS["reasons"]:
        assert reason in findings
    assert WARNINGS[0] in page.inner_text("#run-findings .run-warnings")
    # The twin's track beside the flown and planned ones (orbit metres), and their difference.
    legend = page.inner_text("#plot-orbit .xy-legend")
    assert "satellite twin" in legend and "planned" in legend and "mapped back" in legend
    twin_error = page.evaluate("() => document.querySelector('#plot-twin-error').uplot.data.slice(1).map(v => [Math.min(...v), Math.max(...v)])")
    for (lo, hi), offset in zip(twin_error, (0.5, -1.0, 0.25)):  # flown − twin = −offset at every row
        assert abs(lo + offset) < 1e-9 and abs(hi + offset) < 1e-9, (lo, hi, offset)
    page.screenshot(path=str(tmp_path / "results-findings.png"), full_page=True)


def test_without_the_new_fields_nothing_breaks(page, open_form, server):
    open_form(page)
    settle(page)
    run = run_and_fetch(page, server)
    em = run["metrics"]["emulation"]
    if "fidelity" in em:
        return  # the server computes them: the test above covers it
    assert page.is_hidden("#run-findings")
    assert page.locator("#plot-twin-error").count() == 0
    assert page.locator("#plot-orbit").count() == 1


def test_a_diverged_emulation_reads_as_its_verdict_word(page, open_form, server):
    open_form(page)
    settle(page)
    run = run_and_fetch(page, server)
    extend(page, run["id"], {"verdict": "degraded", "verdict_reason": "the flight stopped before the maneuver ended"},
           metrics={"diverged": True, "diverged_at_s": 25.43, "divergence_reason": "fly-away: 100 m from the reference"})
    open_run(page, run["id"])
    text = page.inner_text("#run-verdict")
    assert text.startswith("Degraded emulation"), text
    assert "diverged at 25.43 s" in text and "fly-away" in text
    assert page.get_attribute("#run-verdict", "data-verdict") == "degraded"
    assert "warn" in page.get_attribute("#run-verdict", "class")


def test_monte_carlo_shows_verdict_counts_and_the_twin_error_distribution(page, open_form, server):
    """Members extended with a twin error: its histogram is drawn over exactly those values."""
    open_form(page)
    page.fill(f'[name="reference.lab.flight_time_budget_s"]', "20")
    settle(page)
    twin = {}

    def members_route(route):
        response = route.fetch()
        body = response.json()
        for m in body["items"]:
            m["metrics"]["emulation"]["twin_error_percent"] = twin.setdefault(m["index"], 0.5 + 0.25 * m["index"])
        route.fulfill(response=response, body=json.dumps(body), content_type="application/json")

    page.route("**/api/batches/*/runs?*", members_route)
    page.click("button[data-tab=batch]")
    page.fill("#batch-runs", "8")
    page.click("#batch-button")
    page.wait_for_selector("#tab-batch[data-state=done]", timeout=180_000)
    assert page.locator("#batch-verdicts [data-verdict]").count() == 3
    counts = sum(int(t.split()[-1]) for t in page.locator("#batch-verdicts [data-verdict]").all_inner_texts())
    assert counts == 8
    hist = page.locator('#batch-histograms [data-metric="twin_error_percent"]')
    assert hist.count() == 1
    assert "satellite twin" in hist.inner_text() and "8 runs" in hist.inner_text()
    label = hist.locator("canvas").first.get_attribute("aria-label")
    assert f"from {min(twin.values()):g} to {max(twin.values()):g}" in label, label


def test_mapping_says_why_it_chose_its_time_scale(page, open_form):
    """A reason the mapping result carries for its λ_T (e.g. the loop's stability) is shown."""
    reason = "λ_T lowered to 0.0042 so the satellite loop stays stable at the 100 Hz control rate"

    def mapping_route(route):
        response = route.fetch()
        body = response.json()
        body["time_scale_reason"] = reason
        route.fulfill(response=response, body=json.dumps(body), content_type="application/json")

    page.route("**/api/mapping", mapping_route)
    open_form(page)
    assert reason in page.inner_text("#mapping-notes")


def test_batch_time_left_comes_from_the_recent_rate(page, open_form):
    open_form(page)
    got = page.evaluate("""() => import('/js/batch.js').then(m => [
        m.timeLeft([[0, 0], [36, 0]], 200),            // a pool starting: no rate, no estimate
        m.timeLeft([[40, 20], [50, 60]], 200),         // 4 members/s, 140 left: 35 s
        m.timeLeft([[0, 0]], 200)])""")
    assert got[0] is None and got[2] is None
    assert abs(got[1] - 35.0) < 1e-9
