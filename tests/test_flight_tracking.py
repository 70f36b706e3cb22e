"""Flying the exported polynomials as a reference reproduces the emulation's own flight."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from sim_core.flight.export import fit_scenario
from sim_core.satellite.emulation import emulation_scenario
from sim_core.simulate import simulate
from sim_core.trajectories.polynomial import PolynomialReference

EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "satellite"


@pytest.mark.parametrize("name", ["circumnavigation_3u", "v_bar_approach_6u"])
def test_polynomial_reference_reproduces_the_emulation_within_a_centimetre(name):
    data = json.loads((EXAMPLES / f"{name}.json").read_text())
    data["lab"]["emulation_mode"] = "replay"  # the planned trajectory: what a flight stack flies
    emulation = emulation_scenario(data, physics_rate_hz=500.0)
    fit = fit_scenario(emulation)
    assert fit.max_position_error_m <= 0.005
    rows = fit.polynomial.float32().rows().tolist()  # the numbers a Crazyflie stores
    replica = emulation.model_copy(update={"reference": PolynomialReference(rows=rows)})
    original, flown = simulate(emulation), simulate(replica)
    assert not original.metrics["diverged"] and not flown.metrics["diverged"]
    gap = np.linalg.norm(flown.states[:, :3] - original.states[:, :3], axis=1)
    assert gap.max() <= 0.01
    tracking = np.linalg.norm(original.states[:, :3] - original.reference[:, :3], axis=1)
    tracking_poly = np.linalg.norm(flown.states[:, :3] - flown.reference[:, :3], axis=1)
    assert abs(tracking_poly.max() - tracking.max()) <= 0.01
    # the polynomial reference carries the fit's velocity and acceleration as feed-forward (while it lasts:
    # float32 durations may end it a few µs before the run, after which it holds its end at rest)
    during = flown.time_s <= replica.reference.end_s
    assert during.sum() >= len(during) - 1
    assert np.abs(flown.reference[during, 3:9] - original.reference[during, 3:9]).max() < 0.01


def test_polynomial_reference_holds_the_ends_and_validates_its_rows():
    ref = PolynomialReference(rows=[[1.0, 0.0, 1.0] + [0.0] * 6 + [0.5] + [0.0] * 7 + [1.0] + [0.0] * 15], start_s=1.0)
    s = ref.sample(np.array([0.0, 1.5, 3.0]))
    assert np.allclose(s[:, 0], [0.0, 0.5, 1.0]) and np.allclose(s[:, 1], 0.5) and np.allclose(s[:, 2], 1.0)
    assert np.allclose(s[:, 3], [0.0, 1.0, 0.0])  # moving only inside the piece
    with pytest.raises(ValueError, match="duration"):
        PolynomialReference(rows=[[0.0] + [0.0] * 32])
    with pytest.raises(ValueError):
        PolynomialReference(rows=[[1.0] * 32])
