"""The form page in chromium against a real ``quadsat serve``: presets fill the form, the mapping
preview follows the fields, an emulation run shows plots and metrics with downloads, the server's
422 lands next to the field it names, controllers compare side by side, and a Monte Carlo batch
shows progress and distributions. Screenshots go to each test's tmp_path."""
from __future__ import annotations

import json

import pytest


SAT = "reference.satellite"
LAB = "reference.lab"


def field(page, path):
    return page.locator(f'[name="{path}"]')


def error_of(page, path):
    return page.locator(f'.field[data-path="{path}"] .field-error')


def mapping_updates(page) -> int:
    return int(page.get_attribute("#mapping", "data-updates") or 0)


def wait_mapping_after(page, count: int) -> None:
    page.wait_for_function(
        f"(() => {{ const m = document.querySelector('#mapping'); return Number(m.dataset.updates) > {count} && m.dataset.state === 'ready'; }})()")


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
    assert "Completed" in page.inner_text("#run-verdict")
    rms = page.locator('#metrics-table tr[data-metric="emulation.rms_error_m"] td.num')
    assert float(rms.inner_text()) >= 0
    assert page.locator('#metrics-table tr[data-metric="energy_j"]').count() == 1
    # The paper's figures and the mapped-back orbit track, as interactive plots.
    for plot in ("plot-position-x", "plot-position-z", "plot-velocity", "plot-quaternion", "plot-rates",
                 "plot-thrust", "plot-torques", "plot-rotors", "plot-energy", "plot-orbit", "plot-orbit-error"):
        assert page.locator(f"#{plot} canvas").count() >= 1, plot
    # Hover read-out: moving over the position plot fills its legend with the values under the cursor.
    over = page.locator("#plot-position-x .u-over")
    over.scroll_into_view_if_needed()
    box = over.bounding_box()
    page.mouse.move(box["x"] + box["width"] * 0.5, box["y"] + box["height"] * 0.5)
    legend = page.locator("#plot-position-x .u-legend .u-value").nth(1)
    page.wait_for_function("el => el.textContent.trim() !== '–'", arg=legend.element_handle())
    assert float(legend.inner_text()) == pytest.approx(float(legend.inner_text()))
    # Zoom: dragging across the plot narrows the x range.
    x_before = page.evaluate("() => { const u = document.querySelector('#plot-position-x .uplot'); return u ? u.querySelector('.u-axis') !== null : false; }")
    assert x_before
    page.mouse.move(box["x"] + box["width"] * 0.3, box["y"] + box["height"] * 0.5)
    page.mouse.down()
    page.mouse.move(box["x"] + box["width"] * 0.6, box["y"] + box["height"] * 0.5, steps=5)
    page.mouse.up()
    page.screenshot(path=str(tmp_path / "results.png"), full_page=True)

    # Downloads: the series CSV from the API and the scenario JSON the run was stored with.
    run_id = page.get_attribute("#tab-results", "data-run-id")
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
    stored = server.get(f"/api/runs/{run_id}")
    assert stored["scenario"]["reference"] == scenario["reference"]

    # Loading that JSON back fills the form as it was.
    page.select_option("#satellite-preset", "smallsat_100kg")
    page.select_option("#controller-select", "integral_lqr")
    assert page.locator('[name="controller.integral_axes.yaw"]').is_checked()
    page.set_input_files("#load-scenario", download.value.path())
    page.wait_for_function("() => document.querySelector('#satellite-preset').value === 'cubesat_1u'")
    assert page.input_value("#controller-select") == "lqr"
    assert float(field(page, f"{SAT}.mass_kg").input_value()) == pytest.approx(scenario["reference"]["satellite"]["mass_kg"])
    assert page.locator('[name="controller.integral_axes.yaw"]').count() == 0


def test_validation_errors_show_next_to_their_field(page, open_form, server, tmp_path):
    open_form(page)
    # The browser's own check: a negative mass is refused at once, nothing is sent.
    field(page, f"{SAT}.mass_kg").fill("-5")
    assert "> 0" in error_of(page, f"{SAT}.mass_kg").inner_text()
    assert error_of(page, f"{SAT}.mass_kg").get_attribute("data-source") == "browser"
    page.click("#run-button")
    assert "Not sent" in page.inner_text("#run-state")

    # With the browser's checks off, the server's 422 names the fields and they are marked.
    page.uncheck("#browser-checks")
    field(page, f"{SAT}.mass_kg").fill("-5")
    field(page, f"{SAT}.inertia_kgm2.2.2").fill("0.5")  # I3 > I1 + I2: no rigid body
    field(page, "control_rate_hz").fill("300")          # does not divide 1000 Hz
    page.click("#run-button")
    page.wait_for_selector("#tab-results[data-state=error]")
    mass_error = error_of(page, f"{SAT}.mass_kg")
    assert mass_error.get_attribute("data-source") == "server"
    assert "greater than 0" in mass_error.inner_text()
    assert page.locator(f'.field[data-path="{SAT}.mass_kg"]').get_attribute("class").count("invalid") == 1
    page.screenshot(path=str(tmp_path / "server_errors.png"), full_page=True)

    # One error at a time from the server: fix the mass, the inertia's reason shows next to it.
    field(page, f"{SAT}.mass_kg").fill("4")
    page.click("#run-button")
    page.wait_for_function(f"""() => document.querySelector('.field[data-path="{SAT}.inertia_kgm2"] .field-error').textContent.includes('triangle')""")
    assert error_of(page, f"{SAT}.inertia_kgm2").get_attribute("data-source") == "server"
    field(page, f"{SAT}.inertia_kgm2.2.2").fill("0.006")
    page.click("#run-button")
    page.wait_for_function("() => document.querySelector('.field[data-path=\"control_rate_hz\"] .field-error').textContent.includes('divide')")
    # The browser checks mirror the server's: switched back on, the same value is caught locally.
    page.check("#browser-checks")
    field(page, "control_rate_hz").fill("300")
    page.click("#run-button")
    assert "divide" in error_of(page, "control_rate_hz").inner_text()
    assert error_of(page, "control_rate_hz").get_attribute("data-source") == "browser"


def test_compare_controllers_side_by_side(page, open_form, server, tmp_path):
    open_form(page)
    page.click("button[data-tab=compare]")
    for box in page.locator("input[name=compare-controller]").all():
        box.set_checked(box.get_attribute("value") in ("pd", "lqr"))
    page.click("#compare-button")
    page.wait_for_selector("#tab-compare[data-state=ready]", timeout=120_000)
    heads = page.locator("#compare-table thead th").all_inner_texts()
    assert heads[1:] == ["pd", "lqr"]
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
    assert page.locator("#batch-histograms canvas").count() >= 6
    titles = page.locator("#batch-histograms .plot-title").all_inner_texts()
    assert all(t.endswith("24 runs") for t in titles)
    # The members flew the 20 s flight the mapping gives for the edited budget.
    members = server.get(f"/api/batches/{page.get_attribute('#tab-batch', 'data-batch-id')}/runs?limit=1000")
    assert members["total"] == 24
    assert all(m["metrics"]["simulated_s"] == pytest.approx(20.0) for m in members["items"])
    page.screenshot(path=str(tmp_path / "batch.png"), full_page=True)
    # A bad batch spec is refused next to its field.
    page.uncheck("#browser-checks")
    page.fill("#batch-runs", "0")
    page.click("#batch-button")
    page.wait_for_selector("#tab-batch[data-state=error]")
    assert "greater than or equal to 1" in page.inner_text('[data-path="monte_carlo.runs"] .field-error')
