"""``quadsat compare SCENARIO.json [--controllers A,B,...] [--plots DIR] [--out RESULT.json]``."""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from pydantic import ValidationError

from server.commands.common import BadInput, read_json, report_bad_input
from sim_core.errors import ParameterError



def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("compare", help="Fly one scenario with several controllers and compare them.",
                       description="Runs every controller on the same plant, reference and start as one batch, "
                                   "prints a table and optionally writes overlay plots and the JSON result.")
    p.add_argument("scenario", help="Scenario JSON file ('-' for stdin); its controller gives the outer-loop settings "
                                    "(feed-forward, tilt and rate limits) every controller shares.")
    p.add_argument("--controllers", default=None, metavar="A,B,...",
                   help="Comma-separated controller types with default settings (default: the controllers the "
                        "registry marks compared_by_default: the paper's and the geometric baseline).")
    p.add_argument("--settings", metavar="FILE.json",
                   help="JSON list of controller settings objects (each with 'type', optionally 'label'); "
                        "replaces --controllers.")
    p.add_argument("--plots", metavar="DIR", help="Write overlay plots (PNG) into this folder.")
    p.add_argument("--out", metavar="RESULT.json", help="Write the full comparison (table rows, metrics, series) as JSON.")
    p.add_argument("--max-points", type=int, default=None, metavar="N", help="Most rows per series in the JSON (default 1000).")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from sim_core.compare import DEFAULT_CONTROLLERS, DEFAULT_MAX_POINTS, compare_controllers, format_table
    from sim_core.reports.figures import write_overlay_plots
    from sim_core.scenario import load_scenario

    try:
        scenario = load_scenario(read_json(args.scenario))
        if args.settings:
            controllers = read_json(args.settings)
            if not isinstance(controllers, list):
                raise BadInput(f"{args.settings}: must hold a JSON list of controller settings")
        else:
            names = ",".join(DEFAULT_CONTROLLERS) if args.controllers is None else args.controllers
            controllers = [c.strip() for c in names.split(",") if c.strip()]
        max_points = DEFAULT_MAX_POINTS if args.max_points is None else args.max_points
        result = compare_controllers(scenario, controllers, max_points=max_points)
    except (BadInput, ValidationError, ParameterError) as exc:
        return report_bad_input(exc)
    print(f"{scenario.name}: {len(result.rows)} controllers on the same plant and reference "
          f"({scenario.duration_s:g} s, physics {scenario.physics_rate_hz:g} Hz, control {scenario.control_rate_hz:g} Hz)")
    print(result.title)
    print(format_table(result))
    if args.plots:
        for path in write_overlay_plots(result, args.plots):
            print(f"wrote {path}")
    if args.out:
        Path(args.out).write_text(json.dumps(result.model_dump(), indent=1, allow_nan=False) + "\n")
        print(f"wrote {args.out}")
    return 0
