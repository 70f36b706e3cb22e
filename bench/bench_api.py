"""Speed of the REST API. Prints figures; asserts nothing (machines are shared and noisy).

    python bench/bench_api.py [--requests 100] [--runs 1000] [--workers N] [--server process|thread]

- ``POST /api/runs`` latency, p50 and p95 over ``--requests`` sequential requests of a 10 s
  scenario (1 kHz physics, PD), through a real server on a loopback port (``--server process``,
  the default: ``quadsat serve`` in a process of its own, as a user runs it, so that this
  client's CPU time does not share the server's GIL; ``thread``: uvicorn in a thread of this
  process, for profiling both sides at once), with the
  stored series (10 001 rows) and SQLite included, against raw ``simulate()`` of the same
  scenario in this process, timed alternately with the requests so that both see the same load
  on a shared machine; aim p50 <= 2x raw. The phases the server reports in its
  ``Server-Timing`` header are printed beside it (p50 of each; "outside the handler" is the
  client's latency less the handler's total: HTTP, routing, body validation, the answer's
  serialisation, the client). The series is written by the server's writer thread after the
  answer: after each request the client polls ``GET /api/runs/{id}`` until ``series_stored``
  (printed: p50 from the answer to the stored series), so that the next raw ``simulate()`` and
  request start on an idle server and the writer's work is not hidden in either timing.
- a ``--runs``-member Monte Carlo batch (10 s each) on the local process pool, from POST to
  ``done`` (the client waits for each change with ``GET /api/batches/{id}?wait_s=``, so it sees
  ``done`` as soon as it is stored; ``--poll-s 0.02`` polls every 20 ms instead, as a revision
  without ``wait_s`` is polled), against the same members as one raw ``sim_core`` batch in this
  process (``run_chunk`` over all members, numba parallel), alternated ``--repeats`` times so that
  both see the same outside load; aim within 1.25x the raw time. ``--requests 0`` times the batch only.
  ``--baseline REV`` also serves ``REV``'s sources (a temporary ``git worktree``) from a second
  ``quadsat serve`` and times the same batch there in the same turns, so that the before/after
  ratios come from one run (the in-process batch is this tree's: compare the pools only where
  ``sim_core`` is the same in both).
Compile and pool start-up are excluded: each path runs once before it is timed (the cold pool
start is printed separately).
"""
from __future__ import annotations

import argparse
import contextlib
import http.client
import json
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from datetime import datetime
from pathlib import Path

import httpx
import numpy as np
import uvicorn

from server.app import create_app
from server.settings import Settings

sys.path.insert(0, str(Path(__file__).resolve().parent))
from revision_tree import revision_tree  # noqa: E402

SCENARIO = {"controller": {"type": "pd"}, "reference": {"type": "hover", "position_m": [0.0, 0.0, 1.0]},
            "initial_state": {"position_m": [1.0, 0.5, -0.5]}, "duration_s": 10.0, "physics_rate_hz": 1000,
            "control_rate_hz": 100}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class BackgroundServer:
    """uvicorn serving the app in a thread of this process."""

    def __init__(self, app, port: int) -> None:
        self.server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning"))
        self.thread = threading.Thread(target=self.server.run, daemon=True)

    def __enter__(self) -> BackgroundServer:
        self.thread.start()
        while not self.server.started:
            time.sleep(0.02)
        return self

    def __exit__(self, *exc) -> None:
        self.server.should_exit = True
        self.thread.join(30)


class ServerProcess:
    """``quadsat serve`` (no live view) in a process of its own, stopped on exit; with ``tree``, that
    tree's sources (``PYTHONPATH``) rather than this interpreter's."""

    def __init__(self, data_dir: Path, port: int, workers: int, tree: Path | None = None) -> None:
        env = {**os.environ, "QUADSAT_DATA_DIR": str(data_dir), "QUADSAT_LIVE_VIEW": "false",
               "QUADSAT_WORKERS": str(workers)}
        if tree is not None:
            env["PYTHONPATH"] = str(tree)
        self.base = f"http://127.0.0.1:{port}"
        self.process = subprocess.Popen([sys.executable, "-m", "server.cli", "serve", "--port", str(port),
                                         "--log-level", "warning"], env=env,
                                        cwd=None if tree is None else tempfile.gettempdir())

    def __enter__(self) -> ServerProcess:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                raise RuntimeError(f"quadsat serve exited with {self.process.returncode}")
            try:
                if httpx.get(f"{self.base}/api/health", timeout=1).status_code == 200:
                    return self
            except httpx.TransportError:
                pass
            time.sleep(0.1)
        raise RuntimeError("quadsat serve did not answer /api/health in 120 s")

    def __exit__(self, *exc) -> None:
        self.process.terminate()
        self.process.wait(60)


class MinimalClient:
    """``POST /api/runs`` through the standard library's ``http.client`` on one kept-alive
    connection: what is left of a client's own time when it does no more than send and read."""

    def __init__(self, port: int) -> None:
        self.connection = http.client.HTTPConnection("127.0.0.1", port, timeout=600)
        self.body = json.dumps(SCENARIO).encode()

    def post_run(self) -> tuple[str, dict]:
        """The answer's ``Server-Timing`` header and its run."""
        self.connection.request("POST", "/api/runs", body=self.body, headers={"Content-Type": "application/json"})
        response = self.connection.getresponse()
        data = response.read()
        if response.status != 201:
            raise RuntimeError(f"POST /api/runs answered {response.status}: {data[:500]!r}")
        return response.getheader("server-timing", ""), json.loads(data)


POLL_S = 0.0
"""Seconds between progress polls (``--poll-s``); 0: wait for each change (``GET …?wait_s=``)."""


def run_batch(client: httpx.Client, spec: dict, poll_s: float | None = None) -> tuple[float, dict]:
    poll_s = POLL_S if poll_s is None else poll_s
    start = time.perf_counter()
    batch = client.post("/api/batches", json=spec).raise_for_status().json()
    while batch["status"] in ("queued", "running"):
        if poll_s > 0:
            time.sleep(poll_s)
            batch = client.get(f"/api/batches/{batch['id']}").raise_for_status().json()
        else:  # the server answers at the batch's next change
            response = client.get(f"/api/batches/{batch['id']}", params={"wait_s": 10})
            if response.status_code == 422:  # a revision without wait_s (--baseline): poll as it was polled
                poll_s = 0.02
                continue
            batch = response.raise_for_status().json()
    if batch["status"] != "done":
        raise RuntimeError(f"batch ended {batch['status']}: {batch['error']}")
    return time.perf_counter() - start, batch


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--requests", type=int, default=100, help="POST /api/runs requests timed (0: only the batch).")
    parser.add_argument("--runs", type=int, default=1000)
    parser.add_argument("--repeats", type=int, default=7, help="Pool and in-process batches, alternated (a median of 7: single turns scatter 0.5-1.6x on a shared machine).")
    parser.add_argument("--workers", type=int, default=None, help="Local pool processes (default: CPU count).")
    parser.add_argument("--server", choices=("process", "thread"), default="process",
                        help="quadsat serve in its own process (default) or uvicorn in a thread of this one.")
    parser.add_argument("--poll-s", type=float, default=0.0,
                        help="Seconds between the batch's progress polls; 0 (default): GET ?wait_s= answers at "
                             "each change, so the client sees 'done' at once and the polls take no CPU from the pool.")
    parser.add_argument("--baseline", default=None, metavar="REV",
                        help="Also time the batch on a server of this revision's sources, in the same turns.")
    args = parser.parse_args()
    global POLL_S
    POLL_S = args.poll_s
    workers = args.workers or os.cpu_count() or 1

    from sim_core.scenario import Scenario
    from sim_core.simulate import simulate
    from sim_core.uncertainty import BatchSpec, run_chunk

    scenario = Scenario.model_validate(SCENARIO)
    simulate(scenario)  # compile / load the numba cache in this process

    print(f"load average before: {_load()}")
    with contextlib.ExitStack() as stack:
        data = stack.enter_context(tempfile.TemporaryDirectory())
        baseline = None
        if args.baseline:
            scratch = Path(stack.enter_context(tempfile.TemporaryDirectory()))
            tree = stack.enter_context(revision_tree(args.baseline, scratch))
            (scratch / "data").mkdir()
            baseline_port = free_port()
            baseline = stack.enter_context(ServerProcess(scratch / "data", baseline_port, workers, tree))
            baseline_client = stack.enter_context(httpx.Client(base_url=baseline.base, timeout=600))
        port = free_port()
        if args.server == "process":
            server = ServerProcess(Path(data), port, workers)
        else:
            server = BackgroundServer(create_app(Settings(data_dir=Path(data), live_view=False, workers=workers)), port)
        with server, httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=600) as client:
            minimal = MinimalClient(port)
            for _ in range(5 if args.requests else 0):
                client.post("/api/runs", json=SCENARIO).raise_for_status()
                minimal.post_run()
            latencies, raw_times, phases, stored_after = [], [], [], []
            minimal_latencies, minimal_phases = [], []
            for i in range(args.requests):
                raw_times.append(_timed(lambda: simulate(scenario)))
                for use_httpx in ((True, False) if i % 2 == 0 else (False, True)):
                    start = time.perf_counter()
                    if use_httpx:
                        response = client.post("/api/runs", json=SCENARIO)
                        answered = time.perf_counter()
                        assert response.status_code == 201, response.text
                        latencies.append(answered - start)
                        phases.append(_server_timing(response.headers.get("server-timing", "")))
                        run = response.json()
                    else:
                        timing, run = minimal.post_run()
                        answered = time.perf_counter()
                        minimal_latencies.append(answered - start)
                        minimal_phases.append(_server_timing(timing))
                    stored = _series_stored(client, run) - answered
                    if use_httpx:
                        stored_after.append(stored)
            if args.requests:
                _print_requests(args, latencies, raw_times, phases, stored_after, minimal_latencies, minimal_phases)

            spec = {"scenario": SCENARIO, "monte_carlo": {"runs": args.runs, "seed": 1,
                                                          "inertia_scale": {"mean": 1.0, "std": 0.1}}}
            cold, _ = run_batch(client, {**spec, "monte_carlo": {**spec["monte_carlo"], "runs": 8}})
            if baseline is not None:
                run_batch(baseline_client, {**spec, "monte_carlo": {**spec["monte_carlo"], "runs": 8}})
            parsed = BatchSpec.model_validate(spec)
            run_chunk(parsed, 0, 2)
            pool_times, raw_times_batch, pool_cpu, raw_cpu = [], [], [], []
            baseline_times, baseline_cpu = [], []
            pool_phases: list[dict[str, float]] = []
            server_pid = server.process.pid if isinstance(server, ServerProcess) else None

            server_cpu: dict[str, list[float]] = {"pool": [], "baseline": []}

            def timed_pool(on: httpx.Client, pid: int | None, kind: str) -> tuple[float, float | None, dict]:
                cpu0, own0 = _tree_cpu_s(pid), _process_cpu_s(pid)
                wall, done = run_batch(on, spec)
                cpu1, own1 = _tree_cpu_s(pid), _process_cpu_s(pid)
                if own0 is not None and own1 is not None:
                    server_cpu[kind].append(own1 - own0)
                return wall, None if cpu0 is None or cpu1 is None else cpu1 - cpu0, done

            for repeat in range(args.repeats):  # alternated, so that all see the same outside load
                steps = ["pool", "raw"] + (["baseline"] if baseline is not None else [])
                for step in steps[repeat % len(steps):] + steps[:repeat % len(steps)]:
                    if step == "pool":
                        pool_wall, cpu, batch = timed_pool(client, server_pid, "pool")
                        pool_phases.append(_batch_phases(batch, pool_wall))
                        pool_times.append(pool_wall)
                        pool_cpu.append(cpu)
                    elif step == "baseline":
                        wall, cpu, _ = timed_pool(baseline_client, baseline.process.pid, "baseline")
                        baseline_times.append(wall)
                        baseline_cpu.append(cpu)
                    else:
                        start_cpu = time.process_time()
                        raw_times_batch.append(_timed(lambda: run_chunk(parsed, 0, parsed.size)))
                        raw_cpu.append(time.process_time() - start_cpu)

        print(f"load average after: {_load()}")
        print(f"first batch (8 runs) incl. starting the pool: {cold:.2f} s")
        ratios = [p / r for p, r in zip(pool_times, raw_times_batch)]
        print(f"Monte Carlo batch of {args.runs} x 10 s on the local pool ({workers} processes, chunks of "
              f"{batch['chunk_size']}), POST to done, against the same members as one raw sim_core batch "
              f"in-process, alternated {args.repeats} times:")
        for p, r, q, pc, rc in zip(pool_times, raw_times_batch, ratios, pool_cpu, raw_cpu):
            cpu = f"; CPU {pc:.2f} s (server and workers) / {rc:.2f} s = {pc / rc:.2f}x" if pc is not None else ""
            print(f"  pool {p:.2f} s, in-process {r:.2f} s: ratio {q:.2f}x{cpu}")
        print(f"  median ratio {statistics.median(ratios):.2f}x (aim <= 1.25x)"
              + (f"; median CPU ratio {statistics.median(pc / rc for pc, rc in zip(pool_cpu, raw_cpu)):.2f}x "
                 "(what outside load cannot inflate: the pool's own overhead)" if None not in pool_cpu else ""))
        print("  where the pool's time goes (medians, from the batch's own timestamps): "
              + ", ".join(f"{name} {statistics.median(p[name] for p in pool_phases) * 1e3:.0f} ms"
                          for name in pool_phases[0]))
        if server_cpu["pool"]:
            print(f"  the API process's own CPU per batch (coordinator, storage, summary, the polls): median "
                  f"{statistics.median(server_cpu['pool']):.3f} s"
                  + (f", {args.baseline}'s {statistics.median(server_cpu['baseline']):.3f} s"
                     if server_cpu["baseline"] else ""))
        if baseline_times:
            base_ratios = [b / r for b, r in zip(baseline_times, raw_times_batch)]
            print(f"  the same batch on {args.baseline}'s server in the same turns:")
            for b, r, q, bc, rc in zip(baseline_times, raw_times_batch, base_ratios, baseline_cpu, raw_cpu):
                cpu = f"; CPU {bc:.2f} s / {rc:.2f} s = {bc / rc:.2f}x" if bc is not None else ""
                print(f"  {args.baseline} pool {b:.2f} s, in-process {r:.2f} s: ratio {q:.2f}x{cpu}")
            print(f"  {args.baseline}: median ratio {statistics.median(base_ratios):.2f}x"
                  + (f"; median CPU ratio {statistics.median(bc / rc for bc, rc in zip(baseline_cpu, raw_cpu)):.2f}x"
                     if None not in baseline_cpu else "")
                  + f"; this tree's pool / {args.baseline}'s, median of the turns: "
                  f"{statistics.median(p / b for p, b in zip(pool_times, baseline_times)):.3f}x")
        print(f"batch summary check: energy_j mean {batch['summary']['energy_j']['mean']:.3f} J over "
              f"{batch['summary']['energy_j']['count']} members")


def _print_requests(args, latencies, raw_times, phases, stored_after, minimal_latencies, minimal_phases) -> None:
    ms = np.array(latencies) * 1e3
    raw_ms = statistics.median(raw_times) * 1e3
    print(f"POST /api/runs ({args.server} server), 10 s scenario @ 1 kHz, {args.requests} requests: p50 {np.percentile(ms, 50):.1f} ms, "
          f"p95 {np.percentile(ms, 95):.1f} ms, mean {ms.mean():.1f} ms "
          f"(raw simulate() {raw_ms:.1f} ms; p50 / raw = {np.percentile(ms, 50) / raw_ms:.2f}x)")
    if all(phases):
        names = list(dict.fromkeys(name for p in phases for name in p))
        outside = [lat * 1e3 - p.get("total", 0.0) for lat, p in zip(latencies, phases)]
        print("  server phases, p50 ms: " + ", ".join(
            f"{name} {statistics.median(p.get(name, 0.0) for p in phases):.2f}" for name in names)
            + f"; outside the handler {statistics.median(outside):.2f}")
    print(f"  series stored by the writer thread, p50 {statistics.median(stored_after) * 1e3:.1f} ms after "
          "the answer (polled every 0.5 ms)")
    minimal_ms = np.array(minimal_latencies) * 1e3
    minimal_outside = [lat * 1e3 - p.get("total", 0.0) for lat, p in zip(minimal_latencies, minimal_phases)]
    print(f"  the same requests from a minimal client (the standard library's http.client, one kept-alive "
          f"connection), interleaved: p50 {np.percentile(minimal_ms, 50):.1f} ms, p95 "
          f"{np.percentile(minimal_ms, 95):.1f} ms (p50 / raw = {np.percentile(minimal_ms, 50) / raw_ms:.2f}x); "
          f"outside the handler {statistics.median(minimal_outside):.2f} ms: the rest of the difference is "
          "httpx's own time in this process")



def _batch_phases(batch: dict, wall_s: float) -> dict[str, float]:
    """A finished batch's wall time split by its stored timestamps (s): queued (created -> started:
    the coordinator picks it up), running (started -> finished: chunks, storage, summary), and
    what the client adds around them (its POST until the row exists, and its polls' delay in
    seeing ``done``)."""
    created, started, finished = (datetime.fromisoformat(batch[k]) for k in ("created_at", "started_at", "finished_at"))
    queued, running = (started - created).total_seconds(), (finished - started).total_seconds()
    return {"queued": queued, "running": running, "POST and polls": wall_s - queued - running}


def _server_timing(header: str) -> dict[str, float]:
    """``{"simulate": 4.1, ...}`` (ms) from a ``Server-Timing`` header (empty if there is none)."""
    out = {}
    for part in filter(None, (p.strip() for p in header.split(","))):
        name, _, params = part.partition(";")
        for param in params.split(";"):
            key, _, value = param.strip().partition("=")
            if key == "dur":
                out[name.strip()] = float(value)
    return out


def _series_stored(client: httpx.Client, run: dict) -> float:
    """perf_counter() when ``GET /api/runs/{id}`` first says the series is stored."""
    while not run.get("series_stored", True):
        time.sleep(0.0005)
        run = client.get(f"/api/runs/{run['id']}").raise_for_status().json()
    return time.perf_counter()


def _process_cpu_s(pid: int | None) -> float | None:
    """CPU seconds (user + system) used so far by process ``pid`` alone (Linux ``/proc``; None elsewhere)."""
    if pid is None or not os.path.isdir("/proc"):
        return None
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _tree_cpu_s(pid: int | None) -> float | None:
    """CPU seconds (user + system) used so far by process ``pid`` and its live descendants (Linux
    ``/proc``; None elsewhere or without a pid). The pool's workers live as long as the server, so
    a difference over a batch is the batch's CPU time in the server and its workers."""
    if pid is None or not os.path.isdir("/proc"):
        return None
    parents, times = {}, {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        parents[int(entry)] = int(fields[1])
        times[int(entry)] = (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    tree, frontier = {pid}, [pid]
    while frontier:
        parent = frontier.pop()
        children = [p for p, pp in parents.items() if pp == parent and p not in tree]
        tree.update(children)
        frontier.extend(children)
    return sum(times.get(p, 0.0) for p in tree)


def _load() -> str:
    try:
        return " ".join(f"{x:.2f}" for x in os.getloadavg()) + f" ({os.cpu_count()} CPUs)"
    except OSError:
        return "unknown"


def _timed(fn) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


if __name__ == "__main__":
    main()
