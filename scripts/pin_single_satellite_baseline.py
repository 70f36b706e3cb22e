"""Regenerate tests/data/formation_single_baseline.json (only for an intended change of a single satellite's results; say why in the commit).

    PYTHONPATH=$PWD python scripts/pin_single_satellite_baseline.py

tests/test_formation.py checks that a single-satellite request gives the same mapping, request and
scenario dumps (SHA-256 of canonical JSON) and the same in-the-loop emulation (metrics, 21 series
rows) as when this file was written: the formation work must not touch the single-satellite path.
The file was first computed on the code before issue 29.
"""
import hashlib
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, ".")
from sim_core.satellite.emulation import emulation_scenario  # noqa: E402
from sim_core.satellite.mapping import map_satellite  # noqa: E402
from sim_core.satellite.request import MappingRequest  # noqa: E402
from sim_core.simulate import simulate  # noqa: E402

EXAMPLES = Path("examples/satellite")
MAPPED = ("circumnavigation_3u.json", "station_keeping_1u.json", "v_bar_approach_6u.json")


def _sha(obj) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True).encode()).hexdigest()


def main() -> None:
    requests = {name: MappingRequest.model_validate_json((EXAMPLES / name).read_text()) for name in MAPPED}
    scenario = emulation_scenario(requests["circumnavigation_3u.json"], controller="integral_lqr")
    run = simulate(scenario)
    columns, table = run.extended_series()
    rows = np.unique(np.linspace(0, len(table) - 1, 21).round().astype(int))
    data = {
        "mapping_sha256": {n: _sha(map_satellite(r).model_dump(mode="json")) for n, r in requests.items()},
        "request_dump_sha256": {n: _sha(r.model_dump(mode="json")) for n, r in requests.items()},
        "scenario_dump_sha256": _sha(scenario.model_dump(mode="json")),
        "emulation": json.loads(json.dumps(run.metrics["emulation"], default=float)),
        "series_columns": list(columns), "series_rows": rows.tolist(), "series": table[rows].tolist(),
    }
    Path("tests/data/formation_single_baseline.json").write_text(json.dumps(data) + "\n")


if __name__ == "__main__":
    main()
