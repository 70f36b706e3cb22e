"""Formation emulation off the happy path (issue 29 review): a member's flight that stops, a member's impossible plant.

The references are the test's own: the lab separation and the orbit range are computed here from
the batch's recorded states (``sqrt(dx² + dy² + (dz/r)²)`` and ``|Mᵀ Δp| / λ_L``), on the rows
each member flew by its own status, not through the module's helpers.
"""
from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest

from sim_core.errors import ParameterError
from sim_core.satellite.formation import fly_formation, formation_scenarios, pair_range_series
from sim_core.satellite.request import MappingRequest

ROOT = Path(__file__).resolve().parents[1]
INSPECTION = json.loads((ROOT / "examples" / "satellite" / "formation_inspection.json").read_text())


def _request(**fields) -> MappingRequest:
    data = copy.deepcopy(INSPECTION)
    data.update(fields)
    return MappingRequest.model_validate(data)


def _flown_rows(batch, member: int) -> int:
    """Rows member ``member`` flew: every row whose state is finite up to its stop time (own reading of ``status``)."""
    t_stop = batch.status[member, 1]
    finite = np.all(np.isfinite(batch.states[member, :, 0:3]), axis=1)
    rows = finite if np.isnan(t_stop) else finite & (batch.time_s <= t_stop)
    return int(np.argmin(rows)) if not rows.all() else rows.size


@pytest.fixture(scope="module")
def pushed():
    """A Crazyflie and an OS4 pushed down by 2 N: the Crazyflie cannot hold it and its flight stops first."""
    request = _request(vehicles=["crazyflie", "os4"], disturbances={"force_n": [0.0, 0.0, -2.0]})
    return request, fly_formation(request)


def test_a_formation_whose_member_stops_is_failed_and_judged_on_the_rows_both_flew(pushed):
    request, flown = pushed
    batch = flown.batch
    rows = [_flown_rows(batch, i) for i in range(2)]
    assert not np.isnan(batch.status[0, 1]), "the pushed Crazyflie must stop (else this test tests nothing)"
    assert rows[0] != rows[1], "the members must stop at different rows (the case that broke the judge)"
    metrics = flown.metrics
    assert metrics["formation_verdict"] == "failed"
    both = min(rows)
    delta = batch.states[0, :both, 0:3] - batch.states[1, :both, 0:3]
    ratio = request.lab.downwash_ratio
    separation = np.sqrt(delta[:, 0] ** 2 + delta[:, 1] ** 2 + (delta[:, 2] / ratio) ** 2)
    pair = metrics["pairs"][0]
    assert pair["verdict"] != "faithful"
    assert pair["min_lab_separation_m"] == pytest.approx(float(separation.min()), rel=1e-12)
    assert pair["min_lab_separation_at_s"] == pytest.approx(float(batch.time_s[int(np.argmin(separation))]), abs=1e-12)
    sm = flown.scenarios[0].reference.similarity()
    orbit_range = np.linalg.norm(delta @ np.asarray(sm.lab_from_lvlh), axis=1) / sm.length_scale
    assert pair["closest_approach_m"] == pytest.approx(float(orbit_range.min()), rel=1e-9)
    stop_reason = [r for r in pair["reasons"] if "stopped" in r]
    assert stop_reason and "flight of satellites[0] stopped" in stop_reason[0]
    assert f"{batch.time_s[both - 1]:.4g} s" in stop_reason[0]
    # The plot's series hold exactly the rows both flew, and the member that flew on keeps its rows.
    series = pair_range_series(request, flown.runs, 0, 1)
    assert len(series["time_lab_s"]) == both
    np.testing.assert_allclose(series["lab_separation_m"], separation, rtol=1e-12)
    assert flown.runs[1].valid_rows == rows[1]


def test_an_impossible_member_plant_is_named_at_its_member():
    request = _request(vehicles=["crazyflie", "crazyflie"], plants=[{}, {"mass_scale": 2.5}])
    with pytest.raises(ParameterError) as caught:
        formation_scenarios(request)
    assert caught.value.location == ("plants", 1, "mass_scale")
    assert "satellites[1]" in caught.value.message and "cannot lift" in caught.value.message


def test_a_possible_member_plant_flies_unchanged():
    request = _request(vehicles=["crazyflie", "crazyflie"], plants=[{}, {"mass_scale": 1.05}])
    scenarios = formation_scenarios(request)
    assert [s.plant.mass_scale for s in scenarios] == [1.0, 1.05]
