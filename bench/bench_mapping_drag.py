"""What the drag of the planned motion costs the satellite -> quadrotor mapping (issue 24; the live preview calls it on each edit).

    python bench/bench_mapping_drag.py [--repeat 50]

Prints the median and 95th percentile of map_satellite (validation + mapping + model_dump) for
every shipped single-satellite example spec, and beside it the median of the same spec on its
vehicle without aerodynamic coefficients (``IDEAL_OVERRIDES``: the demands' closed forms, no drag
to solve for), timed alternately so that both see the same load, with their ratio.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from sim_core.satellite.mapping import map_satellite
from sim_core.satellite.request import MappingRequest
from sim_core.vehicle import IDEAL_OVERRIDES

EXAMPLES = sorted((Path(__file__).resolve().parents[1] / "examples" / "satellite").glob("*.json"))


def _time(data: dict) -> float:
    start = time.perf_counter()
    map_satellite(MappingRequest.model_validate(data)).model_dump()
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeat", type=int, default=50)
    args = parser.parse_args()
    for path in EXAMPLES:
        data = json.loads(path.read_text())
        if "satellites" in data:  # a formation: mapped member by member (bench_mapping.py)
            continue
        vehicle = data.get("vehicle", "os4")
        preset = vehicle if isinstance(vehicle, str) else vehicle.get("preset", "os4")
        ideal = {**data, "vehicle": {**({} if isinstance(vehicle, str) else vehicle), "preset": preset, **IDEAL_OVERRIDES}}
        _time(data), _time(ideal)  # warm up
        times, ideal_times = [], []
        for _ in range(args.repeat):
            times.append(_time(data))
            ideal_times.append(_time(ideal))
        t, ti = np.array(times) * 1e3, np.array(ideal_times) * 1e3
        print(f"{path.stem:<38} p50 {np.median(t):7.2f} ms   p95 {np.percentile(t, 95):7.2f} ms   "
              f"without aerodynamics p50 {np.median(ti):7.2f} ms   ratio {np.median(t) / np.median(ti):5.2f}")


if __name__ == "__main__":
    main()
