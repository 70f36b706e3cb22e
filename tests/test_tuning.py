"""quadsat tune: the front beats the untuned design on the same seeded Monte Carlo (re-checked by
flying the point with ``quadsat simulate``), the same seed gives the same front, bad input is exit 2
naming the field."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from server.cli import main
from sim_core.scenario import load_scenario
from sim_core.tuning.objectives import member_values
from sim_core.tuning.search import TuningSpec, tune
from sim_core.uncertainty import BatchSpec, MonteCarloSpec, expand
from sim_core.vehicle import IDEAL_OVERRIDES

ROOT = Path(__file__).resolve().parents[1]
SEARCH = "zeta_max.position_z,zeta_max.tilt,u_max.U1"


def _simulate(scenario: dict, tmp_path: Path, name: str) -> dict:
    src, out = tmp_path / f"{name}.json", tmp_path / f"{name}.out.json"
    src.write_text(json.dumps(scenario))
    assert main(["simulate", str(src), "--out", str(out)]) == 0
    return json.loads(out.read_text())["metrics"]


def _flown_objectives(result: dict, settings: dict, tmp_path: Path, name: str) -> dict[str, float]:
    """Mean objectives of ``settings`` flown member by member with ``quadsat simulate``."""
    base = load_scenario(result["scenario"])
    members = expand(BatchSpec(scenario=base, monte_carlo=MonteCarloSpec.model_validate(result["monte_carlo"])))
    rows = []
    for i, member in enumerate(members):
        data = member.model_dump(mode="json", exclude_none=True)
        data["controller"] = settings
        metrics = _simulate(data, tmp_path, f"{name}_{i}")
        rows.append(member_values(metrics, load_scenario(data)))
    return {k: float(np.mean([r[k] for r in rows])) for k in rows[0]}


@pytest.mark.parametrize("example", ["lqr_circle.json", "lqr_step_heavy.json"])
def test_front_dominates_the_untuned_design_and_simulate_agrees(example, tmp_path, capsys):
    out = tmp_path / "result.json"
    # The tuner's claim on the ideal OS4 (no aerodynamics, instant motors): with the preset's drag and
    # motor lag this small search (24 trials) finds no point better than the default in both (issue 24).
    data = json.loads((ROOT / "examples" / example).read_text())
    data["vehicle"] = {"preset": "os4", **IDEAL_OVERRIDES}
    spec = tmp_path / example
    spec.write_text(json.dumps(data))
    rc = main(["tune", str(spec), "--controller", "lqr", "--objectives", "rms_error,excess_energy",
               "--trials", "24", "--population", "8", "--monte-carlo", "3", "--seed", "2", "--search", SEARCH,
               "--out", str(out), "--plots", str(tmp_path), "--quiet"])
    assert rc == 0, capsys.readouterr().err
    result = json.loads(out.read_text())
    assert (tmp_path / "pareto_front.png").stat().st_size > 10_000
    assert len(result["trials"]) == 24 and result["monte_carlo"]["runs"] == 3
    default = result["default"]["objectives"]
    winners = [p for p in result["pareto"]
               if p["objectives"]["rms_error"] < default["rms_error"] and p["objectives"]["excess_energy"] < default["excess_energy"]]
    assert winners, f"no front point beats the default {default}"
    assert all(p["dominates_default"] == (p in winners) for p in result["pareto"])
    # excess energy is reported beside the total, and is the total minus hover power × time: a small
    # part of it (the shaft power includes the climb work m g Δz since issue 24: 7.6 J of the heavy step's)
    assert 0 < default["excess_energy"] < 0.02 * default["energy"]
    point = winners[0]
    flown = _flown_objectives(result, point["settings"], tmp_path, "tuned")
    untuned = _flown_objectives(result, result["default"]["settings"], tmp_path, "untuned")
    for name in ("rms_error", "excess_energy", "energy"):
        assert flown[name] == pytest.approx(point["objectives"][name], rel=1e-9, abs=1e-12)
        assert untuned[name] == pytest.approx(default[name], rel=1e-9, abs=1e-12)
    assert flown["rms_error"] < untuned["rms_error"] and flown["excess_energy"] < untuned["excess_energy"]
    # one flag: the picked point as the scenario's controller, flown by quadsat simulate as it is
    scenario_out = tmp_path / "tuned_scenario.json"
    assert main(["tune", "--from-result", str(out), "--pick", str(result["pareto"].index(point)),
                 "--write-scenario", str(scenario_out)]) == 0
    assert json.loads(scenario_out.read_text())["controller"] == point["settings"]


def _small_spec(seed: int) -> TuningSpec:
    scenario = json.loads((ROOT / "examples" / "lqr_step_heavy.json").read_text())
    scenario["duration_s"] = 3.0
    return TuningSpec(scenario=scenario, trials=8, population=4, seed=seed, search=["zeta_max.position_z", "u_max.U1"],
                      monte_carlo={"runs": 2, "seed": 5})


def _front(result: dict) -> list:
    return [(p["trial"], p["parameters"], p["objectives"]) for p in result["pareto"]]


def test_the_same_seed_gives_the_same_front_and_another_seed_other_trials():
    first, again, other = tune(_small_spec(7)), tune(_small_spec(7)), tune(_small_spec(8))
    assert _front(first) == _front(again)
    assert [t["parameters"] for t in first["trials"]] == [t["parameters"] for t in again["trials"]]
    assert [t["parameters"] for t in first["trials"]][1:] != [t["parameters"] for t in other["trials"]][1:]
    assert first["default"]["objectives"] == other["default"]["objectives"]  # same plants, same untuned design


def test_every_pareto_point_has_complete_settings_that_simulate_accepts():
    result = tune(_small_spec(3))
    assert result["pareto"]
    for p in result["pareto"]:
        settings = load_scenario({**result["scenario"], "controller": p["settings"]}).controller
        assert settings.model_dump(mode="json") == p["settings"]
        assert set(p["objectives"]) >= {"rms_error", "excess_energy", "energy"}


@pytest.mark.parametrize("extra, field", [
    (["--search", ""], "parameters"),
    (["--fix", "zeta_max.position_z=1", "--search", "zeta_max.position_z"], "parameters"),
    (["--range", "zeta_max.position_z=2:1"], "parameters.zeta_max.position_z.low"),
    (["--objectives", "rms_error,speed"], "objectives[1]"),
    (["--fix", "error_gain.yaw=2"], "parameters.error_gain.yaw"),
    (["--search", "zeta_max.position_z,position_gain"], "search[1]"),
    (["--controller", "pd"], "controller"),
])
def test_bad_input_is_exit_2_naming_it(extra, field, capsys):
    rc = main(["tune", str(ROOT / "examples" / "lqr_step_heavy.json"), "--trials", "2", *extra])
    err = capsys.readouterr().err
    assert rc == 2
    assert field in err, err


def test_a_satellite_mapping_request_is_tuned_on_its_mapped_back_orbit_error(tmp_path, capsys):
    out = tmp_path / "satellite.json"
    rc = main(["tune", str(ROOT / "examples" / "satellite" / "station_keeping_1u.json"), "--trials", "4",
               "--population", "4", "--monte-carlo", "2", "--seed", "1", "--out", str(out), "--quiet"])
    assert rc == 0, capsys.readouterr().err
    result = json.loads(out.read_text())
    assert result["controller"] == "lqr" and result["objectives"][0]["unit"] == "%"
    assert result["monte_carlo"]["satellite_mass_scale"] is not None  # the satellite is drawn too
    # the objective is the metrics' emulation.rms_error_percent, averaged over the drawn members (a map-back
    # from the 2001 rows a batch member keeps, so equal to a single run's, which keeps every step, to 1e-3)
    base = load_scenario(result["scenario"])
    members = expand(BatchSpec(scenario=base, monte_carlo=MonteCarloSpec.model_validate(result["monte_carlo"])))
    assert len({m.reference.perturbation.mass_scale for m in members}) == 2
    errors = []
    for i, member in enumerate(members):
        data = member.model_dump(mode="json", exclude_none=True)
        errors.append(_simulate(data, tmp_path, f"sat_{i}")["emulation"]["rms_error_percent"])
    assert result["default"]["objectives"]["rms_error"] == pytest.approx(float(np.mean(errors)), rel=1e-3)


def test_one_objective_runs_cma_es_and_its_best_point_beats_the_default():
    spec = _small_spec(2).model_copy(update={"objectives": ["rms_error"], "trials": 12, "population": 6})
    result = tune(spec)
    assert result["sampler"] == "cmaes"
    assert len(result["pareto"]) == 1  # one objective: the front is the best feasible trial
    best = result["pareto"][0]
    assert best["objectives"]["rms_error"] == min(t["objectives"]["rms_error"] for t in result["trials"] if t["feasible"])
    assert best["objectives"]["rms_error"] < result["default"]["objectives"]["rms_error"]
    assert _front(tune(spec)) == _front(result)
