"""Speed of the satellite -> quadrotor mapping (what the browser's live preview calls on each edit).

    python bench/bench_mapping.py [--repeat 50]

Prints the median and 95th percentile of map_satellite (validation + mapping + model_dump) for
every shipped example spec (map_formation for a formation's).
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from sim_core.satellite.formation import map_formation
from sim_core.satellite.mapping import map_satellite
from sim_core.satellite.request import MappingRequest

EXAMPLES = sorted((Path(__file__).resolve().parents[1] / "examples" / "satellite").glob("*.json"))


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeat", type=int, default=50)
    args = parser.parse_args()
    for path in EXAMPLES:
        data = json.loads(path.read_text())
        mapper = map_formation if "satellites" in data else map_satellite
        mapper(MappingRequest.model_validate(data)).model_dump()  # warm up
        times = []
        for _ in range(args.repeat):
            start = time.perf_counter()
            mapper(MappingRequest.model_validate(data)).model_dump()
            times.append(time.perf_counter() - start)
        t = np.array(times) * 1e3
        print(f"{path.stem:<32} p50 {np.median(t):6.2f} ms   p95 {np.percentile(t, 95):6.2f} ms")


if __name__ == "__main__":
    main()
