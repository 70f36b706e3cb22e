"""Every shipped example scenario validates and flies without diverging."""
import json
from pathlib import Path

import pytest

from sim_core.scenario import load_scenario
from sim_core.simulate import simulate

EXAMPLES = sorted((Path(__file__).resolve().parents[1] / "examples").glob("*.json"))


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: p.name)
def test_example_runs(path):
    run = simulate(load_scenario(json.loads(path.read_text())), record_every=10)
    assert not run.metrics["diverged"], run.metrics["divergence_reason"]


def test_examples_exist():
    assert len(EXAMPLES) >= 4
