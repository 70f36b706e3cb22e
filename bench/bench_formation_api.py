"""What a formation costs through the server against its members one by one (issue 29).

    python bench/bench_formation_api.py [--repeat 3] [--example formation_inspection] [--draws 4]

In one process, on a real SQLite file (FastAPI's TestClient, no network), each after a warm-up:

- ``POST /api/runs`` of the formation (every member flown as one batch and stored, the formation
  metrics and pair series computed) against ``POST /api/runs`` of each member's emulation scenario
  one after another (the same flights, stored as single runs);
- a formation Monte Carlo's chunk of ``--draws`` draws (``run_formation_chunk``: every member of
  every draw as one batch) against ``--draws`` separate ``fly_formation`` calls.

Prints the median wall times and their ratios measured in this one run (no thresholds: the
machine is shared).
"""
from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np
from fastapi.testclient import TestClient

from server.app import create_app
from server.settings import Settings
from sim_core.satellite.formation import fly_formation, formation_scenarios
from sim_core.satellite.formation_batch import FormationBatchSpec, run_formation_chunk
from sim_core.satellite.request import MappingRequest

from bench_formation import median_s  # bench/ is the script's directory

EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "satellite"


def main() -> None:
    """Measure and print (see the module docstring)."""
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--example", default="formation_inspection")
    parser.add_argument("--draws", type=int, default=4)
    args = parser.parse_args()
    data = json.loads((EXAMPLES / f"{args.example}.json").read_text())
    request = MappingRequest.model_validate(data)
    members = [s.model_dump(mode="json") for s in formation_scenarios(request)]
    with tempfile.TemporaryDirectory() as folder, \
            TestClient(create_app(Settings(data_dir=Path(folder), live_view=False, max_duration_s=3600,
                                           allowed_hosts=["testserver"]))) as client:
        def formation() -> None:
            response = client.post("/api/runs", json={"formation": data})
            assert response.status_code == 201, response.text

        def one_by_one() -> None:
            for scenario in members:
                response = client.post("/api/runs", json=scenario)
                assert response.status_code == 201, response.text

        formation_s = median_s(formation, args.repeat)
        singles_s = median_s(one_by_one, args.repeat)
    spec = FormationBatchSpec.model_validate({"formation": data, "monte_carlo": {"runs": args.draws, "seed": 1}})
    chunk_s = median_s(lambda: run_formation_chunk(spec, 0, args.draws), args.repeat)
    separate_s = median_s(lambda: [fly_formation(request) for _ in range(args.draws)], args.repeat)
    print(f"{args.example}: {len(members)} members, {members[0]['duration_s']:.1f} s lab flight, "
          f"median of {args.repeat}")
    print(f"  POST /api/runs formation          {formation_s * 1e3:9.1f} ms")
    print(f"  POST /api/runs each member        {singles_s * 1e3:9.1f} ms   formation / members = "
          f"{formation_s / singles_s:.2f}")
    print(f"  Monte Carlo chunk of {args.draws} draws     {chunk_s * 1e3:9.1f} ms")
    print(f"  {args.draws} x fly_formation              {separate_s * 1e3:9.1f} ms   chunk / separate = "
          f"{chunk_s / separate_s:.2f}")


if __name__ == "__main__":
    main()
