"""A stored formation in the Stored runs tab: its member runs show as ONE row for the formation
(its name, how many satellites, the stored formation verdict), beside the ordinary rows; opened,
the results tab shows the formation as after flying it (its stored verdict, closest approach and
pairs, the same page as ``POST /api/runs``'s answer rendered); deleted, the formation goes with
all its member runs and the ordinary run stays.

The formation is the inspection example with a short lab flight at a lower physics rate (as in
tests/test_formation_server.py): the test checks the tab, the flight's fidelity is sim_core's.
Screenshots go to ``$QUADSAT_SHOTS`` (default /tmp/f3shots) to be looked at.
"""
from __future__ import annotations

import os
import urllib.error
import urllib.request
from pathlib import Path

from tests.browser.test_formation_page import _fmt
from tests.test_formation_server import RATE_HZ, short_formation

SHOTS = Path(os.environ.get("QUADSAT_SHOTS", "/tmp/f3shots"))
ORDINARY = {"controller": {"type": "pd"}, "reference": {"type": "hover", "position_m": [0, 0, 1]},
            "duration_s": 0.5, "name": "a run of its own beside the formation"}


def status_of(server, path: str) -> int:
    try:
        with urllib.request.urlopen(server.url + path, timeout=30) as r:
            return r.status
    except urllib.error.HTTPError as exc:
        return exc.code


def results_shown(page) -> dict:
    """What the results tab shows of a formation: verdict, facts, pair and member rows."""
    return page.evaluate("""() => ({
        verdict: document.querySelector('#run-verdict').dataset.verdict,
        headline: document.querySelector('#run-verdict').textContent,
        closest: document.querySelector('#formation-closest-approach').textContent,
        facts: document.querySelector('#formation-facts').innerText,
        pairs: [...document.querySelectorAll('#formation-pairs tr[data-pair]')].map(r => [r.dataset.pair, ...[...r.cells].map(c => c.textContent)]),
        members: [...document.querySelectorAll('#formation-members tr[data-run-id]')].map(r => r.dataset.runId),
        rangePlots: [...document.querySelectorAll('[id^=plot-pair-range-]')].map(b => b.dataset.pair),
        formation: document.querySelector('#tab-results').dataset.formation,
    })""")


def wait_results(page, run_id: str) -> None:
    page.wait_for_function(f"() => {{ const t = document.querySelector('#tab-results');"
                           f" return t.dataset.runId === '{run_id}' && t.dataset.state === 'ready'; }}", timeout=120_000)


def test_a_formation_is_one_row_that_opens_and_deletes_the_formation(page, open_form, server):
    status, posted = server.post("/api/runs", {"formation": short_formation(), "controller": "integral_lqr",
                                               "physics_rate_hz": RATE_HZ, "name": "inspection for the history"})
    assert status == 201, posted
    status, own = server.post("/api/runs", ORDINARY)
    assert status == 201, own
    formation_id, member_ids = posted["id"], posted["member_run_ids"]
    stored = server.get(f"/api/runs/{formation_id}")
    n = len(stored["members"])
    assert n >= 2 and stored["member_run_ids"] == member_ids

    # What the results tab shows for the formation's POST answer (the page after flying it).
    open_form(page)
    page.evaluate("run => window.quadsat.showFormationRun(run, null)", posted)
    wait_results(page, formation_id)
    after_flying = results_shown(page)

    page.click("button[data-tab=history]")
    page.wait_for_selector("#tab-history[data-state=ready]")
    listed = server.get("/api/runs?limit=50")["items"]
    assert sorted(i["id"] for i in listed if i["formation_id"] == formation_id) == sorted(member_ids)
    # One row per formation and per run of its own: no member run has a row of its own.
    formations = {i["formation_id"] for i in listed if i["formation_id"] is not None}
    ordinary = [i["id"] for i in listed if i["formation_id"] is None]
    rows = page.evaluate("() => [...document.querySelectorAll('#history-table tbody tr')].map(r => "
                         "({id: r.dataset.runId, formation: r.dataset.formation === 'true'}))")
    assert sorted(r["id"] for r in rows if r["formation"]) == sorted(formations)
    assert sorted(r["id"] for r in rows if not r["formation"]) == sorted(ordinary)
    assert not {r["id"] for r in rows} & set(member_ids)
    row = page.locator(f'#history-table tr[data-run-id="{formation_id}"]')
    assert row.count() == 1 and row.get_attribute("data-formation") == "true"
    assert page.locator(f'#history-table tr[data-run-id="{own["id"]}"]').count() == 1
    text = row.inner_text()
    assert stored["name"] in text and f"formation of {n} satellites" in text
    assert row.locator('[data-field="verdict"]').inner_text() == stored["formation"]["formation_verdict"]
    maneuvers = {s["maneuver"]["type"].replace("_", " ") for s in stored["request"]["satellites"]}
    assert set(row.locator('[data-field="maneuver"]').inner_text().split(" + ")) == maneuvers
    assert "member runs of" in page.inner_text("#history-state")
    SHOTS.mkdir(parents=True, exist_ok=True)
    page.locator("#tab-history").screenshot(path=str(SHOTS / "history-formation.png"))
    # A formation row is left out of overlays, and its tooltip says so.
    pick = row.locator("input[name=history-pick]")
    assert "left out of overlays" in pick.get_attribute("title")
    pick.check()
    page.check(f'#history-table tr[data-run-id="{own["id"]}"] input[name=history-pick]')
    page.click("#history-overlay")
    assert "left out of overlays" in page.inner_text("#history-state")
    pick.uncheck()
    page.uncheck(f'#history-table tr[data-run-id="{own["id"]}"] input[name=history-pick]')

    # Opened, the results tab shows the formation: its stored verdict, closest approach and pairs.
    page.evaluate("() => { document.querySelector('#tab-results').dataset.runId = ''; }")
    row.locator(".history-open").click()
    wait_results(page, formation_id)
    shown = results_shown(page)
    assert shown["formation"] == "true" and page.url.endswith(f"#run={formation_id}")
    f = stored["formation"]
    assert shown["verdict"] == f["formation_verdict"]
    assert shown["closest"].startswith(_fmt(f["closest_approach_m"]))
    pairs = f["pairs"]  # each pair's verdict and closest approach; stored["pairs"]: their range series
    assert [p[0] for p in shown["pairs"]] == ["-".join(map(str, p["members"])) for p in pairs]
    assert [p[3] for p in shown["pairs"]] == [_fmt(p["closest_approach_m"]) for p in pairs]
    assert [p[-1] for p in shown["pairs"]] == [p["verdict"] for p in pairs]
    assert shown["rangePlots"] == ["-".join(map(str, p["members"])) for p in stored["pairs"]]
    assert shown["members"] == member_ids
    assert shown == after_flying  # the same page as the formation's POST answer gave
    page.locator("#tab-results").screenshot(path=str(SHOTS / "history-formation-opened.png"))

    # Deleted: the formation and every member run are gone, the run of its own is kept.
    page.click("button[data-tab=history]")
    page.wait_for_selector("#tab-history[data-state=ready]")
    page.locator(f'#history-table tr[data-run-id="{formation_id}"] .history-delete').click()
    page.wait_for_function(f"() => !document.querySelector('#history-table tr[data-run-id=\"{formation_id}\"]')"
                           " && document.querySelector('#history-state').textContent.startsWith('deleted')")
    assert "1 formation with its member runs" in page.inner_text("#history-state")
    assert status_of(server, f"/api/runs/{formation_id}") == 404
    assert [status_of(server, f"/api/runs/{m}") for m in member_ids] == [404] * n
    assert server.get(f"/api/runs/{own['id']}")["id"] == own["id"]
    left = server.get("/api/runs?limit=500")["items"]
    assert not [i for i in left if i["formation_id"] == formation_id or i["id"] in member_ids]
    assert page.locator(f'#history-table tr[data-run-id="{own["id"]}"]').count() == 1
