"""``quadsat export-firmware --controller TYPE --out DIR [--scenario S.json] [--check]``; TYPE: a controller with
the ``firmware_export`` capability (:mod:`sim_core.controllers.registry`)."""
from __future__ import annotations

import argparse

from pydantic import ValidationError

from server.commands.common import BadInput, read_json, report_bad_input
from sim_core.errors import ParameterError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("export-firmware", help="Write a controller as a C99 header with a test program.",
                       description="Writes quadsat_controller.h (gains, limits, fuzzy lookup table, control law, "
                                   "mixer), quadsat_test_vectors.h, test_controller.c and a Makefile into DIR.")
    p.add_argument("--controller", required=True, metavar="TYPE",
                   help="Controller to export: one with the firmware_export capability of the controller "
                        "registry (an unsupported one is refused with the list).")
    p.add_argument("--out", required=True, metavar="DIR", help="Folder to write into (created).")
    p.add_argument("--scenario", metavar="SCENARIO.json",
                   help="Take the vehicle, control rate and reference heading from this scenario, and its "
                        "controller settings if they are of the exported type.")
    p.add_argument("--settings", metavar="SETTINGS.json", help="Controller settings (a JSON object); overrides the scenario's.")
    p.add_argument("--points", type=int, default=128, metavar="N", help="Test inputs (at least 100; default 128).")
    p.add_argument("--seed", type=int, default=0, help="Seed of the test inputs.")
    p.add_argument("--check", action="store_true", help="Compile (gcc -std=c99 -Wall -Wextra -Werror) and run the test program.")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    # Lazy like every command: the CLI starts without loading the simulation core.
    from sim_core.controllers.registry import with_capability
    from sim_core.firmware.generator import export_firmware, run_firmware_check
    from sim_core.scenario import load_scenario

    try:
        supported = with_capability("firmware_export")
        if args.controller not in supported:
            raise BadInput(f"--controller: firmware export supports {list(supported)}, not {args.controller!r}")
        scenario = load_scenario(read_json(args.scenario)) if args.scenario else None
        controller: object = args.controller
        if scenario is not None and scenario.controller.type == args.controller:
            controller = scenario.controller
        if args.settings:
            data = read_json(args.settings)
            if not isinstance(data, dict):
                raise BadInput(f"{args.settings}: must hold a JSON object of controller settings")
            if data.setdefault("type", args.controller) != args.controller:
                raise BadInput(f"{args.settings}: settings of type {data['type']!r}, but --controller is {args.controller!r}")
            controller = data
        export = export_firmware(controller, args.out, scenario=scenario, points=args.points, seed=args.seed)
    except (BadInput, ValidationError, ParameterError) as exc:
        return report_bad_input(exc)
    for path in (export.header, export.vectors, export.program, export.makefile):
        print(f"wrote {path}")
    if not args.check:
        print(f"check it: make -C {export.directory} test")
        return 0
    try:
        check = run_firmware_check(export)
    except FileNotFoundError as exc:
        print(f"cannot check: {exc}")
        return 1
    if not check.compiled:
        print("the header does not compile:\n" + check.output)
        return 1
    print("\n".join(line for line in check.output.splitlines() if not line.startswith("point ")))
    return check.returncode
