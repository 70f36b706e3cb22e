"""``GET /api/health`` latency while ``POST /api/batches`` validates a 10,000-member batch, this tree
against an earlier revision in one run. Prints figures; asserts nothing (machines are shared and noisy).

    python bench/bench_health_during_validation.py [--rev main] [--members 10000] [--repeats 3]

Two ``quadsat serve`` processes (no live view, one pool worker), one importing ``--rev``'s sources
(checked out into a temporary ``git worktree``) and one this tree's, take turns: each turn posts
the same batches to one server while a prober thread of this process asks ``GET /api/health``
every 5 ms over a kept-alive connection, from just before the ``POST`` until its answer. The
batches are ``--members``-value sweeps whose *last* value is impossible, so the server validates
every member and answers ``422`` (nothing is queued, no pool starts, no compiled code runs):

- ``plant.mass_scale``, the last too heavy to lift itself (each member's plant is checked, the
  heaviest validation),
- ``initial_state.position_m.0`` (each member a full scenario validation, the plant once),

(a Monte Carlo's members are checked at once, vectorised: 10,000 in about 0.2 s). Printed per tree: the ``POST``'s time and the
health probes' p50 / p95 / p99 / max during it (and idle, between batches), then the ratios
this tree / ``--rev``. Each server first validates one such batch untimed (it may start a worker
process for it: that time is printed apart).
"""
from __future__ import annotations

import argparse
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
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from revision_tree import ROOT, revision_tree  # noqa: E402

SCENARIO = {"controller": {"type": "pd"}, "reference": {"type": "hover", "position_m": [0.0, 0.0, 1.0]},
            "initial_state": {"position_m": [1.0, 0.5, -0.5]}, "duration_s": 10.0, "physics_rate_hz": 1000,
            "control_rate_hz": 100}


def batches(members: int) -> dict[str, dict]:
    """The batches each turn posts (each refused only at its last member, so all are validated)."""
    mass = [0.5 + 0.9 * i / members for i in range(members - 1)] + [5.0]  # 5: cannot lift itself
    position = [-1.0 + 2.0 * i / members for i in range(members - 1)] + [1e9]
    return {
        "sweep plant.mass_scale": {"scenario": SCENARIO, "sweep": {"parameter": "plant.mass_scale", "values": mass}},
        "sweep initial_state.position_m.0": {"scenario": SCENARIO, "sweep": {
            "parameter": "initial_state.position_m.0", "values": position}},
    }


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Server:
    """``quadsat serve`` importing ``tree``'s sources, in a process of its own."""

    def __init__(self, tree: Path, data_dir: Path) -> None:
        self.port = free_port()
        env = {**os.environ, "PYTHONPATH": str(tree), "QUADSAT_DATA_DIR": str(data_dir),
               "QUADSAT_LIVE_VIEW": "false", "QUADSAT_WORKERS": "1"}
        env.pop("NUMBA_CACHE_DIR", None)
        self.process = subprocess.Popen([sys.executable, "-m", "server.cli", "serve", "--port", str(self.port),
                                         "--log-level", "warning"], env=env, cwd=tempfile.gettempdir())

    def __enter__(self) -> Server:
        deadline = time.monotonic() + 180
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                raise RuntimeError(f"quadsat serve exited with {self.process.returncode}")
            try:
                connection = http.client.HTTPConnection("127.0.0.1", self.port, timeout=2)
                connection.request("GET", "/api/health")
                if connection.getresponse().status == 200:
                    return self
            except OSError:
                pass
            time.sleep(0.1)
        raise RuntimeError("quadsat serve did not answer /api/health in 180 s")

    def __exit__(self, *exc) -> None:
        self.process.terminate()
        self.process.wait(60)


def probe(port: int, stop: threading.Event, latencies: list[float]) -> None:
    """``GET /api/health`` every 5 ms until ``stop``; each latency (s) appended."""
    connection = http.client.HTTPConnection("127.0.0.1", port, timeout=120)
    while not stop.is_set():
        start = time.perf_counter()
        connection.request("GET", "/api/health")
        response = connection.getresponse()
        response.read()
        latencies.append(time.perf_counter() - start)
        if response.status != 200:
            raise RuntimeError(f"health answered {response.status}")
        stop.wait(0.005)


def post_with_probes(port: int, body: bytes) -> tuple[float, int, list[float]]:
    """POST ``body`` to ``/api/batches`` while probing health: (its seconds, its status, the probes)."""
    latencies: list[float] = []
    stop = threading.Event()
    prober = threading.Thread(target=probe, args=(port, stop, latencies), daemon=True)
    prober.start()
    time.sleep(0.05)  # the prober's first requests are in before the POST
    connection = http.client.HTTPConnection("127.0.0.1", port, timeout=600)
    start = time.perf_counter()
    connection.request("POST", "/api/batches", body=body, headers={"Content-Type": "application/json"})
    response = connection.getresponse()
    response.read()
    took = time.perf_counter() - start
    stop.set()
    prober.join(120)
    return took, response.status, latencies


def idle_probes(port: int, count: int = 40) -> list[float]:
    latencies: list[float] = []
    stop = threading.Event()
    thread = threading.Thread(target=probe, args=(port, stop, latencies), daemon=True)
    thread.start()
    while len(latencies) < count:
        time.sleep(0.01)
    stop.set()
    thread.join(30)
    return latencies


def percentiles(latencies: list[float]) -> dict[str, float]:
    ms = np.asarray(latencies) * 1e3
    return {"p50": float(np.percentile(ms, 50)), "p95": float(np.percentile(ms, 95)),
            "p99": float(np.percentile(ms, 99)), "max": float(ms.max()), "n": int(ms.size)}


def load_average() -> str:
    try:
        return " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return "unknown"


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--rev", default="main", help="Revision to compare with (default main).")
    parser.add_argument("--members", type=int, default=10_000)
    parser.add_argument("--repeats", type=int, default=3, help="Turns per tree and batch, alternated.")
    args = parser.parse_args()
    bodies = {name: json.dumps(spec).encode() for name, spec in batches(args.members).items()}
    print(f"load average before: {load_average()} ({os.cpu_count()} CPUs)")
    with tempfile.TemporaryDirectory() as scratch, revision_tree(args.rev, Path(scratch)) as old:
        (Path(scratch) / "old-data").mkdir()
        (Path(scratch) / "new-data").mkdir()
        trees = {args.rev: (old, Path(scratch) / "old-data"), "this tree": (ROOT, Path(scratch) / "new-data")}
        servers = {name: Server(tree, data) for name, (tree, data) in trees.items()}
        for server in servers.values():
            server.__enter__()
        try:
            first = next(iter(bodies.values()))
            for tree, server in servers.items():
                took, status, _ = post_with_probes(server.port, first)
                print(f"  {tree}: first batch (untimed below) {took:.2f} s, status {status}")
            results = {(tree, batch): {"post": [], "status": set(), "probes": []} for tree in servers for batch in bodies}
            idle = {tree: [] for tree in servers}
            for repeat in range(args.repeats):
                order = list(servers) if repeat % 2 == 0 else list(servers)[::-1]
                for batch, body in bodies.items():
                    for tree in order:
                        port = servers[tree].port
                        idle[tree].extend(idle_probes(port, 20))
                        took, status, probes = post_with_probes(port, body)
                        entry = results[(tree, batch)]
                        entry["post"].append(took)
                        entry["status"].add(status)
                        entry["probes"].extend(probes)
        finally:
            for server in servers.values():
                server.__exit__()
    print(f"load average after: {load_average()}")
    print(f"GET /api/health (every 5 ms, kept-alive) while POST /api/batches validates {args.members:,} members "
          f"(refused at the last one), {args.repeats} turns per tree, alternated; ms:")
    for tree in servers:
        stats = percentiles(idle[tree])
        print(f"  {tree:>10} idle: p50 {stats['p50']:.1f}, p99 {stats['p99']:.1f}, max {stats['max']:.1f} ({stats['n']} probes)")
    for batch in bodies:
        print(f"  {batch}:")
        figures = {}
        for tree in servers:
            entry = results[(tree, batch)]
            stats = percentiles(entry["probes"])
            figures[tree] = stats
            print(f"    {tree:>10}: POST {statistics.median(entry['post']):.2f} s (median; status {sorted(entry['status'])}); "
                  f"health p50 {stats['p50']:.1f}, p95 {stats['p95']:.1f}, p99 {stats['p99']:.1f}, "
                  f"max {stats['max']:.1f} ({stats['n']} probes)")
        old_stats, new_stats = figures[args.rev], figures["this tree"]
        print(f"    this tree / {args.rev}: health p99 {new_stats['p99'] / old_stats['p99']:.3f}x, "
              f"max {new_stats['max'] / old_stats['max']:.3f}x; POST "
              f"{statistics.median(results[('this tree', batch)]['post']) / statistics.median(results[(args.rev, batch)]['post']):.2f}x")


if __name__ == "__main__":
    main()
