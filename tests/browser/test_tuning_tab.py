"""The Tuning tab reaches the server and back: choose a controller and a tiny seeded search in the page,
start it, and read from ``GET /api/tuning/{id}`` that the stored job is the search the page asked for
(controller, trials, population, seed, plants, the parameter left unticked held fixed) and that the
front the page draws has one point per stored Pareto point; then "Use" a point of the front and fly
the form: the stored run's controller is that point's settings, not the form's earlier controller."""
from __future__ import annotations

import pytest

from page_helpers import LAB, field, mapping_updates, run_and_fetch, settle, wait_mapping_after

CONTROLLER = "lqr"  # the form starts on integral_lqr, so "Use" must change the controller type too
TRIALS = 6
POPULATION = 3      # two generations
RUNS = 2            # Monte Carlo plants per candidate
SEED = 11
FIXED = "u_max.U1"  # unticked in the page: held at the untuned value


def _close(a, b) -> bool:
    """Settings equal, floats to a relative 1e-9 (JSON round trips)."""
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_close(a[k], b[k]) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_close(x, y) for x, y in zip(a, b))
    if isinstance(a, float) or isinstance(b, float):
        return isinstance(a, (int, float)) and isinstance(b, (int, float)) and a == pytest.approx(b, rel=1e-9)
    return a == b


def test_tuning_tab_runs_the_search_it_shows_and_uses_a_point(page, open_form, server):
    open_form(page)
    before = mapping_updates(page)
    field(page, f"{LAB}.flight_time_budget_s").fill("3")  # a 3 s flight
    wait_mapping_after(page, before)
    settle(page)
    assert page.input_value("#controller-select") != CONTROLLER

    page.click('.tabs button[data-tab="tuning"]')
    assert page.is_visible("#tab-tuning") and page.is_hidden("#tab-results")
    page.select_option("#tuning-controller", CONTROLLER)
    for name, value in (("trials", TRIALS), ("population", POPULATION), ("runs", RUNS), ("seed", SEED)):
        page.fill(f"#tuning-{name}", str(value))
    # The controller's search space comes from the registry (GET /api/presets): one box per parameter.
    declared = next(r for r in server.get("/api/presets")["controllers"] if r["type"] == CONTROLLER)["search_space"]
    boxes = page.eval_on_selector_all("#tuning-parameters input[data-parameter]", "els => els.map(e => e.dataset.parameter)")
    assert boxes == [p["name"] for p in declared]
    page.uncheck(f'#tuning-parameters input[data-parameter="{FIXED}"]')

    with page.expect_response(lambda r: r.url.endswith("/api/tuning") and r.request.method == "POST") as answer:
        page.click("#tuning-button")
    assert answer.value.status == 202, answer.value.text()
    job_id = answer.value.json()["id"]
    page.wait_for_function(
        "() => /^(done|failed|cancelled)/.test(document.querySelector('#tuning-state').textContent)", timeout=120_000)
    assert page.inner_text("#tuning-state").startswith("done"), page.inner_text("#tuning-state")

    job = server.get(f"/api/tuning/{job_id}")
    assert job["status"] == "done" and job["total"] == TRIALS and job["done"] == TRIALS
    result = job["result"]
    assert result["controller"] == CONTROLLER and result["seed"] == SEED and result["population"] == POPULATION
    assert result["monte_carlo"]["runs"] == RUNS and result["monte_carlo"]["seed"] == SEED
    assert len(result["trials"]) == TRIALS
    assert [o["name"] for o in result["objectives"]] == ["rms_error", "excess_energy"]
    space = {p["name"]: p for p in result["search_space"]}
    assert space[FIXED]["fixed"] == pytest.approx(space[FIXED]["default"])
    assert all(p["fixed"] is None for name, p in space.items() if name != FIXED)
    # the job flew the form's scenario (the 3 s emulation), with the tuned controller type
    assert result["scenario"]["reference"]["lab"]["flight_time_budget_s"] == 3
    assert result["default"]["settings"]["type"] == CONTROLLER

    pareto = result["pareto"]
    assert pareto, "no feasible design on the front"
    assert page.locator("#tuning-plot svg .front-point").count() == len(pareto)
    assert page.locator("#tuning-plot svg .default-point").count() == 1
    assert page.locator('#tuning-table button[data-action="use"]').count() == len(pareto)
    shown_trials = page.eval_on_selector_all("#tuning-table tbody tr", "rows => rows.slice(1).map(r => r.cells[1].textContent)")
    assert shown_trials == [str(p["trial"]) for p in pareto]

    # "Use" a front point whose settings differ from the untuned design's (this seed's front has one).
    tuned = [k for k, p in enumerate(pareto) if not _close(p["settings"], result["default"]["settings"])]
    assert tuned, "every front point is the untuned design"
    k = tuned[-1]
    page.click(f'#tuning-table button[data-action="use"][data-point="{k}"]')
    assert page.inner_text("#tuning-actions") == f"Point {k} is now the form's controller."
    assert page.input_value("#controller-select") == CONTROLLER
    settle(page)
    stored = run_and_fetch(page, server)
    flown = stored["scenario"]["controller"]
    assert _close(flown, pareto[k]["settings"]), (flown, pareto[k]["settings"])
