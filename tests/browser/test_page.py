"""The form page in chromium against a real ``quadsat serve``: presets fill the form, the mapping
preview follows the fields, an emulation run shows plots and metrics with downloads, the server's
422 lands next to the field it names, controllers compare side by side, and a Monte Carlo batch
shows progress and distributions. Screenshots go to each test's tmp_path."""
from __future__ import annotations

import json
import math

import pytest

from page_helpers import LAB, SAT, error_of, field, mapping_updates, wait_mapping_after


def number(page, selector) -> float:
    return float(page.inner_text(selector).split()[0])


def test_preset_fills_the_form_and_the_mapping_follows_the_fields(page, open_form, server, tmp_path):
    open_form(page)
    presets = server.get("/api/presets")["satellites"]
    # The preset picker fills mass, inertia, limits and altitude.
    before = mapping_updates(page)
    page.select_option("#satellite-preset", "smallsat_100kg")
    small = presets["smallsat_100kg"]
    assert float(field(page, f"{SAT}.mass_kg").input_value()) == pytest.approx(small["mass_kg"])
    assert float(field(page, f"{SAT}.altitude_km").input_value()) == pytest.approx(small["altitude_km"])
    assert float(field(page, f"{SAT}.inertia_kgm2.2.2").input_value()) == pytest.approx(small["inertia_kgm2"][2][2], rel=1e-9)
    assert float(field(page, f"{SAT}.thrust_max_n.0").input_value()) == pytest.approx(small["thrust_max_n"][0])
    wait_mapping_after(page, before)
    assert "Feasible" in page.inner_text("#mapping-verdict")
    lam_l = number(page, "#mapping-length-scale")
    lam_t = number(page, "#mapping-time-scale")
    # Units are shown on every field of the form.
    assert page.inner_text(f'.field[data-path="{SAT}.mass_kg"] .unit') == "kg"
    assert page.inner_text(f'.field[data-path="{LAB}.flight_time_budget_s"] .unit') == "s"
    empty_units = page.eval_on_selector_all(".form-panel .field .unit", "els => els.filter(e => !e.textContent.trim() && e.closest('.field').querySelector('input.num')).length")
    assert empty_units == 0

    # A smaller maneuver fits the volume with a larger length scale (typed, debounced).
    before = mapping_updates(page)
    field(page, f"{SAT}.maneuver.radial_amplitude_m").fill("10")
    wait_mapping_after(page, before)
    assert number(page, "#mapping-length-scale") == pytest.approx(5 * lam_l, rel=0.02)
    # λ_T is the budget over the maneuver duration: halving the budget halves it ...
    before = mapping_updates(page)
    field(page, f"{LAB}.flight_time_budget_s").fill("30")
    wait_mapping_after(page, before)
    assert number(page, "#mapping-time-scale") == pytest.approx(lam_t / 2, rel=1e-3)
    assert float(field(page, "duration_s").input_value()) == pytest.approx(30.0, rel=1e-6)
    # ... and a very short budget asks more acceleration than the tilt limit allows: infeasible,
    # with each reason listed and the exceeded rows marked in the table.
    before = mapping_updates(page)
    field(page, f"{LAB}.flight_time_budget_s").fill("0.5")
    wait_mapping_after(page, before)
    assert "Not feasible" in page.inner_text("#mapping-verdict")
    reasons = page.locator("#mapping-reasons li")
    assert reasons.count() >= 1
    limits = [reasons.nth(i).get_attribute("data-limit") for i in range(reasons.count())]
    assert "horizontal_acceleration" in limits
    assert page.locator("#mapping-checks tr.over").count() >= len(limits) - 2
    assert page.locator("#mapping-top canvas").count() == 1 and page.locator("#mapping-side canvas").count() == 1
    page.screenshot(path=str(tmp_path / "mapping_infeasible.png"), full_page=True)


def test_run_an_emulation_and_see_plots_metrics_and_downloads(page, open_form, server, tmp_path):
    open_form(page)
    page.select_option("#satellite-preset", "cubesat_1u")
    page.select_option("#controller-select", "lqr")
    page.click("#run-button")
    page.wait_for_selector("#tab-results[data-state=ready]", timeout=120_000)
    # Verdict and metrics table, with the emulation's orbit-side error first.
    run_id = page.get_attribute("#tab-results", "data-run-id")
    stored = server.get(f"/api/runs/{run_id}")
    emulation = stored["metrics"]["emulation"]
    assert emulation["verdict"] == "faithful"
    assert page.inner_text("#run-verdict").startswith("Faithful emulation")
    # The table shows what the server stored, and this feasible emulation tracks its orbit within 1 %.
    rms = page.locator('#metrics-table tr[data-metric="emulation.rms_error_m"] td.num')
    assert float(rms.inner_text()) == pytest.approx(emulation["rms_error_m"], rel=1e-3)
    assert 0 < emulation["rms_error_percent"] < 1.0
    energy = page.locator('#metrics-table tr[data-metric="energy_j"] td.num')
    assert float(energy.inner_text()) == pytest.approx(stored["metrics"]["energy_j"], rel=1e-3)
    # The paper's figures and the mapped-back orbit track, as interactive plots.
    for plot in ("plot-position-x", "plot-position-z", "plot-velocity", "plot-quaternion", "plot-rates",
                 "plot-thrust", "plot-torques", "plot-rotors", "plot-energy", "plot-orbit", "plot-orbit-error"):
        assert page.locator(f"#{plot} canvas").count() >= 1, plot
    series = server.get(f"/api/runs/{run_id}/series")["series"]
    # Hover read-out: the legend shows the stored series' value at the row under the cursor.
    over = page.locator("#plot-position-x .u-over")
    over.scroll_into_view_if_needed()
    box = over.bounding_box()
    page.mouse.move(box["x"] + box["width"] * 0.5, box["y"] + box["height"] * 0.5)
    legend = page.locator("#plot-position-x .u-legend .u-value")
    page.wait_for_function("el => el.textContent.trim() !== '–'", arg=legend.nth(1).element_handle())
    row = page.evaluate("() => document.querySelector('#plot-position-x').uplot.cursor.idx")
    assert 0.4 * len(series["t"]) < row < 0.6 * len(series["t"])  # the middle of the plot is the middle of the run
    assert float(legend.nth(0).inner_text()) == pytest.approx(series["t"][row], rel=1e-3)
    assert float(legend.nth(1).inner_text()) == pytest.approx(series["x"][row], rel=1e-3, abs=1e-12)
    assert float(legend.nth(2).inner_text()) == pytest.approx(series["x_ref"][row], rel=1e-3, abs=1e-12)
    # Zoom: dragging from 30 % to 60 % of the width narrows the time axis to about that window ...
    duration = series["t"][-1]
    scale = "() => { const s = document.querySelector('#plot-position-x').uplot.scales.x; return [s.min, s.max]; }"
    assert page.evaluate(scale) == pytest.approx([0, duration], abs=1e-9)
    page.mouse.move(box["x"] + box["width"] * 0.3, box["y"] + box["height"] * 0.5)
    page.mouse.down()
    page.mouse.move(box["x"] + box["width"] * 0.6, box["y"] + box["height"] * 0.5, steps=5)
    page.mouse.up()
    lo, hi = page.evaluate(scale)
    assert lo == pytest.approx(0.3 * duration, abs=0.02 * duration)
    assert hi == pytest.approx(0.6 * duration, abs=0.02 * duration)
    # ... and a double click restores the whole run.
    page.mouse.dblclick(box["x"] + box["width"] * 0.5, box["y"] + box["height"] * 0.5)
    assert page.evaluate(scale) == pytest.approx([0, duration], abs=1e-9)
    page.screenshot(path=str(tmp_path / "results.png"), full_page=True)

    # Downloads: the series CSV from the API and the scenario JSON the run was stored with.
    with page.expect_download() as download:
        page.click("#download-csv")
    csv = open(download.value.path()).read().splitlines()
    assert csv[0].startswith("t,x,y,z,vx,vy,vz,q0")
    assert len(csv) > 100
    with page.expect_download() as download:
        page.click("#download-run-scenario")
    scenario = json.loads(open(download.value.path()).read())
    assert scenario["reference"]["type"] == "satellite"
    assert scenario["reference"]["satellite"]["preset"] == "cubesat_1u", scenario["reference"]["satellite"]
    assert scenario["controller"]["type"] == "lqr"
    assert scenario["controller"]["tilt_max_deg"] == scenario["reference"]["lab"]["emulation_tilt_limit_deg"]
    assert stored["scenario"]["reference"] == scenario["reference"]

    # Loading that JSON back fills the form as it was.
    page.select_option("#satellite-preset", "smallsat_100kg")
    page.select_option("#controller-select", "integral_lqr")
    entry = next(c for c in server.get("/api/presets")["controllers"] if c["type"] == "integral_lqr")
    default_axes = (entry.get("default_settings") or entry["defaults"])["integral_axes"]
    shown = page.eval_on_selector_all('[name^="controller.integral_axes."]', "els => els.filter(e => e.checked).map(e => e.value)")
    assert sorted(shown) == sorted(default_axes)
    page.set_input_files("#load-scenario", download.value.path())
    page.wait_for_function("() => document.querySelector('#satellite-preset').value === 'cubesat_1u'")
    assert page.input_value("#controller-select") == "lqr"
    assert float(field(page, f"{SAT}.mass_kg").input_value()) == pytest.approx(scenario["reference"]["satellite"]["mass_kg"])
    assert page.locator('[name^="controller.integral_axes."]').count() == 0


def validated_errors(server, page) -> dict[str, str]:
    """What POST /api/scenarios/validate says about the document the page would send."""
    status, body = server.post("/api/scenarios/validate", page.evaluate("() => window.quadsat.requestDocument()"))
    assert status == 422, body
    return {e["field"]: e["message"] for e in body["errors"]}


def wait_error(page, path, words):
    page.wait_for_function(
        "([path, words]) => { const e = document.querySelector(`.field[data-path=\"${path}\"] .field-error`);"
        " return e && e.textContent.includes(words); }", arg=[path, words])


def test_validation_errors_show_next_to_their_field(page, open_form, server, tmp_path):
    open_form(page)
    runs_before = server.get("/api/runs?limit=1")["total"]
    # Typing a negative mass: the server's own words appear next to the field (debounced, no click).
    field(page, f"{SAT}.mass_kg").fill("-5")
    wait_error(page, f"{SAT}.mass_kg", "greater than or equal to 0.001")
    mass_error = error_of(page, f"{SAT}.mass_kg")
    assert mass_error.get_attribute("data-source") == "server"
    assert page.locator(f'.field[data-path="{SAT}.mass_kg"]').get_attribute("class").count("invalid") == 1
    server_words = validated_errors(server, page)
    assert [m for f, m in server_words.items() if f.endswith("mass_kg")] == [mass_error.inner_text()]
    # Run refuses to send it, and nothing is stored.
    page.click("#run-button")
    page.wait_for_selector("#tab-results[data-state=error]")
    assert "Not sent" in page.inner_text("#run-state")
    assert server.get("/api/runs?limit=1")["total"] == runs_before

    # Checks the JSON schema cannot carry come from the server too: an inertia no rigid body has ...
    field(page, f"{SAT}.mass_kg").fill("4")
    field(page, f"{SAT}.inertia_kgm2.2.2").fill("0.5")  # I3 > I1 + I2
    wait_error(page, f"{SAT}.inertia_kgm2", "triangle")
    assert error_of(page, f"{SAT}.mass_kg").inner_text() == ""
    assert error_of(page, f"{SAT}.inertia_kgm2").get_attribute("data-source") == "server"
    page.screenshot(path=str(tmp_path / "server_errors.png"), full_page=True)
    # ... and a control rate that does not divide the physics rate.
    field(page, f"{SAT}.inertia_kgm2.2.2").fill("0.006")
    field(page, "control_rate_hz").fill("300")
    wait_error(page, "control_rate_hz", "divide")
    assert error_of(page, f"{SAT}.inertia_kgm2").inner_text() == ""
    assert any("divide" in m for m in validated_errors(server, page).values())
    # Fixed: the marks go, and the run flies what the server completed.
    field(page, "control_rate_hz").fill("200")
    page.wait_for_function("() => document.querySelector('#scenario-form').dataset.validation === 'valid'")
    assert page.locator(".form-panel .field.invalid").count() == 0
    page.click("#run-button")
    page.wait_for_selector("#tab-results[data-state=ready]", timeout=120_000)
    stored = server.get(f"/api/runs/{page.get_attribute('#tab-results', 'data-run-id')}")
    assert stored["scenario"]["control_rate_hz"] == 200
    assert stored["scenario"]["reference"]["satellite"]["mass_kg"] == 4


def test_compare_controllers_side_by_side(page, open_form, server, tmp_path):
    open_form(page)
    page.click("button[data-tab=compare]")
    boxes = page.locator("input[name=compare-controller]").all()
    # Preselected: the registry's compared_by_default (served by GET /api/presets), nothing hard-coded.
    from sim_core.controllers.registry import REGISTRY

    assert [b.get_attribute("value") for b in boxes if b.is_checked()] == [
        t for t, e in REGISTRY.items() if e.compared_by_default and e.capabilities.satellite_emulation]
    for box in boxes:
        box.set_checked(box.get_attribute("value") in ("pd", "lqr"))
    page.click("#compare-button")
    page.wait_for_selector("#tab-compare[data-state=ready]", timeout=120_000)
    heads = page.locator("#compare-table thead th .col-label").all_inner_texts()
    assert heads == ["pd", "lqr"]
    row = page.locator('#compare-table tr[data-metric="energy_j"] td')
    assert row.count() == 2 and all(float(t) > 0 for t in row.all_inner_texts())
    assert page.locator('#compare-table tr[data-metric="emulation.rms_error_m"]').count() == 1
    # Every controller flew with the lab's emulation tilt limit.
    tilt = float(field(page, f"{LAB}.emulation_tilt_limit_deg").input_value())
    assert page.evaluate("() => window.quadsat.compare.lastRequest.controllers.map(c => c.tilt_max_deg)") == [tilt, tilt]
    for plot in ("compare-position-x", "compare-error", "compare-thrust"):
        assert page.locator(f"#{plot} canvas").count() >= 1
    legend = page.locator("#compare-position-x .u-legend .u-series").all_inner_texts()
    assert any("pd" in t for t in legend) and any("lqr" in t for t in legend)
    page.screenshot(path=str(tmp_path / "compare.png"), full_page=True)


def test_monte_carlo_batch_progress_and_distributions(page, open_form, server, tmp_path):
    open_form(page)
    field(page, f"{LAB}.flight_time_budget_s").fill("20")  # a short flight keeps the batch quick
    page.click("button[data-tab=batch]")
    page.fill("#batch-runs", "24")
    page.click("#batch-button")
    page.wait_for_selector("#tab-batch[data-state=done]", timeout=180_000)
    assert page.get_attribute("#batch-progress", "value") == page.get_attribute("#batch-progress", "max") == "24"
    assert "24 runs" in page.inner_text("#batch-summary")
    assert "done: 24 / 24" in page.inner_text("#batch-state")
    assert page.locator("#batch-box canvas").count() == 1
    hists = page.locator("#batch-histograms .plot-box")
    assert hists.count() >= 6
    titles = page.locator("#batch-histograms .plot-title").all_inner_texts()
    assert all(t.endswith("24 runs") for t in titles)
    # The members flew the 20 s flight the mapping gives for the edited budget.
    members = server.get(f"/api/batches/{page.get_attribute('#tab-batch', 'data-batch-id')}/runs?limit=1000")
    assert members["total"] == 24
    assert all(m["metrics"]["simulated_s"] == pytest.approx(20.0) for m in members["items"])
    # Each histogram is drawn, unless every run gave one value: then that value is said, no bar.
    for i in range(hists.count()):
        h = hists.nth(i)
        metric = h.get_attribute("data-metric")
        single = h.locator(".single-value")
        if single.count():
            values = {m["metrics"][metric] for m in members["items"]}
            assert len(values) == 1, (metric, values)
            assert float(single.inner_text().split()[2]) == pytest.approx(values.pop(), abs=1e-12)
        else:
            assert h.locator("canvas").count() == 1, metric
    # The satellite runs' verdicts, counted as the server stored them.
    stored = [m["metrics"]["emulation"]["verdict"] for m in members["items"]]
    for verdict in ("faithful", "degraded", "infeasible"):
        shown = page.inner_text(f'#batch-verdicts [data-verdict="{verdict}"]')
        assert shown == f"{verdict} {stored.count(verdict)}"
    # The main metric against the drawn mass, one dot per member.
    scatter = page.locator('#batch-scatter [data-factor="mass_scale"]')
    assert scatter.locator("canvas").count() == 1
    assert "24 runs" in scatter.inner_text()
    assert page.locator("#batch-scatter .plot-box").count() == 1  # only the mass was drawn
    # A member can be flown again for the live view: the worst is proposed, and it flies its own plant.
    worst = max(members["items"], key=lambda m: math.hypot(*m["metrics"]["rms_error_m"].values()))
    assert page.input_value("#batch-member-index") == str(worst["index"])
    page.click("#batch-member-live")
    page.wait_for_function("() => document.querySelector('#tab-batch').dataset.liveRun")
    again = server.get(f"/api/runs/{page.get_attribute('#tab-batch', 'data-live-run')}")
    spec = page.evaluate("() => window.quadsat.batch.lastSpec")
    status, drawn = server.post(f"/api/scenarios/expand?offset={worst['index']}&limit=1", spec)
    assert status == 200
    assert again["scenario"]["plant"] == drawn["members"][0]["plant"]
    assert again["metrics"]["rms_error_m"] == pytest.approx(worst["metrics"]["rms_error_m"], rel=1e-6)
    # A uniform distribution uses low and high only: its mean and std cannot be edited.
    page.check('[name="monte_carlo.inertia_scale.vary"]')
    page.select_option('[name="monte_carlo.inertia_scale.distribution"]', "uniform")
    assert page.is_disabled('[name="monte_carlo.inertia_scale.std"]')
    assert page.is_disabled('[name="monte_carlo.inertia_scale.mean"]')
    assert page.is_enabled('[name="monte_carlo.inertia_scale.low"]')
    page.select_option('[name="monte_carlo.inertia_scale.distribution"]', "normal")
    assert page.is_enabled('[name="monte_carlo.inertia_scale.std"]')
    page.uncheck('[name="monte_carlo.inertia_scale.vary"]')
    page.screenshot(path=str(tmp_path / "batch.png"), full_page=True)
    # A bad batch spec is refused next to its field, in the server's words.
    page.fill("#batch-runs", "0")
    page.click("#batch-button")
    page.wait_for_selector("#tab-batch[data-state=error]")
    assert "greater than or equal to 1" in page.inner_text('[data-path="monte_carlo.runs"] .field-error')
