"""`quadsat reproduce`: report and figures are written, and the report states what the runs measured."""
import json
import re

import pytest

from server.cli import main
from sim_core.reports.reproduction import FULL_DURATIONS_S, paper_cases, reproduce_paper

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
FIGURES = ("fig4_lqr_tracking.png", "fig5_lqr_q_omega_u_rotors.png", "fig6_integral_lqr_tracking.png",
           "fig7_integral_lqr_q_omega_u_rotors.png", "step_response.png", "attitude_step.png")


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
    assert table_row.count("no") == 2


def test_cases_fly_the_same_scenario_with_both_controllers():
    cases = paper_cases(1.3)
    assert set(cases) == set(FULL_DURATIONS_S)
    for members in cases.values():
        labels = [label for label, _ in members]
        assert labels[:2] == ["lqr", "integral_lqr"]
        references = {m.reference.model_dump_json() for _, m in members}
        assert len(references) == 1
        assert all(s.plant.mass_scale == 1.3 for _, s in members)
        assert all(not s.controller.velocity_feedforward for label, s in members if label != "lqr_feedforward")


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
