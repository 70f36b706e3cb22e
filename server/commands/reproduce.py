"""``quadsat reproduce [--out DIR] [--mass-scale 1.2] [--quick]``: the paper's §5 as a report."""
from __future__ import annotations

import argparse

from server.commands.common import report_bad_input, write_json
from sim_core.errors import ParameterError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("reproduce", help="Reproduce the paper's LQR vs integral LQR results and judge its fuzzy claim: "
                                         "Markdown report, PNG figures, metrics.json and fuzzy_claim.json.")
    p.add_argument("--out", metavar="DIR", default="reproduction", help="Output folder (default: ./reproduction).")
    p.add_argument("--mass-scale", type=float, default=1.2, help="Plant mass / nominal mass (default 1.2).")
    p.add_argument("--quick", action="store_true", help="Shorter runs (a quick look; tests use it).")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from sim_core.reports.reproduction import reproduce_paper

    try:
        result = reproduce_paper(args.out, mass_scale=args.mass_scale, quick=args.quick)
    except ParameterError as exc:
        return report_bad_input(exc)
    except OSError as exc:
        return report_bad_input(ParameterError("out", f"cannot write there: {exc.strerror}"))
    write_json({"report": str(result.report_path), "figures": [str(p) for p in result.figure_paths]}, None)
    return 0
