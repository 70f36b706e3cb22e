"""``quadsat simulate SCENARIO.json [--series OUT.csv] [--out RESULT.json]``."""
from __future__ import annotations

import argparse

from pydantic import ValidationError

from server.commands.common import (BadInput, cyclic_gc_paused, read_json, report_bad_input, single_threaded_blas,
                                    write_json)
from sim_core.errors import ParameterError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("simulate", help="Run one scenario and print its metrics as JSON.")
    p.add_argument("scenario", help="Scenario JSON file ('-' for stdin).")
    p.add_argument("--series", metavar="OUT.csv", help="Write the time series, one row per physics step.")
    p.add_argument("--out", metavar="RESULT.json", help="Also write the JSON result to this file.")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    with cyclic_gc_paused(), single_threaded_blas():  # one scenario, one run, then the process exits
        return _run(args)


def _run(args: argparse.Namespace) -> int:
    from sim_core.scenario import load_scenario
    from sim_core.simulate import simulate

    data = None
    try:
        data = read_json(args.scenario)
        result = simulate(load_scenario(data))
    except (BadInput, ValidationError, ParameterError) as exc:
        return report_bad_input(exc, data)
    if args.series:
        result.write_csv(args.series)
    write_json(result.to_dict(), args.out)
    return 0
