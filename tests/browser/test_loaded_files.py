"""Every example file loaded through the page flies as the command line flies it.

``examples/satellite/*.json`` are mapping requests: Load JSON… fills the form, Run stores a
scenario, and that scenario must equal the one ``quadsat map FILE --emulate`` builds
(``sim_core.satellite.emulation.emulation_scenario(request, controller="integral_lqr")``), the
satellite's GNC (feedback, heading control) included; the run's metrics must be the metrics of
that scenario flown by the server, and for one file those ``quadsat map`` itself prints.
``examples/*.json`` fly other references: the page cannot edit them but flies them as written,
and the stored scenario is the file's scenario completed by the schema (what ``quadsat simulate``
flies).
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.browser.page_helpers import field, run_and_fetch, settle

REPO = Path(__file__).resolve().parents[2]
EXAMPLES = REPO / "examples"
GNC = "reference.satellite_controller"


def cli_scenario(request: dict) -> dict:
    """The scenario ``quadsat map FILE --emulate`` flies for ``request`` (its default controller)."""
    from sim_core.satellite.emulation import emulation_scenario

    return emulation_scenario(request, controller="integral_lqr").model_dump(mode="json")


def differences(got, want, path: str = "", rel: float = 0.0, abs_: float = 0.0) -> list[str]:
    """Where two JSON documents differ, one line per leaf (for a readable failure).

    Numbers may differ by ``rel`` relative: the server derives the start attitude with the compiled
    kernel, this process may not, and the two can differ in the last bit. ``abs_`` is the absolute
    tolerance for values near zero, where a relative one means nothing.
    """
    if isinstance(got, dict) and isinstance(want, dict):
        return [d for k in sorted(set(got) | set(want)) for d in differences(got.get(k, "<missing>"), want.get(k, "<missing>"), f"{path}.{k}", rel, abs_)]
    if isinstance(got, list) and isinstance(want, list) and len(got) == len(want):
        return [d for i, (g, w) in enumerate(zip(got, want)) for d in differences(g, w, f"{path}[{i}]", rel, abs_)]
    if isinstance(got, float) and isinstance(want, float) and not isinstance(got, bool):
        return [] if got == pytest.approx(want, rel=rel, abs=abs_ if abs_ else (0 if rel == 0 else 1e-300)) else [f"{path}: {got!r} != {want!r}"]
    return [] if got == want else [f"{path}: {got!r} != {want!r}"]


def without_name(scenario: dict) -> dict:
    """The scenario without the run's name (the page names runs; the name flies nothing)."""
    return {k: v for k, v in scenario.items() if k != "name"}


def load(page, path: Path, maneuver: str) -> None:
    before = page.get_attribute("#scenario-form", "data-validations") or "0"
    page.set_input_files("#load-scenario", str(path))
    page.wait_for_function(f"() => document.querySelector('#maneuver-select').value === '{maneuver}'")
    page.wait_for_function(f"() => Number(document.querySelector('#scenario-form').dataset.validations || 0) > {before}")
    settle(page)


def single_satellite(path: Path) -> bool:
    """Whether the example is one satellite's (a formation's, ``satellites``, is tested in test_formation_page)."""
    return "satellites" not in json.loads(path.read_text())


@pytest.mark.parametrize("name", sorted(p.name for p in EXAMPLES.glob("satellite/*.json") if single_satellite(p)))
def test_a_loaded_mapping_request_flies_as_quadsat_map_emulate(page, open_form, server, name):
    path = EXAMPLES / "satellite" / name
    request = json.loads(path.read_text())
    open_form(page)
    load(page, path, request["satellite"]["maneuver"]["type"])
    assert page.inner_text("#page-error") == ""
    # The satellite's GNC stays as the command line flies it (on), and the boxes say so.
    expected = cli_scenario(request)
    gnc = expected["reference"]["satellite_controller"]
    assert gnc["feedback"] and gnc["attitude_control"]
    assert field(page, f"{GNC}.feedback").is_checked()
    assert field(page, f"{GNC}.attitude_control").is_checked()
    stored = run_and_fetch(page, server)
    assert not differences(without_name(stored["scenario"]), without_name(expected), rel=1e-14), name
    # The same scenario flown by the server gives the same numbers.
    status, reference = server.post("/api/runs", expected)
    assert status in (200, 201), reference
    assert not differences(stored["metrics"], reference["metrics"], rel=1e-9), name


def test_the_loaded_circumnavigation_gives_the_metrics_quadsat_map_prints(page, open_form, server, tmp_path):
    """The issue's case: circumnavigation_3u faithful at a few thousandths of a percent, not 10.7 %."""
    path = EXAMPLES / "satellite" / "circumnavigation_3u.json"
    out = tmp_path / "map.json"
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    cli = subprocess.Popen([sys.executable, "-m", "server.cli", "map", str(path), "--emulate", "--brief", "--out", str(out)],
                           cwd=REPO, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    open_form(page)
    load(page, path, "circumnavigation")
    stored = run_and_fetch(page, server)
    _, err = cli.communicate(timeout=600)
    assert cli.returncode == 0, err.decode(errors="replace")
    printed = json.loads(out.read_text())
    assert stored["scenario"]["duration_s"] == printed["run"]["duration_s"]
    # The server stores at most max_series_rows (20,001) rows and maps back the rows it stores, the
    # command line all 30,001: RMS values and the like agree to that sampling (within 1e-3), the
    # count of samples is what differs. The bug this guards against was a factor 2000 (10.7 % for 0.005 %).
    # Figures near zero (a yaw error of 0.0016°, the twin 2e-5 % off its plan) move by more than 1e-3
    # of themselves with the sampling: they agree within 1e-4 (° or % of the maneuver size).
    metrics = dict(stored["metrics"])
    emulation = {k: v for k, v in metrics.pop("emulation").items() if k != "samples"}
    cli_emulation = {k: v for k, v in printed["emulation"].items() if k != "samples"}
    found = (differences(emulation, cli_emulation, ".emulation", rel=1e-3, abs_=1e-4)
             + differences(metrics, printed["run"]["metrics"], "", rel=1e-3))
    assert not found, found
    assert emulation["verdict"] == cli_emulation["verdict"] == "faithful"


def scenario_of_file(data: dict) -> dict:
    """What ``quadsat simulate FILE`` flies: the file validated by the one scenario schema."""
    from sim_core.scenario import Scenario

    return Scenario.model_validate(data).model_dump(mode="json")


@pytest.mark.parametrize("name", sorted(p.name for p in EXAMPLES.glob("*.json")))
def test_a_loaded_scenario_of_another_reference_flies_as_written(page, open_form, server, name):
    path = EXAMPLES / name
    data = json.loads(path.read_text())
    open_form(page)
    before = page.input_value("#maneuver-select")
    page.set_input_files("#load-scenario", str(path))
    page.wait_for_selector("#run-as-written")
    assert page.input_value("#maneuver-select") == before  # the form is left as it was
    stored = run_and_fetch(page, server, button="#run-as-written")  # asserts the results are ready
    assert stored["scenario"] == scenario_of_file(data), name
    status, reference = server.post("/api/runs", data)
    assert status in (200, 201), reference
    assert stored["metrics"] == reference["metrics"], name
