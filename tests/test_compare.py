"""Controller comparison: one batch, same plant and reference, JSON-ready rows, CLI table and plots."""
from __future__ import annotations

import json

import numpy as np
import pytest

from server.cli import main
from sim_core.compare import compare_controllers, format_table, resolve_controllers
from sim_core.errors import ParameterError
from sim_core.scenario import Scenario
from sim_core.simulate import simulate
from sim_core.vehicle import IDEAL_OVERRIDES

# The paper-style circle of the issue: 1 m radius, 10 s per lap, flown from a point on the circle.
# The paper's model: the ideal OS4 (no aerodynamics, instant motors, issue 24); the preset's drag and
# motor lag, which no feed-forward here knows, leave even the fuzzy controller 2.7° behind.
PAPER_CIRCLE = {
    "name": "paper-style circle", "vehicle": {"preset": "os4", **IDEAL_OVERRIDES},
    "reference": {"type": "circle", "center_m": [0, 0, 1], "radius_m": 1.0, "period_s": 10.0},
    "initial_state": {"position_m": [1, 0, 1]}, "duration_s": 40.0, "physics_rate_hz": 500, "control_rate_hz": 100,
}
SHORT_CIRCLE = {**PAPER_CIRCLE, "reference": {**PAPER_CIRCLE["reference"], "period_s": 5.0}, "duration_s": 12.0,
                "physics_rate_hz": 200, "plant": {"mass_scale": 1.1}}


@pytest.fixture(scope="module")
def short():
    return compare_controllers(Scenario.model_validate(SHORT_CIRCLE), ["lqr", "integral_lqr", "fuzzy", "geometric"])


def test_all_controllers_fly_the_same_plant_and_reference_in_one_batch(short):
    batch = short.batch
    assert len(batch) == 4
    assert batch.reference.shape[0] == 1                     # one reference, shared
    plants = {s.plant_vehicle for s in batch.scenarios}
    assert len(plants) == 1 and next(iter(plants)).mass_kg == pytest.approx(0.65 * 1.1)
    assert [c.name for c in batch.controllers] == ["lqr", "integral_lqr", "fuzzy", "geometric"]
    assert short.controllers == ["lqr", "integral_lqr", "fuzzy", "geometric"]


def test_rows_are_the_single_run_metrics(short):
    single = simulate(Scenario.model_validate({**SHORT_CIRCLE, "controller": short.row("fuzzy").settings}))
    row = short.row("fuzzy")
    assert row.energy_j == pytest.approx(single.metrics["energy_j"], rel=1e-12)
    assert row.rms_error_m.x == pytest.approx(single.metrics["rms_error_m"]["x"], rel=1e-12)
    assert row.peak_rotor_speed_rad_s == pytest.approx(single.metrics["max_rotor_speed_rad_s"], rel=1e-12)
    assert row.phase_lag_deg.x == pytest.approx(single.metrics["phase_lag_deg"]["x"], rel=1e-9)
    assert row.phase_lag_deg.z is None                       # no periodic motion in z


def test_result_is_json_ready_with_runs_for_overlay_plots(short):
    data = short.model_dump()
    text = json.dumps(data, allow_nan=False)
    back = json.loads(text)
    assert [r["label"] for r in back["runs"]] == short.controllers
    for run in back["runs"]:
        series = run["series"]
        assert {"t", "x", "y", "z", "x_ref", "y_ref", "z_ref", "u1"} <= set(series)
        assert 2 <= len(series["t"]) <= 1000
        assert run["metrics"]["energy_j"] > 0
    assert back["rows"][0]["phase_lag_deg"]["x"] is not None


def test_labels_and_settings_dicts():
    labels, settings = resolve_controllers(["fuzzy", {"type": "fuzzy", "outer_loop": "pd"},
                                            {"type": "lqr", "label": "paper LQR"}])
    assert labels == ["fuzzy", "fuzzy#2", "paper LQR"]
    assert settings[1].outer_loop == "pd"


@pytest.mark.parametrize(("controllers", "field"), [
    (["lqr", "nonsense"], "controllers[1]"),
    ([{"type": "fuzzy", "output_gain": [2, 1, 1]}], "controllers[0].output_gain"),
    ([{"outer_loop": "pd"}], "controllers[0].type"),
    ([], "controllers"),
])
def test_bad_controllers_name_the_field(controllers, field):
    with pytest.raises(ParameterError) as info:
        resolve_controllers(controllers)
    assert info.value.field == field


def test_fuzzy_feedforward_removes_the_lqr_phase_lag_on_the_paper_circle():
    """On the paper-style circle the LQR (no feed-forward, the paper) lags by about 45° at 85 % of
    the radius; the fuzzy controller given its own feed-forward settings explicitly lags by under
    0.1° at full radius. Flying the full radius costs energy (centripetal tilt): the ideal is
    +0.48 J (+0.035 %) over the LQR's smaller circle; the fuzzy run costs at most +0.1 %."""
    fuzzy_ff = {"type": "fuzzy", "velocity_feedforward": True, "acceleration_feedforward": True}
    result = compare_controllers(Scenario.model_validate(PAPER_CIRCLE), ["lqr", fuzzy_ff])
    lqr, fuzzy = result.row("lqr"), result.row("fuzzy")
    assert not lqr.settings["velocity_feedforward"] and fuzzy.settings["velocity_feedforward"]
    assert lqr.phase_lag_deg.x > 40.0 and lqr.amplitude_ratio.x < 0.9
    assert abs(fuzzy.phase_lag_deg.x) < 0.1 and abs(fuzzy.phase_lag_deg.y) < 0.1
    assert fuzzy.amplitude_ratio.x == pytest.approx(1.0, abs=0.005)
    assert fuzzy.energy_j <= lqr.energy_j * 1.001
    assert fuzzy.saturation_time_s == 0.0


@pytest.mark.parametrize("feedforward", [False, True])
def test_comparison_is_fair_by_construction(feedforward):
    """The scenario's controller decides the feed-forward every controller flies with: LQR and
    fuzzy then lag the circle by the same amount (within 5°), on or off; each row says what it flew."""
    ff = {"velocity_feedforward": feedforward, "acceleration_feedforward": feedforward}
    scenario = Scenario.model_validate({**PAPER_CIRCLE, "controller": {"type": "lqr", **ff}})
    result = compare_controllers(scenario, ["lqr", "fuzzy"])
    lqr, fuzzy = result.row("lqr"), result.row("fuzzy")
    for row in (lqr, fuzzy):
        assert {k: row.settings[k] for k in ff} == ff
    assert result.shared_settings["velocity_feedforward"] is feedforward
    assert ("velocity feedforward on" if feedforward else "velocity feedforward off") in result.title
    for axis in ("x", "y"):
        assert abs(getattr(lqr.phase_lag_deg, axis) - getattr(fuzzy.phase_lag_deg, axis)) < 5.0
    if not feedforward:
        assert lqr.phase_lag_deg.x > 30.0      # the lag is the shared position loop's, not the attitude loop's


def test_explicit_settings_win_over_the_shared_ones():
    shared = {"tilt_max_deg": 20.0, "velocity_feedforward": False, "acceleration_feedforward": False}
    _, (named, given) = resolve_controllers(["fuzzy", {"type": "fuzzy", "velocity_feedforward": True}], shared)
    assert named.tilt_max_deg == 20.0 and named.velocity_feedforward is False
    assert given.velocity_feedforward is True and given.acceleration_feedforward is False
    _, (pd,) = resolve_controllers(["pd"], shared)
    assert pd.tilt_max_deg == 20.0 and pd.acceleration_feedforward is False


def test_format_table_has_a_column_per_controller(short):
    text = format_table(short)
    head = text.splitlines()[0].split()
    assert head == ["metric", "lqr", "integral_lqr", "fuzzy", "geometric"]
    assert "phase lag x (deg)" in text and "energy (J)" in text and "time at saturation (s)" in text
    flags = next(line for line in text.splitlines() if line.startswith("setting velocity_feedforward")).split()
    assert flags[2:] == ["off", "off", "off", "-"]      # shared from the paper's LQR; geometric has no such switch


def test_cli_prints_the_table_and_writes_plots_and_json(tmp_path, capsys):
    scenario = tmp_path / "scenario.json"
    scenario.write_text(json.dumps({**SHORT_CIRCLE, "duration_s": 6.0}))
    plots = tmp_path / "plots"
    out = tmp_path / "result.json"
    rc = main(["compare", str(scenario), "--controllers", "lqr,fuzzy,geometric", "--plots", str(plots), "--out", str(out)])
    printed = capsys.readouterr().out
    assert rc == 0
    assert "lqr" in printed and "geometric" in printed and "rms error x (m)" in printed
    pngs = sorted(p.name for p in plots.glob("*.png"))
    assert pngs == sorted(["position.png", "path_xy.png", "error.png", "attitude.png", "inputs.png", "rotor_speeds.png"])
    assert all((plots / p).stat().st_size > 5000 for p in pngs)
    data = json.loads(out.read_text())
    assert data["controllers"] == ["lqr", "fuzzy", "geometric"]
    assert "shared by every controller that has it" in printed and data["title"] in printed
    assert [r["settings"]["type"] for r in data["rows"]] == ["lqr", "fuzzy", "geometric"]


def test_cli_bad_input_exits_2_naming_the_field(tmp_path, capsys):
    scenario = tmp_path / "scenario.json"
    scenario.write_text(json.dumps({**SHORT_CIRCLE, "duration_s": 1.0}))
    assert main(["compare", str(scenario), "--controllers", "lqr,warp_drive"]) == 2
    assert "controllers[1]" in capsys.readouterr().err
    scenario.write_text(json.dumps({**SHORT_CIRCLE, "duration_s": -1.0}))
    assert main(["compare", str(scenario)]) == 2
    assert "duration_s" in capsys.readouterr().err


def test_series_thinning_keeps_the_ends():
    s = Scenario.model_validate({**SHORT_CIRCLE, "duration_s": 3.0})
    result = compare_controllers(s, ["pd"], max_points=50)
    t = np.array(result.runs[0].series["t"])
    assert len(t) <= 50 and t[0] == 0.0 and t[-1] == pytest.approx(3.0)
