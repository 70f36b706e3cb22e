"""The Monte Carlo tab with a formation in the form: it posts the formation Monte Carlo
(``POST /api/batches`` with ``formation``), and its results are per draw — the verdict counts the
page shows are the stored draws' ``formation_verdict`` counts, the table lists every stored draw.

Flights are kept short (a few lab seconds) and the draws few: compiled runs are slow on the shared
machine. Screenshots go to ``$QUADSAT_SHOTS`` (default /tmp/mcshots) to be looked at.
"""
from __future__ import annotations

import json
import os
from collections import Counter
from pathlib import Path

from tests.browser.page_helpers import LAB, field, mapping_updates, settle, wait_mapping_after
from tests.browser.test_formation_page import EXAMPLES, SHORT_FLIGHT_S, load_file, member_rows

SHOTS = Path(os.environ.get("QUADSAT_SHOTS", "/tmp/mcshots"))
RUNS = 3


def test_formation_monte_carlo_from_the_tab_flies_every_member_per_draw(page, open_form, server):
    path = EXAMPLES / "formation_docking.json"
    data = json.loads(path.read_text())
    n = len(data["satellites"])
    open_form(page)
    load_file(page, path)
    assert len(member_rows(page)) == n
    count = mapping_updates(page)
    field(page, f"{LAB}.flight_time_budget_s").fill(str(SHORT_FLIGHT_S))
    wait_mapping_after(page, count)
    settle(page)
    bodies: list[dict] = []
    page.on("request", lambda r: bodies.append(json.loads(r.post_data))
            if r.method == "POST" and r.url.endswith("/api/batches") else None)

    page.click("button[data-tab=batch]")
    note = page.locator("#batch-formation-note")
    assert note.is_visible() and "each draw flies every member" in note.inner_text()
    page.fill("#batch-runs", str(RUNS))
    page.fill("#batch-seed", "5")
    page.click("#batch-button")
    page.wait_for_selector("#tab-batch[data-state=done], #tab-batch[data-state=error], #tab-batch[data-state=failed]",
                           timeout=600_000)
    SHOTS.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(SHOTS / "formation-monte-carlo.png"), full_page=True)
    assert page.get_attribute("#tab-batch", "data-state") == "done", page.inner_text("#batch-state")

    # The page posted the formation (every member), not the shown member's scenario.
    assert len(bodies) == 1 and "scenario" not in bodies[0]
    sent = bodies[0]
    assert len(sent["formation"]["satellites"]) == n
    assert sent["monte_carlo"]["runs"] == RUNS and sent["monte_carlo"]["seed"] == 5

    batch_id = page.get_attribute("#tab-batch", "data-batch-id")
    stored = server.get(f"/api/batches/{batch_id}")
    assert stored["kind"] == "formation_monte_carlo" and stored["total"] == RUNS and stored["done"] == RUNS
    draws = server.get(f"/api/batches/{batch_id}/runs")["items"]
    assert len(draws) == RUNS
    # every draw flew every member
    assert all(len(d["metrics"]["members"]) == n for d in draws)

    # The verdict counts shown are the stored draws' formation verdicts.
    stored_counts = Counter(d["metrics"]["formation_verdict"] for d in draws)
    shown = {}
    for span in page.locator("#batch-verdicts [data-verdict]").all():
        word, number = span.inner_text().rsplit(" ", 1)
        shown[span.get_attribute("data-verdict")] = int(number)
    assert {"faithful", "degraded", "failed"} <= set(shown)
    assert {k: v for k, v in shown.items() if v} == dict(stored_counts)
    assert sum(shown.values()) == RUNS

    # One table row per stored draw, with its verdict; the histograms cover every draw.
    rows = page.locator("#batch-draws tbody tr")
    assert rows.count() == RUNS
    assert [rows.nth(k).get_attribute("data-verdict") for k in range(RUNS)] == \
        [d["metrics"]["formation_verdict"] for d in draws]
    for key in ("closest_approach_m", "min_lab_separation_m", "max_range_error_percent"):
        hist = page.locator(f'#batch-histograms [data-metric="{key}"]')
        assert hist.count() == 1 and f"{RUNS} runs" in hist.inner_text()
    # The separation line counts the stored draws below the mapping's limit.
    limit = page.evaluate("() => window.quadsat.mapping.min_separation_m")
    below = sum(d["metrics"]["min_lab_separation_m"] < limit for d in draws)
    assert int(page.get_attribute("#batch-separation", "data-below")) == below
    # The single-satellite extras (scatter against a factor, fly-a-member) are not drawn for draws.
    assert page.locator("#batch-member").count() == 0


def test_the_tab_says_it_flies_a_formation_only_while_the_form_holds_one(page, open_form):
    """One satellite: today's tab (no formation line, the scenario posted); a second member turns the
    line on and the posted body into the formation's; removing it turns both back."""
    open_form(page)
    settle(page)
    page.click("button[data-tab=batch]")
    note = page.locator("#batch-formation-note")
    assert not note.is_visible() and page.get_attribute("#tab-batch", "data-formation") == "false"
    count = mapping_updates(page)
    page.click("#member-add")
    wait_mapping_after(page, count)
    assert note.is_visible() and "(2 quadrotors" in note.inner_text()
    assert page.get_attribute("#tab-batch", "data-formation") == "true"
    body = page.evaluate("() => window.quadsat.batch.ctx.formationBatch()")
    assert len(body["formation"]["satellites"]) == 2 and "controller" in body
    count = mapping_updates(page)
    page.click("#member-list .member[data-member='1'] .member-remove")
    wait_mapping_after(page, count)
    settle(page)
    assert not note.is_visible() and page.get_attribute("#tab-batch", "data-formation") == "false"
