"""Start-up of ``quadsat simulate``: the whole command, end to end, in fresh processes.

    python bench/bench_cli.py [examples/hover_pd.json] [--runs 7] [--no-breakdown]

One untimed run first fills the compiler's cache if it is cold (and says so). Then the command
runs ``--runs`` times as ``quadsat simulate EXAMPLE > /dev/null``, each in a new process, and the
best and median wall time (and CPU time, user + system, steadier on a shared machine) are printed.

Two series are interleaved, run for run:

* ``as is``: the environment as it is. Where ``PYTHONDONTWRITEBYTECODE`` is set (as in some
  sandboxes and containers) Python compiles the project's own modules from source in every process.
* ``bytecode cached``: the same with a private ``PYTHONPYCACHEPREFIX`` that an untimed run has
  filled, as a normal installation has its ``__pycache__`` (nothing is written into the tree).

Then, unless ``--no-breakdown``: the time of each phase of one run (imports, validation, numba's
registry refresh, loading the compiled loop from the cache, the simulation itself, output), and
the import times from ``python -X importtime``: by package, the notable modules, and what the
first call of the compiled loop imports (numba's registries, with scipy.linalg). Nothing is asserted: the figures depend on the machine and on what else runs on it.
"""
from __future__ import annotations

import argparse
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_EXAMPLE = ROOT / "examples" / "hover_pd.json"

# The phases of one `quadsat simulate` run, timed in a child process (the command's own steps, in
# its order, with the cyclic collector paused where the command pauses it).
PHASES = r"""
import contextlib, json, sys, time
marks = [("start", time.perf_counter())]
def mark(name):
    marks.append((name, time.perf_counter()))
from server.commands import common
import server.commands.simulate
mark("cli: command module, pydantic, sim_core/__init__")
with getattr(common, "cyclic_gc_paused", contextlib.nullcontext)():  # (a tree from before the pause)
    import sim_core.scenario
    mark("import sim_core.scenario (numba, numpy, models)")
    import sim_core.simulate
    mark("import sim_core.simulate (compiled-loop modules)")
    scenario = sim_core.scenario.load_scenario(common.read_json(sys.argv[1]))
    mark("read + validate the scenario")
    from numba.core.registry import cpu_target
    cpu_target.target_context.refresh()  # what numba does first when it loads a cached function
    mark("numba registry refresh (incl. scipy.linalg)")
    result = sim_core.simulate.simulate(scenario)
    mark("first simulate: load the compiled loop + run")
    sim_core.simulate.simulate(scenario)
    mark("(second simulate: the run alone)")
    json.dumps(result.to_dict(), default=float)
    mark("result to JSON")
for (_, a), (name, b) in zip(marks, marks[1:]):
    print(f"{(b - a) * 1e3:8.1f} ms  {name}")
"""


def command(example: Path) -> list[str]:
    script = Path(sys.executable).with_name("quadsat")
    base = [str(script)] if script.exists() else [sys.executable, "-m", "server.cli"]
    return [*base, "simulate", str(example)]


def timed(argv: list[str], env: dict[str, str]) -> tuple[float, float]:
    """Wall and CPU (user + system) seconds of one run of ``argv``, stdout discarded."""
    start = time.perf_counter()
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, cwd=ROOT, env=env)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - start
    proc.returncode = os.waitstatus_to_exitcode(status)
    err = proc.stderr.read().decode()
    proc.stderr.close()
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(argv)} failed ({proc.returncode}):\n{err}")
    return wall, usage.ru_utime + usage.ru_stime


def summary(label: str, values: list[tuple[float, float]]) -> str:
    wall = [w for w, _ in values]
    cpu = [c for _, c in values]
    return (f"{label:<16} wall best {min(wall):.3f} s  median {statistics.median(wall):.3f} s   "
            f"CPU best {min(cpu):.3f} s  median {statistics.median(cpu):.3f} s   ({len(values)} runs)")


# Modules whose cumulative import time is worth a line of its own (where the run imports them).
NOTABLE = ("pydantic", "numpy", "numba", "llvmlite.binding", "yaml", "scipy", "scipy.linalg", "numpy.f2py",
           "sim_core", "sim_core.controllers", "sim_core.controllers.registry", "sim_core.trajectories",
           "sim_core.satellite.specification", "sim_core.satellite.mapping", "sim_core.flight.piecewise",
           "sim_core.scenario", "sim_core.simulate", "numba.np.arraymath")


def import_breakdown(example: Path, env: dict[str, str], top: int = 10) -> str:
    """Import times from ``-X importtime``: by top-level package (self times summed), the notable
    modules (cumulative), and what the first call of the compiled loop imports (numba's registries)."""
    proc = subprocess.run([sys.executable, "-X", "importtime", "-m", "server.cli", "simulate", str(example)],
                          capture_output=True, text=True, cwd=ROOT, env=env, check=True)
    rows = []  # (self us, cumulative us, depth, module), in the order the imports finished
    for line in proc.stderr.splitlines():
        m = re.match(r"import time:\s+(\d+) \|\s+(\d+) \|( *)(\S+)", line)
        if m:
            rows.append((int(m[1]), int(m[2]), len(m[3]) // 2, m[4]))
    by_package: dict[str, int] = defaultdict(int)
    for self_us, _, _, name in rows:
        by_package[name.split(".")[0]] += self_us
    lines = [f"imports: {sum(by_package.values()) / 1e3:.0f} ms in all (-X importtime adds some overhead of its own)",
             "  by package (self times):"]
    lines += [f"  {us / 1e3:7.1f} ms  {package}" for package, us in sorted(by_package.items(), key=lambda kv: -kv[1])[:top]]
    cumulative = {}
    for _, cum, _, name in rows:
        cumulative.setdefault(name, cum)
    lines.append("  notable modules (cumulative, with what they import first):")
    lines += [f"  {cumulative[name] / 1e3:7.1f} ms  {name}" for name in NOTABLE if name in cumulative]
    # Imports that finish at depth 0 after sim_core.simulate ran inside the command: the first call.
    after = [i for i, r in enumerate(rows) if r[2] == 0 and r[3] == "sim_core.simulate"]
    if after:
        first_call = [r for r in rows[after[0] + 1:] if r[2] == 0]
        lines.append(f"  during the first simulate call (numba loading its registries): "
                     f"{sum(r[1] for r in first_call) / 1e3:.0f} ms of imports, the largest:")
        lines += [f"  {cum / 1e3:7.1f} ms  {name}" for _, cum, _, name in sorted(first_call, key=lambda r: -r[1])[:4]]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("example", nargs="?", type=Path, default=DEFAULT_EXAMPLE)
    parser.add_argument("--runs", type=int, default=7)
    parser.add_argument("--no-breakdown", action="store_true")
    args = parser.parse_args()
    argv = command(args.example.resolve())

    as_is = dict(os.environ)
    prefix = Path(tempfile.mkdtemp(prefix="quadsat-bench-pyc-"))
    try:
        cached = {**as_is, "PYTHONPYCACHEPREFIX": str(prefix)}
        filling = {k: v for k, v in cached.items() if k != "PYTHONDONTWRITEBYTECODE"}
        wall, _ = timed(argv, filling)  # writes the bytecode; fills the compiler cache if it is cold
        note = " (the compiler's cache was cold: it was filled now)" if wall > 10 else ""
        print(f"{' '.join(argv)}{note}")
        print(f"PYTHONDONTWRITEBYTECODE={os.environ.get('PYTHONDONTWRITEBYTECODE', '(unset)')}")
        series: dict[str, list[tuple[float, float]]] = {"as is": [], "bytecode cached": []}
        for _ in range(args.runs):
            series["as is"].append(timed(argv, as_is))
            series["bytecode cached"].append(timed(argv, cached))
        for label, values in series.items():
            print(summary(label, values))
        if not args.no_breakdown:
            print("\nphases of one run (environment as is):")
            phases = subprocess.run([sys.executable, "-c", PHASES, str(args.example.resolve())],
                                    capture_output=True, text=True, cwd=ROOT, env=as_is, check=True)
            print(phases.stdout.rstrip())
            print()
            print(import_breakdown(args.example.resolve(), as_is))
    finally:
        shutil.rmtree(prefix, ignore_errors=True)


if __name__ == "__main__":
    main()
