"""``quadsat batch`` (local run, progress on stderr, summary JSON on stdout) and ``quadsat serve --help``."""
from __future__ import annotations

import json

import pytest

from server.cli import main
from sim_core.uncertainty import BatchSpec, run_batch_spec

SPEC = {"scenario": {"controller": {"type": "pd"}, "reference": {"type": "hover", "position_m": [0, 0, 1]},
                     "duration_s": 1.0},
        "monte_carlo": {"runs": 40, "seed": 4}}


def test_batch_prints_summary_and_progress(tmp_path, capsys):
    spec_path = tmp_path / "spec.json"
    spec_path.write_text(json.dumps(SPEC))
    members_path = tmp_path / "members.json"
    assert main(["batch", str(spec_path), "--members", str(members_path), "--chunk-size", "8",
                 "--out", str(tmp_path / "summary.json")]) == 0
    out, err = capsys.readouterr()
    result = json.loads(out)
    expected_metrics, expected_summary = run_batch_spec(BatchSpec.model_validate(SPEC))
    assert result["kind"] == "monte_carlo" and result["total"] == 40 and result["diverged"] == 0
    assert result["summary"]["energy_j"] == pytest.approx(expected_summary["energy_j"], rel=1e-12)
    assert json.loads((tmp_path / "summary.json").read_text()) == result
    members = json.loads(members_path.read_text())
    assert [m["energy_j"] for m in members] == pytest.approx([m["energy_j"] for m in expected_metrics], rel=1e-12)
    lines = err.strip().splitlines()
    assert lines[-1].startswith("[" + "#" * 30 + "]") and "40/40 members" in lines[-1]
    assert any("8/40" in line for line in lines)  # progress while it ran, not only at the end


def test_batch_bad_spec_names_the_field(tmp_path, capsys):
    spec_path = tmp_path / "bad.json"
    spec_path.write_text(json.dumps({**SPEC, "monte_carlo": {"runs": 0}}))
    assert main(["batch", str(spec_path)]) == 2
    assert "monte_carlo.runs" in capsys.readouterr().err


def test_batch_impossible_sweep_value_names_the_member(tmp_path, capsys):
    spec_path = tmp_path / "sweep.json"
    spec_path.write_text(json.dumps({"scenario": SPEC["scenario"],
                                     "sweep": {"parameter": "vehicle.mass_kg", "values": [0.6, -1]}}))
    assert main(["batch", str(spec_path), "--no-progress"]) == 2
    assert "sweep.values[1]" in capsys.readouterr().err


def test_serve_help_lists_the_options(capsys):
    with pytest.raises(SystemExit):
        main(["serve", "--help"])
    text = capsys.readouterr().out
    for option in ("--host", "--port", "--viser-port", "--no-live-view", "--insecure", "--executor"):
        assert option in text
