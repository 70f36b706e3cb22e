"""Helpers shared by the subcommands: reading JSON inputs and reporting bad input."""
from __future__ import annotations

import contextlib
import gc
import json
import os
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from server.validation import format_errors
from sim_core.errors import ParameterError

BAD_INPUT = 2


class BadInput(Exception):
    """Input the user must fix; printed without a traceback, exit code 2."""


@contextlib.contextmanager
def cyclic_gc_paused() -> Iterator[None]:
    """Run a one-shot command without Python's cyclic garbage collector (restored on exit).

    Starting a run builds some 130 000 long-lived objects (numba's typing registries and the
    compiled loop it loads from the cache, the pydantic schemas), and the collector walks all of
    them again each time the heap grows by a quarter: 0.11-0.17 s, an eighth of ``quadsat simulate``,
    freeing nothing. Reference counting still frees everything that is not in a cycle; the few
    cycles a single run leaves go when the process exits. Not for long-lived commands (serve).
    """
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if enabled:
            gc.enable()


@contextlib.contextmanager
def single_threaded_blas() -> Iterator[None]:
    """Let numpy and scipy load their BLAS with one thread, unless ``OPENBLAS_NUM_THREADS`` is set.

    Each of the two OpenBLAS copies (numpy's, and scipy's, which numba loads) starts a worker thread
    per extra core as it loads, and each worker spins ~50 ms waiting for work before it sleeps. One
    run has no BLAS work worth sharing (the LQR design's 12 x 12 solves are faster on one thread),
    and on a busy machine the spinning takes the core the run needs. It acts only in a process
    that has not loaded numpy yet; the variable is removed again on exit.
    """
    if "OPENBLAS_NUM_THREADS" in os.environ or "numpy" in sys.modules:
        yield
        return
    os.environ["OPENBLAS_NUM_THREADS"] = "1"
    try:
        yield
    finally:
        os.environ.pop("OPENBLAS_NUM_THREADS", None)


def read_json(path: str) -> Any:
    """Parse a JSON file (``-`` for stdin) or raise :class:`BadInput` saying what is wrong."""
    try:
        data = sys.stdin.buffer.read() if path == "-" else Path(path).read_bytes()
    except OSError as exc:
        raise BadInput(f"cannot read {path}: {exc.strerror}") from None
    try:
        text = data.decode("utf-8-sig")  # a byte-order mark is no error
    except UnicodeDecodeError as exc:
        raise BadInput(f"{path}: not UTF-8 text (byte {exc.start}: {exc.reason}); save it as UTF-8 JSON") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise BadInput(f"{path}: not valid JSON (line {exc.lineno}, column {exc.colno}: {exc.msg})") from None


def report_bad_input(exc: Exception, body: Any = None) -> int:
    """Print a bad-input error to stderr and return exit code 2 (``body``: the document read, if any)."""
    if isinstance(exc, (ValidationError, ParameterError)):
        print("invalid input:\n" + format_errors(exc, body), file=sys.stderr)
    else:
        print(f"invalid input: {exc}", file=sys.stderr)
    return BAD_INPUT


def write_json(data: Any, path: str | None) -> None:
    """Print JSON to stdout and, if ``path`` is given, write it there too."""
    text = json.dumps(data, indent=2, allow_nan=False, default=float)
    print(text)
    if path:
        Path(path).write_text(text + "\n")
