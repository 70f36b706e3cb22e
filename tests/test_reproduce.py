"""`quadsat reproduce`: report and figures are written, and the report states what the runs measured."""
import json
import math
import re

import pytest

from server.cli import main
from sim_core.compare import compare_controllers
from sim_core.reports.reproduction import FULL_DURATIONS_S, paper_cases, reproduce_paper
from sim_core.scenario import Scenario
from sim_core.simulate import simulate_batch
from sim_core.vehicle import GRAVITY_M_S2

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
FIGURES = ("fig4_lqr_tracking.png", "fig5_lqr_q_omega_u_rotors.png", "fig6_integral_lqr_tracking.png",
           "fig7_integral_lqr_q_omega_u_rotors.png", "integral_lqr_all_axes_tracking.png", "step_response.png",
           "attitude_step.png", "fuzzy_claim_feedforward_off.png", "fuzzy_claim_feedforward_on.png")
ALL_AXES = ["x", "y", "z", "yaw"]


@pytest.fixture(scope="module")
def quick_report(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduction")
    return reproduce_paper(out, mass_scale=1.2, quick=True)


def test_report_and_figures_are_written(quick_report):
    out = quick_report.report_path.parent
    for name in FIGURES:
        data = (out / name).read_bytes()
        assert data.startswith(PNG_MAGIC) and len(data) > 10_000, name
    text = quick_report.report_path.read_text()
    for heading in ("## Design", "## Position step", "## Trajectory tracking", "## Step of the quaternion reference",
                    "## Integral LQR on all axes", "## Fuzzy attitude control against LQR",
                    "## Against the paper's statements", "## How this differs from the paper's set-up"):
        assert heading in text
    for name in FIGURES:
        assert f"]({name})" in text
    assert json.loads((out / "metrics.json").read_text()).keys() == {"step", "tracking", "attitude_step"}


def test_report_numbers_are_the_measured_ones(quick_report):
    text = quick_report.report_path.read_text()
    step = quick_report.metrics["step"]
    lqr_pct = step["lqr"]["steady_state_error_percent"]["z"]
    ilqr_pct = step["integral_lqr"]["steady_state_error_percent"]["z"]
    assert f"i.e. {lqr_pct:.2f} %" in text
    assert f"falls from {lqr_pct:.2f} % to {ilqr_pct:.2f} %" in text
    # The heavier plant leaves the LQR a z offset and the integral LQR none (in the step's steady state).
    assert lqr_pct > 5 and ilqr_pct < lqr_pct
    energy = {k: quick_report.metrics["tracking"][k]["energy_j"] for k in ("lqr", "integral_lqr")}
    assert f"tracking {energy['lqr']:.1f} J vs {energy['integral_lqr']:.1f} J" in text
    verdict = re.search(r"\(ILQR lower\)\.\*\* (\w+)", text).group(1)
    cheaper = [quick_report.metrics[c]["integral_lqr"]["energy_j"] < quick_report.metrics[c]["lqr"]["energy_j"]
               for c in ("step", "tracking", "attitude_step")]
    assert verdict == ("Reproduced" if all(cheaper) else "Not" if not any(cheaper) else "Mixed")
    table_row = next(line for line in text.splitlines() if line.startswith("| diverged"))
    assert table_row.count("no") == 3


def _section(text, heading):
    """The report's text from ``heading`` to the next section."""
    start = text.index(heading)
    end = text.find("\n## ", start + 1)
    return text[start:] if end < 0 else text[start:end]


def _table_cells(section, metric):
    line = next(line for line in section.splitlines() if line.startswith(f"| {metric} |"))
    return [cell.strip() for cell in line.strip("|").split("|")[1:]]


def _with_controller(scenario, controller):
    return Scenario.model_validate({**scenario.model_dump(mode="json", exclude={"controller"}), "controller": controller})


def test_fuzzy_claim_is_a_fair_comparison_flown_both_ways(quick_report):
    # A fresh comparison of the report's helix, built here from the tracking case: LQR and fuzzy with
    # feed-forward shared off, then shared on. The report's JSON and its table must hold those numbers.
    out = quick_report.report_path.parent
    claim = json.loads((out / "fuzzy_claim.json").read_text())
    tracking = dict(paper_cases(1.2, quick=True)["tracking"])["lqr"]
    plant = tracking.plant_vehicle
    hover_speed = math.sqrt(plant.mass_kg * GRAVITY_M_S2 / (4.0 * plant.thrust_coefficient))
    hover_energy = 4.0 * plant.drag_coefficient * hover_speed**3 * tracking.duration_s
    assert claim["hover_energy_j"] == pytest.approx(hover_energy, rel=1e-12)
    assert claim["scenario"]["reference"] == tracking.reference.model_dump(mode="json")
    section = _section(quick_report.report_path.read_text(), "## Fuzzy attitude control against LQR")
    lag_cells, excess_cells = _table_cells(section, "phase lag x, y (deg)"), _table_cells(section, "energy above hover power × time (J)")
    lags, energies, column = {}, {}, 0
    for case, feedforward in (("feedforward_off", False), ("feedforward_on", True)):
        fresh = compare_controllers(_with_controller(tracking, {"type": "lqr", "velocity_feedforward": feedforward,
                                                                "acceleration_feedforward": feedforward}), ["lqr", "fuzzy"])
        rows = claim["cases"][case]["rows"]
        assert [r.label for r in fresh.rows] == list(rows) == ["lqr", "fuzzy"]
        for row in fresh.rows:
            got = rows[row.label]
            assert row.settings["velocity_feedforward"] is feedforward and row.settings["acceleration_feedforward"] is feedforward
            assert got["settings"] == row.settings
            for axis in ("x", "y"):
                assert got["phase_lag_deg"][axis] == pytest.approx(getattr(row.phase_lag_deg, axis), rel=1e-9, abs=1e-9)
                assert got["amplitude_ratio"][axis] == pytest.approx(getattr(row.amplitude_ratio, axis), rel=1e-9)
            for axis in ("x", "y", "z"):
                assert got["rms_error_m"][axis] == pytest.approx(getattr(row.rms_error_m, axis), rel=1e-9)
            assert got["energy_j"] == pytest.approx(row.energy_j, rel=1e-12)
            assert got["excess_energy_j"] == pytest.approx(row.energy_j - hover_energy, rel=1e-6, abs=1e-9)
            assert got["peak_rotor_speed_rad_s"] == pytest.approx(row.peak_rotor_speed_rad_s, rel=1e-12)
            assert lag_cells[column] == f"{row.phase_lag_deg.x:.2f}, {row.phase_lag_deg.y:.2f}"
            assert excess_cells[column] == f"{row.energy_j - hover_energy:.3f}"
            column += 1
        lags[case] = {r.label: (abs(r.phase_lag_deg.x) + abs(r.phase_lag_deg.y)) / 2 for r in fresh.rows}
        energies[case] = {r.label: r.energy_j for r in fresh.rows}
        # Issue 12: with the outer loop shared, the two lag alike (within 5°) either way.
        assert abs(lags[case]["lqr"] - lags[case]["fuzzy"]) < 5.0
    # The lag is the feed-forward's: tens of degrees without it, a few with it, for both.
    assert min(lags["feedforward_off"].values()) > 30.0 and max(lags["feedforward_on"].values()) < 5.0
    # The verdict follows the flown numbers and the stated margins.
    less = [lags[c]["lqr"] - lags[c]["fuzzy"] > claim["margins"]["phase_deg"] for c in lags]
    same = all(abs(100 * (e["fuzzy"] - e["lqr"]) / e["lqr"]) < claim["margins"]["energy_percent"] for e in energies.values())
    expected = "Reproduced" if all(less) and same else "Not reproduced" if not any(less) else "Partly reproduced"
    assert claim["verdict"] == expected
    assert f"**{expected}.**" in section
    statement = next(line for line in quick_report.report_path.read_text().splitlines() if line.startswith("8. "))
    assert f"**\"The fuzzy controller has less phase error at about the same energy\".** {expected} " in statement
    assert f"{lags['feedforward_off']['lqr']:.2f}° / {lags['feedforward_off']['fuzzy']:.2f}° without" in statement
    excess = {c: 100 * (energies[c]["fuzzy"] - energies[c]["lqr"]) / (energies[c]["lqr"] - hover_energy) for c in lags}
    for c in lags:
        assert claim["cases"][c]["findings"]["excess_energy_change_percent"] == pytest.approx(
            100 * (energies[c]["fuzzy"] - energies[c]["lqr"]) / abs(energies[c]["lqr"] - hover_energy), rel=1e-6)
        assert f"{excess[c]:+.1f} %" in section or round(excess[c], 1) == 0


def test_all_axes_integral_lqr_is_reported_separately(quick_report):
    # Flown here from the cases' LQR scenarios: the type's default (the paper's z-only integral) and the
    # all-axes settings of issue 12; the report's metrics, its columns and its sentence hold these numbers.
    cases = paper_cases(1.2, quick=True)
    flown = {}
    for case in ("step", "tracking", "attitude_step"):
        base = dict(cases[case])["lqr"]
        batch = simulate_batch([_with_controller(base, {"type": "integral_lqr"}),
                                _with_controller(base, {"type": "integral_lqr", "integral_axes": ALL_AXES})], record_every=5)
        flown[case] = [batch[0].metrics, batch[1].metrics]
        assert list(batch[0].scenario.controller.integral_axes) == ["z"]
        for label, m in zip(("integral_lqr", "integral_lqr_all_axes"), flown[case]):
            reported = quick_report.metrics[case][label]
            assert reported["energy_j"] == pytest.approx(m["energy_j"], rel=1e-12)
            for key in ("overshoot_percent", "amplitude_ratio", "phase_lag_deg", "rms_error_m"):
                for axis, value in m[key].items():
                    expected = value if value is None else pytest.approx(value, rel=1e-9, abs=1e-12)
                    assert reported[key][axis] == expected, (case, label, key, axis)
    step_z, step_all = flown["step"]
    track_z, track_all = flown["tracking"]
    # What integrating x, y and yaw too does (issue 12): x/y overshoot on the step, a larger circle on the helix.
    assert step_z["overshoot_percent"]["x"] < 5.0 < 10.0 + step_z["overshoot_percent"]["x"] < step_all["overshoot_percent"]["x"]
    assert track_z["amplitude_ratio"]["x"] < 1.0 < 1.1 < track_all["amplitude_ratio"]["x"]
    text = quick_report.report_path.read_text()
    section = _section(text, "## Integral LQR on all axes")
    assert (f"from {step_z['overshoot_percent']['x']:.1f} % / {step_z['overshoot_percent']['y']:.1f} % to "
            f"{step_all['overshoot_percent']['x']:.1f} % / {step_all['overshoot_percent']['y']:.1f} %") in section
    assert f"from {track_z['amplitude_ratio']['x']:.3f} to {track_all['amplitude_ratio']['x']:.3f}" in section
    heading = [m["attitude_step"]["overshoot_percent"] for m in flown["attitude_step"]]
    assert f"overshoot goes from {heading[0]:.1f} % to {heading[1]:.1f} %" in section
    assert "![integral LQR, all axes](integral_lqr_all_axes_tracking.png)" in section
    # Its own column in every case's table, next to the paper's integral LQR.
    for heading_text in ("## Position step", "## Trajectory tracking", "## Step of the quaternion reference"):
        header = _section(text, heading_text).split("| metric |")[1].splitlines()[0]
        assert "| integral LQR | integral LQR, all axes |" in f"|{header}"


def test_cases_fly_the_same_scenario_with_both_controllers():
    cases = paper_cases(1.3)
    assert set(cases) == set(FULL_DURATIONS_S)
    for members in cases.values():
        labels = [label for label, _ in members]
        assert labels[:3] == ["lqr", "integral_lqr", "integral_lqr_all_axes"]
        references = {m.reference.model_dump_json() for _, m in members}
        assert len(references) == 1
        assert all(s.plant.mass_scale == 1.3 for _, s in members)
        assert all(not s.controller.velocity_feedforward for label, s in members if label != "lqr_feedforward")
        # The paper's ILQR integrates z only; the all-axes variant is its own, separately labelled member.
        settings = dict(members)
        assert list(settings["integral_lqr"].controller.integral_axes) == ["z"]
        assert list(settings["integral_lqr_all_axes"].controller.integral_axes) == ALL_AXES


def test_cli_writes_the_report(tmp_path, capsys):
    assert main(["reproduce", "--quick", "--out", str(tmp_path / "r")]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["report"].endswith("report.md") and len(doc["figures"]) == len(FIGURES)
    assert (tmp_path / "r" / "report.md").exists()


@pytest.mark.parametrize("scale", ["-1", "0", "2.0"])
def test_cli_refuses_impossible_mass_scales(tmp_path, capsys, scale):
    # 2× the OS4's mass exceeds what its rotors can lift: exit 2 and a message naming the field.
    assert main(["reproduce", "--quick", "--mass-scale", scale, "--out", str(tmp_path / "r")]) == 2
    assert "mass_scale" in capsys.readouterr().err
    assert not (tmp_path / "r" / "report.md").exists()
