"""``quadsat tune SCENARIO.json --controller lqr --objectives rms_error,excess_energy --trials N
--monte-carlo M --seed S --out RESULT.json [--plots DIR]``: search a controller's settings for the
Pareto front of the objectives over a seeded Monte Carlo of the plant (:mod:`sim_core.tuning`).

A point of the front (``--pick``: its number, or ``knee``) can be written as the scenario's
controller (``--write-scenario``), flown (``--fly``), compared with the untuned design
(``--compare``) or exported to firmware (``--export-firmware``), from a fresh search or from a
saved result (``--from-result``).
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from server.commands.common import BadInput, read_json, report_bad_input
from sim_core.errors import ParameterError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("tune", help="Search controller settings for the error/energy trade-off (Pareto front).",
                       description="Flies candidate settings of one controller over a seeded Monte Carlo of the "
                                   "plant (each generation of candidates as one vectorised batch), searches them "
                                   "with optuna and writes the Pareto front, the untuned design's objectives on the "
                                   "same plants, and every trial.")
    p.add_argument("scenario", nargs="?", help="Scenario JSON file ('-' for stdin), or a satellite mapping request "
                                               "(its emulation is tuned); not needed with --from-result.")
    p.add_argument("--controller", metavar="TYPE", help="Controller to tune (default: the scenario's): lqr, "
                                                         "integral_lqr, fuzzy or geometric.")
    p.add_argument("--objectives", default="rms_error,excess_energy", metavar="A,B",
                   help="Minimised objectives: rms_error, max_error, excess_energy, energy, peak_rotor_speed, "
                        "saturation_time, rms_attitude_error (default: rms_error,excess_energy).")
    p.add_argument("--statistic", default="mean", help="Reduction over the Monte Carlo: mean, max or pNN (default mean).")
    p.add_argument("--trials", type=int, default=64, metavar="N", help="Candidate designs to fly (default 64).")
    p.add_argument("--population", type=int, metavar="P", help="Candidates per generation (default min(N, 16)).")
    p.add_argument("--monte-carlo", type=int, metavar="M", dest="monte_carlo",
                   help="Plants each candidate flies (default 8): the scenario's mass scale ± 5 %% (normal).")
    p.add_argument("--monte-carlo-spec", metavar="MC.json", help="A full Monte Carlo specification (as quadsat batch's "
                                                                 "monte_carlo) instead of --monte-carlo.")
    p.add_argument("--seed", type=int, default=0, help="Seed of the sampler and of the default Monte Carlo.")
    p.add_argument("--sampler", default="auto", choices=("auto", "nsga2", "tpe", "cmaes"),
                   help="auto: cmaes for one objective, else nsga2.")
    p.add_argument("--weights", metavar="W1,W2", help="cmaes: weights of the scalarised objectives.")
    p.add_argument("--search", metavar="A,B", help="Parameters to search (the others stay at the untuned value).")
    p.add_argument("--fix", action="append", default=[], metavar="NAME=VALUE", help="Hold a parameter (repeatable).")
    p.add_argument("--range", action="append", default=[], metavar="NAME=LOW:HIGH", dest="ranges",
                   help="Search a parameter within LOW..HIGH (either may be empty; repeatable).")
    p.add_argument("--max-tilt-deg", type=float, help="Constraint on the flown tilt (default: tilt_max_deg + 10).")
    p.add_argument("--max-error", type=float, help="Constraint on the largest error (m; %% for a satellite reference).")
    p.add_argument("--out", metavar="RESULT.json", help="Write the result (pareto, default, trials, ...) here.")
    p.add_argument("--plots", metavar="DIR", help="Write the Pareto front as DIR/pareto_front.png.")
    p.add_argument("--from-result", metavar="RESULT.json", help="Take the front from a saved result instead of searching.")
    p.add_argument("--pick", default="knee", metavar="K", help="Point of the front for the actions below: its number "
                                                               "(0 = lowest first objective) or 'knee' (default).")
    p.add_argument("--write-scenario", metavar="SCENARIO.json", help="Write the scenario with the picked point as its controller.")
    p.add_argument("--fly", action="store_true", help="Fly the picked point and the untuned design on the scenario.")
    p.add_argument("--compare", action="store_true", help="Compare the picked point with the untuned design "
                                                          "(quadsat compare's table; overlay plots into --plots).")
    p.add_argument("--export-firmware", metavar="DIR", help="Export the picked point as C firmware (quadsat export-firmware).")
    p.add_argument("--quiet", action="store_true", help="No progress on stderr.")
    p.set_defaults(func=run)


def _number(text: str, where: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ParameterError(where, f"not a number: {text!r}") from None
    if not math.isfinite(value):
        raise ParameterError(where, f"must be finite, got {text!r}")
    return value


def parameter_overrides(fixes: list[str], ranges: list[str]) -> dict[str, dict[str, float]]:
    """``--fix NAME=V`` and ``--range NAME=LO:HI`` as the spec's ``parameters``.

    Raises
    ------
    ParameterError
        ``parameters.NAME`` for a malformed entry.
    """
    out: dict[str, dict[str, float]] = {}
    for text in fixes:
        name, sep, value = text.partition("=")
        if not sep or not name.strip():
            raise ParameterError("parameters", f"--fix wants NAME=VALUE, got {text!r}")
        out[name.strip()] = {"fixed": _number(value, f"parameters.{name.strip()}.fixed")}
    for text in ranges:
        name, sep, bounds = text.partition("=")
        low, colon, high = bounds.partition(":")
        if not sep or not colon or not name.strip():
            raise ParameterError("parameters", f"--range wants NAME=LOW:HIGH, got {text!r}")
        entry: dict[str, float] = {}
        if low.strip():
            entry["low"] = _number(low, f"parameters.{name.strip()}.low")
        if high.strip():
            entry["high"] = _number(high, f"parameters.{name.strip()}.high")
        out.setdefault(name.strip(), {}).update(entry)
    return out


def _split(text: str | None) -> list[str] | None:
    return None if text is None else [t.strip() for t in text.split(",") if t.strip()]


def build_spec(args: argparse.Namespace, scenario_data: Any):
    """The :class:`~sim_core.tuning.search.TuningSpec` the arguments describe."""
    from sim_core.tuning.search import TuningSpec

    data: dict[str, Any] = {"scenario": scenario_data, "objectives": _split(args.objectives) or [],
                            "statistic": args.statistic, "trials": args.trials, "seed": args.seed,
                            "sampler": args.sampler, "parameters": parameter_overrides(args.fix, args.ranges)}
    if args.controller:
        data["controller"] = args.controller
    if args.population is not None:
        data["population"] = args.population
    if args.monte_carlo_spec:
        data["monte_carlo"] = read_json(args.monte_carlo_spec)
    elif args.monte_carlo is not None:
        from sim_core.scenario import load_scenario
        from sim_core.tuning.search import default_monte_carlo

        if args.monte_carlo < 1:
            raise ParameterError("monte_carlo.runs", f"must be at least 1, got {args.monte_carlo}")
        mc = default_monte_carlo(load_scenario(scenario_data), args.seed)
        data["monte_carlo"] = mc.model_copy(update={"runs": args.monte_carlo}).model_dump()
    if args.weights:
        data["weights"] = [_number(w, "weights") for w in _split(args.weights) or []]
    if args.search is not None:
        data["search"] = _split(args.search)
    if args.max_tilt_deg is not None:
        data["max_tilt_deg"] = args.max_tilt_deg
    if args.max_error is not None:
        data["max_error"] = args.max_error
    return TuningSpec.model_validate(data)


def emulation_request_scenario(data: Any, controller: str | None) -> Any:
    """A satellite mapping request (``{satellite, lab, vehicle}``, as ``quadsat map`` reads) becomes its
    emulation scenario flown by ``controller`` (default LQR); a scenario is returned as it is."""
    if isinstance(data, dict) and "satellite" in data and "lab" in data and "reference" not in data:
        from sim_core.satellite.emulation import emulation_scenario

        return emulation_scenario(data, controller=controller or "lqr").model_dump(mode="json", exclude_none=True)
    return data


def _fmt(value: float | None) -> str:
    return "—" if value is None or not math.isfinite(value) else f"{value:.6g}"


def front_table(result: dict[str, Any]) -> str:
    """The front as a text table (objectives, total energy, robustness, dominance of the default)."""
    names = [o["name"] for o in result["objectives"]]
    units = {o["name"]: o["unit"] for o in result["reported"]}
    extra = [n for n in ("energy",) if n not in names]
    head = ["#", "trial"] + [f"{n} ({units[n]})" for n in names + extra] + [f"worst {names[0]}", "beats default"]
    rows = [["default", "—"] + [_fmt(result["default"]["objectives"][n]) for n in names + extra]
            + [_fmt(result["default"]["spread"][names[0]]["max"]), ""]]
    for k, p in enumerate(result["pareto"]):
        rows.append([str(k), str(p["trial"])] + [_fmt(p["objectives"][n]) for n in names + extra]
                    + [_fmt(p["spread"][names[0]]["max"]), "yes" if p["dominates_default"] else ""])
    widths = [max(len(r[j]) for r in [head] + rows) for j in range(len(head))]
    return "\n".join("  ".join(c.rjust(w) for c, w in zip(r, widths)) for r in [head] + rows)


def _progress(quiet: bool, total: int):
    if quiet:
        return None

    def report(first: int, records: list[dict[str, Any]]) -> None:
        done = first + len(records)
        feasible = sum(r["feasible"] for r in records)
        print(f"tune: {done}/{total} trials ({feasible}/{len(records)} feasible in this generation)",
              file=sys.stderr, flush=True)
    return report


def run(args: argparse.Namespace) -> int:
    from sim_core.tuning.figures import pareto_figure
    from sim_core.tuning.search import pick, scenario_with, tune

    data = None
    try:
        if args.from_result:
            result = read_json(args.from_result)
            if not isinstance(result, dict) or "pareto" not in result or "scenario" not in result:
                raise BadInput(f"{args.from_result}: not a quadsat tune result (no 'pareto' and 'scenario')")
        else:
            if not args.scenario:
                raise BadInput("give a SCENARIO.json to tune (or --from-result RESULT.json)")
            data = read_json(args.scenario)
            spec = build_spec(args, emulation_request_scenario(data, args.controller))
            result = tune(spec, on_generation=_progress(args.quiet, spec.trials))
    except (BadInput, ValidationError, ParameterError) as exc:
        return report_bad_input(exc, data)
    if args.out and not args.from_result:
        Path(args.out).write_text(json.dumps(result, indent=1, allow_nan=False) + "\n")
        print(f"wrote {args.out}")
    print(front_table(result))
    timing = result.get("timing")
    if timing and not args.from_result:
        print(f"{len(result['trials'])} trials in {timing['wall_s']:.1f} s ({timing['trials_per_s']:.2f} trials/s), "
              f"{100 * timing['simulator_share']:.0f} % of it in the simulator")
    if args.plots:
        print(f"wrote {pareto_figure(result, Path(args.plots) / 'pareto_front.png')}")
    if not (args.write_scenario or args.fly or args.compare or args.export_firmware):
        return 0
    try:
        point = pick(result, args.pick if args.pick == "knee" else _pick_index(args.pick))
        return _act(args, result, point, scenario_with(result, point))
    except (BadInput, ValidationError, ParameterError) as exc:
        return report_bad_input(exc)


def _pick_index(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise ParameterError("pick", f"a point number or 'knee', got {text!r}") from None


def _act(args: argparse.Namespace, result: dict[str, Any], point: dict[str, Any], scenario_data: dict[str, Any]) -> int:
    from sim_core.scenario import load_scenario

    index = result["pareto"].index(point)
    print(f"picked point {index} (trial {point['trial']}): " +
          ", ".join(f"{n} {_fmt(point['objectives'][n])}" for n in (o["name"] for o in result["objectives"])))
    if args.write_scenario:
        Path(args.write_scenario).write_text(json.dumps(scenario_data, indent=1) + "\n")
        print(f"wrote {args.write_scenario} (fly it: quadsat simulate {args.write_scenario})")
    scenario = load_scenario(scenario_data)
    untuned = result["default"]["settings"]
    if args.fly:
        from sim_core.simulate import simulate_batch
        from sim_core.tuning.objectives import member_values

        base = load_scenario({**scenario_data, "controller": untuned})
        batch = simulate_batch([base, scenario])
        for label, run in (("untuned", batch[0]), (f"point {index}", batch[1])):
            values = member_values(run.metrics, run.scenario)
            print(f"{label}: " + ", ".join(f"{n} {_fmt(v)}" for n, v in values.items()))
    if args.compare:
        from sim_core.compare import compare_controllers, format_table
        from sim_core.reports.figures import write_overlay_plots

        comparison = compare_controllers(scenario, [{**untuned, "label": "untuned"},
                                                    {**point["settings"], "label": f"tuned #{index}"}])
        print(format_table(comparison))
        if args.plots:
            for path in write_overlay_plots(comparison, args.plots):
                print(f"wrote {path}")
    if args.export_firmware:
        from sim_core.controllers.registry import with_capability
        from sim_core.firmware.generator import export_firmware

        if result["controller"] not in with_capability("firmware_export"):
            raise BadInput(f"--export-firmware: firmware export supports {list(with_capability('firmware_export'))}, "
                           f"not {result['controller']!r}")
        export = export_firmware(point["settings"], args.export_firmware, scenario=scenario)
        for path in (export.header, export.vectors, export.program, export.makefile):
            print(f"wrote {path}")
    return 0
