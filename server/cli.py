"""The ``quadsat`` command line. Each subcommand lives in ``server/commands/<name>.py`` and
exposes ``register(subparsers)``; the command sets ``func(args) -> int`` as its handler.

Exit codes: 0 success, 2 bad input (message names the field), 1 any other failure.

Every command module imports the core inside its handler, not at module level: building the
parser imports all of them, and ``quadsat --help`` then starts in a fraction of a second instead of
loading numba, python-control and the compiled loop (seconds).
"""
from __future__ import annotations

import argparse
import importlib
import sys

COMMAND_MODULES = [
    "server.commands.simulate",
    "server.commands.reproduce",
    "server.commands.serve",
    "server.commands.batch",
    "server.commands.map",
    "server.commands.compare",
    "server.commands.export_firmware",
    "server.commands.warmup",
    "server.commands.export_flight",
    "server.commands.fly",
    "server.commands.fly_loop",
    "server.commands.vehicle_sim",
    "server.commands.tune",
]


def _module_of(command: str) -> str | None:
    """The module of ``command`` by the naming rule (``export-flight``: ``export_flight``, ``warm-up``: ``warmup``)."""
    for name in COMMAND_MODULES:
        stem = name.rsplit(".", 1)[-1]
        if stem in (command.replace("-", "_"), command.replace("-", "")):
            return name
    return None


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The ``quadsat`` parser; given ``argv`` naming a command, only that command's module is imported.

    (Importing every command module costs tens of milliseconds of a one-second ``quadsat simulate``.)
    """
    parser = argparse.ArgumentParser(prog="quadsat", description="Emulate a satellite with a quadrotor.")
    sub = parser.add_subparsers(dest="command", required=True)
    only = _module_of(argv[0]) if argv else None
    if only is not None:
        importlib.import_module(only).register(sub)
        if argv[0] in sub.choices:
            return parser
    for name in COMMAND_MODULES:
        if name != only:
            importlib.import_module(name).register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser(argv).parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
