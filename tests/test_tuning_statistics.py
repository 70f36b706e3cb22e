"""The tuner's Monte Carlo and per-candidate statistics, without flying (pure Python, no simulator).

- ``default_monte_carlo`` gives a Monte Carlo the schema accepts for every valid plant mass scale
  (its mass distribution once reached past the ``Distribution`` bound of 10 above 6.67), and every
  plant it draws is one a scenario flies;
- ``max_tilt_deg`` reports a member without a finite row as missing (NaN), never ``-inf``;
- a candidate's ``spread.std`` is the sample standard deviation (``ddof=1``, 0 for one member), as
  the batch summary's (``sim_core.uncertainty.summarize``).
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim_core.scenario import MAX_PLANT_SCALE, load_scenario
from sim_core.tuning.objectives import Constraints, evaluate_members, max_tilt_deg
from sim_core.tuning.search import DEFAULT_MASS_STD, DEFAULT_RUNS, default_monte_carlo
from sim_core.uncertainty import BatchSpec, expand, summarize

# A plant ten times as strong as the OS4's rotors: it lifts every mass scale the schema allows
# (1.5 thrust-to-weight at nominal mass, so 15 / 10 = 1.5 at the heaviest), so the Monte Carlo's
# draws are all flyable plants and the test reaches the bounds rather than the rotors' limit.
THRUST_SCALE = 10.0


@settings(max_examples=150, deadline=None)
@given(mass=st.floats(min_value=0.0, max_value=MAX_PLANT_SCALE, exclude_min=True, allow_subnormal=True),
       seed=st.integers(0, 2**32 - 1))
def test_the_default_monte_carlo_is_valid_for_every_valid_mass_scale(mass, seed):
    scenario = load_scenario({"plant": {"mass_scale": mass, "thrust_coefficient_scale": THRUST_SCALE}})
    monte_carlo = default_monte_carlo(scenario, seed)  # raised a ValidationError above 6.67 before
    spread = monte_carlo.mass_scale
    assert monte_carlo.runs == DEFAULT_RUNS and monte_carlo.seed == seed
    assert spread.mean == mass and spread.std == DEFAULT_MASS_STD * mass
    assert 0.0 < spread.low <= mass <= spread.high <= MAX_PLANT_SCALE and spread.low < spread.high
    if 1.5 * mass <= MAX_PLANT_SCALE and 0.5 * mass > 0.0 and 1.5 * mass > mass:
        # where the bound does not bite, the documented [0.5, 1.5] of the mass scale, as before
        assert (spread.low, spread.high) == (0.5 * mass, 1.5 * mass)
    else:
        assert spread.high == MAX_PLANT_SCALE or mass < 1e-300  # clamped at the bound (or a subnormal scale)
    members = expand(BatchSpec(scenario=scenario, monte_carlo=monte_carlo))
    drawn = np.array([m.plant.mass_scale for m in members])
    assert len(members) == DEFAULT_RUNS
    assert np.all((drawn >= spread.low) & (drawn <= spread.high)) and np.all(drawn <= MAX_PLANT_SCALE)
    for member in members:
        assert member.plant_vehicle.mass_kg == pytest.approx(scenario.nominal_vehicle.mass_kg * member.plant.mass_scale)


@pytest.mark.parametrize("mass", [6.7, 8.0, MAX_PLANT_SCALE])
def test_a_heavy_plant_gets_the_bound_as_its_upper_end(mass):
    scenario = load_scenario({"plant": {"mass_scale": mass, "thrust_coefficient_scale": THRUST_SCALE}})
    spread = default_monte_carlo(scenario, 0).mass_scale
    assert spread.high == MAX_PLANT_SCALE and spread.low == 0.5 * mass


def _records(tilts_deg: np.ndarray) -> np.ndarray:
    """Recorded rows (N, R, 21) whose quaternions tilt body z by ``tilts_deg`` (NaN rows stay NaN)."""
    records = np.zeros(tilts_deg.shape + (21,))
    half = np.radians(tilts_deg) / 2.0
    records[..., 6] = np.cos(half)  # a rotation about body x by the tilt
    records[..., 7] = np.sin(half)
    records[np.isnan(tilts_deg)] = np.nan
    return records


def test_max_tilt_is_nan_for_a_member_without_a_finite_row_never_minus_inf():
    tilts = np.array([[np.nan, np.nan, np.nan],     # diverged at once: nothing recorded
                      [10.0, 35.0, np.nan],         # diverged later: its finite rows count
                      [5.0, 20.0, 12.0]])
    found = max_tilt_deg(_records(tilts))
    assert np.isnan(found[0]) and not np.isinf(found[0])
    np.testing.assert_allclose(found[1:], [35.0, 20.0], rtol=0, atol=1e-9)
    assert np.all(np.isnan(max_tilt_deg(np.zeros((2, 0, 21)))))  # no rows at all: missing too


def _metrics(energy_j: float, peak: float, saturation_s: float, diverged: bool = False) -> dict:
    """Metrics of one member with the objectives the test reads directly (energy, peak rotor speed, saturation)."""
    return {"rms_error_m": {"x": 0.01, "y": 0.02, "z": 0.0}, "max_error_m": {"x": 0.03, "y": 0.01, "z": 0.0},
            "energy_j": energy_j, "simulated_s": 1.0, "max_rotor_speed_rad_s": peak, "saturation_time_s": saturation_s,
            "rms_attitude_error_deg": 1.0, "diverged": diverged}


def test_a_member_without_a_tilt_makes_the_candidate_infeasible_with_a_missing_tilt():
    scenario = load_scenario({})
    members = [_metrics(100.0, 500.0, 0.0), _metrics(120.0, 510.0, 0.0)]
    tilt = max_tilt_deg(_records(np.array([[10.0, 20.0], [np.nan, np.nan]])))
    evaluation = evaluate_members(members, [scenario] * 2, tilt, "mean", Constraints(max_tilt_deg=45.0, max_error=None))
    assert math.isnan(evaluation.max_tilt_deg) and math.isnan(evaluation.violations["tilt_deg"])
    assert not evaluation.feasible  # with -inf the member was left out and the tilt read 20 degrees, kept


@settings(max_examples=60, deadline=None)
@given(values=st.lists(st.tuples(st.floats(1.0, 1e4), st.floats(1.0, 3e3), st.floats(0.0, 10.0)),
                       min_size=1, max_size=12))
def test_the_spread_is_the_sample_std_as_the_batch_summary_gives(values):
    scenario = load_scenario({})
    members = [_metrics(*v) for v in values]
    evaluation = evaluate_members(members, [scenario] * len(members), np.full(len(members), 10.0), "mean",
                                  Constraints(max_tilt_deg=None, max_error=None))
    columns = {"energy": 0, "peak_rotor_speed": 1, "saturation_time": 2}
    summary = summarize(members)
    for name, column in columns.items():
        data = np.array([v[column] for v in values])
        expected = float(np.std(data, ddof=1)) if len(values) > 1 else 0.0
        assert evaluation.spread[name]["std"] == pytest.approx(expected, rel=1e-12, abs=1e-12)
        assert (evaluation.spread[name]["min"], evaluation.spread[name]["max"]) == (data.min(), data.max())
    # the same convention as the batch summary of the same members' metrics
    assert evaluation.spread["energy"]["std"] == pytest.approx(summary["energy_j"]["std"], rel=1e-12, abs=1e-12)
    assert evaluation.spread["peak_rotor_speed"]["std"] == pytest.approx(summary["max_rotor_speed_rad_s"]["std"],
                                                                         rel=1e-12, abs=1e-12)
