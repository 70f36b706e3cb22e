"""``quadsat batch SPEC.json``: run a Monte Carlo or sweep batch on this machine and print its summary.

A formation Monte Carlo (``{"formation": <mapping request with satellites>, "controller",
"monte_carlo": {...}}``, :class:`sim_core.satellite.formation_batch.FormationBatchSpec`, the body
``POST /api/batches`` takes for a formation) draws every member's quadrotor and satellite
``monte_carlo.runs`` times, flies each chunk of draws (every member of every draw) as one batch
and prints ``{"kind": "formation_monte_carlo", "total" (draws), "members", "diverged",
"wall_time_s", "summary"}``: the share of faithful draws (``summary.faithful.fraction_true``), the
verdict counts and the closest approach's distribution; ``--members`` writes each draw's record.
"""
from __future__ import annotations

import argparse
import sys
import time
from typing import TextIO


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("batch", help="Run a Monte Carlo or sweep batch locally and print the summary JSON.",
                       description="SPEC.json is the body of POST /api/batches: a scenario plus monte_carlo or "
                                   "sweep. Progress goes to stderr, the summary JSON to stdout.")
    p.add_argument("spec", help="Batch specification JSON file ('-' for stdin).")
    p.add_argument("--out", metavar="SUMMARY.json", help="Also write the summary JSON to this file.")
    p.add_argument("--members", metavar="MEMBERS.json", help="Write every member's metrics to this file.")
    p.add_argument("--chunk-size", type=int, default=None, help="Members simulated per vectorised chunk.")
    p.add_argument("--no-progress", action="store_true", help="No progress bar.")
    p.set_defaults(func=run)


class ProgressBar:
    """A one-line progress bar on a terminal; a line per 10 % elsewhere (logs, pipes)."""

    def __init__(self, total: int, stream: TextIO | None = None, width: int = 30) -> None:
        self.total = max(1, total)
        self.stream = sys.stderr if stream is None else stream  # looked up now: sys.stderr may be replaced
        self.width = width
        self.start = time.perf_counter()
        self.tty = self.stream.isatty()
        self._last_decile = -1

    def __call__(self, done: int, total: int) -> None:
        fraction = done / self.total
        elapsed = time.perf_counter() - self.start
        filled = int(round(fraction * self.width))
        line = f"[{'#' * filled}{'.' * (self.width - filled)}] {fraction:4.0%} {done}/{total} members, {elapsed:.1f} s"
        if self.tty:
            self.stream.write("\r" + line + ("\n" if done >= total else ""))
        elif int(fraction * 10) > self._last_decile or done >= total:
            self._last_decile = int(fraction * 10)
            self.stream.write(line + "\n")
        self.stream.flush()


def run(args: argparse.Namespace) -> int:
    from pydantic import ValidationError

    from server.commands.common import BadInput, read_json, report_bad_input, write_json
    from server.validation import check_members
    from sim_core.errors import ParameterError
    from sim_core.uncertainty import BatchSpec, run_batch_spec

    try:
        data = read_json(args.spec)
        if isinstance(data, dict) and "formation" in data:
            return run_formation(args, data)
        spec = BatchSpec.model_validate(data)
        if args.chunk_size is not None and args.chunk_size < 1:
            raise ParameterError("--chunk-size", "must be a positive integer")
        check_members(spec)  # every member before the first is flown, as POST /api/batches does
        chunk = args.chunk_size or max(1, min(256, -(-spec.size // 20)))
        progress = None if args.no_progress else ProgressBar(spec.size)
        start = time.perf_counter()
        metrics, summary = run_batch_spec(spec, chunk_size=chunk, progress=progress)
    except (BadInput, ValidationError, ParameterError) as exc:
        return report_bad_input(exc)
    wall = time.perf_counter() - start
    result = {"kind": "monte_carlo" if spec.monte_carlo is not None else "sweep", "total": spec.size,
              "diverged": sum(bool(m.get("diverged")) for m in metrics), "wall_time_s": wall, "summary": summary}
    if args.members:
        import json
        from pathlib import Path

        from server.schemas import json_safe

        Path(args.members).write_text(json.dumps(json_safe(metrics), allow_nan=False) + "\n")
    write_json(result, args.out)
    return 0


def run_formation(args: argparse.Namespace, data: dict) -> int:
    """``quadsat batch`` of a formation Monte Carlo (see the module docstring).

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line.
    data : dict
        The specification read (a :class:`~sim_core.satellite.formation_batch.FormationBatchSpec`).

    Returns
    -------
    int
        0, or 2 for bad input.
    """
    from pydantic import ValidationError

    from server.commands.common import report_bad_input, write_json
    from server.schemas import json_safe
    from sim_core.errors import ParameterError
    from sim_core.satellite.formation_batch import FormationBatchSpec, check_formation_draws, run_formation_batch

    try:
        spec = FormationBatchSpec.model_validate(data)
        if args.chunk_size is not None and args.chunk_size < 1:
            raise ParameterError("--chunk-size", "must be a positive integer")
        check_formation_draws(spec)  # every draw's plants checked before the first is flown
        chunk = args.chunk_size or max(1, min(64, -(-spec.size // 10)))
        progress = None if args.no_progress else ProgressBar(spec.size)
        start = time.perf_counter()
        records, summary = run_formation_batch(spec, chunk_size=chunk, progress=progress)
    except (ValidationError, ParameterError) as exc:
        return report_bad_input(exc, data)
    result = {"kind": "formation_monte_carlo", "total": spec.size, "members": spec.member_count,
              "diverged": sum(bool(r.get("diverged")) for r in records), "wall_time_s": time.perf_counter() - start,
              "summary": summary}
    if args.members:
        import json
        from pathlib import Path

        Path(args.members).write_text(json.dumps(json_safe(records), allow_nan=False) + "\n")
    write_json(json_safe(result), args.out)
    return 0
