"""Speed and size of the flight export. Prints figures; asserts nothing (machines are shared and noisy).

    python bench/bench_flight_export.py [--repeat 3]

For each satellite example (replay mode): the time to fit its lab reference (the greedy knots at
5 mm, then the spare pieces spent on a lower error), the pieces, the worst error (float32, as a
Crazyflie flies it), the upload bytes, and the time to write the MAVLink .tlog; then the fit time of
a 120 s circle, which needs more pieces.
"""
from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from sim_core.flight import crazyflie, mavlink
from sim_core.flight.piecewise import fit_piecewise
from sim_core.satellite.emulation import emulation_scenario
from sim_core.scenario import load_scenario

EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "satellite"


def best_of(repeat: int, fn):
    """(best wall time in s, last result) of ``repeat`` calls."""
    best, result = float("inf"), None
    for _ in range(repeat):
        start = time.perf_counter()
        result = fn()
        best = min(best, time.perf_counter() - start)
    return best, result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeat", type=int, default=3, help="Timed repetitions; the best is printed.")
    args = parser.parse_args()
    print(f"{'example':36s} {'greedy':>8s} {'spare':>8s} {'pieces':>6s} {'max err':>10s} {'bytes':>6s} {'tlog':>8s}")
    for path in sorted(EXAMPLES.glob("*.json")):
        data = json.loads(path.read_text())
        data.setdefault("lab", {})["emulation_mode"] = "replay"
        scenario = emulation_scenario(data)
        sample, duration = scenario.reference.sample, scenario.duration_s
        greedy_s, _ = best_of(args.repeat, lambda: fit_piecewise(sample, duration, use_spare_pieces=False))
        spare_s, fit = best_of(args.repeat, lambda: fit_piecewise(sample, duration, reserved_pieces=2))
        size = sum(len(up.data) for up in crazyflie.build_uploads(fit.polynomial))
        with tempfile.TemporaryDirectory() as folder:
            sp = mavlink.setpoints(fit.polynomial, 50.0)
            tlog_s, _ = best_of(args.repeat, lambda: mavlink.write_tlog(sp, Path(folder) / "s.tlog", start_unix_s=0.0))
        print(f"{path.stem:36s} {greedy_s * 1e3:6.0f}ms {spare_s * 1e3:6.0f}ms {fit.polynomial.pieces:6d} "
              f"{fit.max_position_error_m * 1e3:8.4f}mm {size:6d} {tlog_s * 1e3:6.0f}ms")
    circle = load_scenario({"reference": {"type": "circle", "radius_m": 1.0, "period_s": 20.0, "center_m": [0, 0, 1.5]},
                            "duration_s": 120.0})
    seconds, fit = best_of(1, lambda: fit_piecewise(circle.reference.sample, 120.0, reserved_pieces=2))
    print(f"120 s circle: {fit.polynomial.pieces} pieces within {fit.max_position_error_m * 1e3:.4f} mm in {seconds:.2f} s")


if __name__ == "__main__":
    main()
