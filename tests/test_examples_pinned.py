"""The results of every file in ``examples/`` are pinned: a refactor must not change what they fly.

Each example (scenario files and satellite mapping requests, the latter flown as
``quadsat map --emulate`` flew them, in replay mode) is simulated, and its recorded series at 41 evenly spaced rows
plus its scalar metrics are compared with the fingerprints in ``tests/data/example_fingerprints.json``
to 1e-12 (relative, or absolute below 1e-9). A change of behaviour that is intended regenerates that
file and says why in its commit.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
# Formations (examples/satellite/formation_*.json) are flown and judged in tests/test_formation.py.
EXAMPLE_FILES = sorted(p for p in (ROOT / "examples").rglob("*.json") if "satellites" not in json.loads(p.read_text()))
FINGERPRINTS = ROOT / "tests" / "data" / "example_fingerprints.json"
ROWS = 41


def _fly(path: Path):
    data = json.loads(path.read_text())
    if "satellite" in data and "reference" not in data:
        from sim_core.satellite.emulation import emulation_scenario
        from sim_core.satellite.request import MappingRequest
        from sim_core.simulate import simulate

        # Replay mode: the satellite examples are pinned as they flew before satellite-in-the-loop
        # emulation became the default, which is also the check that replay reproduces it bit for bit.
        data.setdefault("lab", {})["emulation_mode"] = "replay"
        return simulate(emulation_scenario(MappingRequest.model_validate(data), controller="pd"))
    from sim_core.scenario import load_scenario
    from sim_core.simulate import simulate

    return simulate(load_scenario(data))


def _scalars(metrics, prefix=""):
    out = {}
    for key, value in sorted(metrics.items()):
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(_scalars(value, name + "."))
        elif isinstance(value, bool) or value is None or isinstance(value, str):
            out[name] = value
        elif isinstance(value, (int, float)):
            out[name] = float(value)
    return out


def fingerprint(path: Path) -> dict:
    """Series rows and scalar metrics of one example's run."""
    run = _fly(path)
    table = run.series()
    rows = np.unique(np.linspace(0, len(table) - 1, ROWS).round().astype(int))
    return {"rows": len(table), "series": table[rows].tolist(), "metrics": _scalars(run.metrics)}


def _close(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        if math.isnan(a) or math.isnan(b):
            return math.isnan(a) and math.isnan(b)
        return math.isclose(a, b, rel_tol=1e-12, abs_tol=1e-9)
    return a == b


@pytest.mark.parametrize("path", EXAMPLE_FILES, ids=lambda p: p.relative_to(ROOT / "examples").as_posix())
def test_example_results_are_pinned(path):
    expected = json.loads(FINGERPRINTS.read_text())[path.relative_to(ROOT / "examples").as_posix()]
    got = fingerprint(path)
    assert got["rows"] == expected["rows"]
    series = np.asarray(got["series"])
    want = np.asarray(expected["series"])
    assert series.shape == want.shape
    np.testing.assert_allclose(series, want, rtol=1e-12, atol=1e-9)
    missing = set(expected["metrics"]) - set(got["metrics"])
    assert not missing, f"metrics gone: {sorted(missing)}"
    for key, value in expected["metrics"].items():
        assert _close(got["metrics"][key], value), f"{key}: {got['metrics'][key]!r} != {value!r}"


def test_every_example_is_pinned():
    pinned = set(json.loads(FINGERPRINTS.read_text()))
    assert pinned == {p.relative_to(ROOT / "examples").as_posix() for p in EXAMPLE_FILES}
