"""The satellite-in-the-loop controls of the form reach the flown run: the emulation mode, the
fidelity tolerance, the satellite's specific impulse and its GNC switches, and the page's default
controller is the paper's integral LQR."""
from __future__ import annotations

import pytest

from page_helpers import LAB, SAT, field, mapping_updates, run_and_fetch, settle, wait_mapping_after

GNC = "reference.satellite_controller"


def test_default_controller_is_integral_lqr(page, open_form):
    open_form(page)
    assert page.eval_on_selector("#controller-select", "e => e.value") == "integral_lqr"


def test_emulation_controls_are_flown(page, open_form, server):
    open_form(page)
    before = mapping_updates(page)
    field(page, f"{LAB}.flight_time_budget_s").fill("4")
    wait_mapping_after(page, before)
    stored = run_and_fetch(page, server)
    reference = stored["scenario"]["reference"]
    assert reference["lab"]["emulation_mode"] == "in_the_loop"
    assert stored["metrics"]["emulation"]["mode"] == "in_the_loop"
    assert reference["satellite_controller"]["feedback"] is True
    assert stored["scenario"]["controller"]["type"] == "integral_lqr"

    page.select_option("#emulation-mode-select", "replay")
    field(page, f"{LAB}.fidelity_tolerance_percent").fill("2.5")
    field(page, f"{SAT}.isp_s").fill("70")
    page.uncheck(f'[name="{GNC}.feedback"]')
    page.uncheck(f'[name="{GNC}.attitude_control"]')
    field(page, f"{GNC}.position_error_max_m").fill("3")
    settle(page)
    stored = run_and_fetch(page, server)
    reference = stored["scenario"]["reference"]
    assert reference["lab"]["emulation_mode"] == "replay"
    assert reference["lab"]["fidelity_tolerance_percent"] == pytest.approx(2.5)
    assert reference["satellite"]["isp_s"] == pytest.approx(70)
    assert reference["satellite_controller"] == {"feedback": False, "position_error_max_m": 3.0,
                                                 "velocity_error_max_m_s": None, "attitude_control": False}
    assert stored["metrics"]["emulation"]["mode"] == "replay"
