"""50 concurrent clients against a real ``quadsat serve`` on a loopback port. Prints figures per
route (p50 / p95 / p99 latency, answers by status, transport errors); asserts nothing.

    python bench/bench_load.py [--clients 50] [--seconds 20] [--run-duration-s 2]

Each client loops until the time is up: ``POST /api/runs`` of a short PD hover, then
``GET /api/health`` and ``GET /api/runs``. The server is started for the bench with a fresh data
folder, no live view, and stopped (with its pool) at the end. ``429`` answers are the server's
back-pressure (``QUADSAT_MAX_WAITING_RUNS`` / ``QUADSAT_RUN_WAIT_S``), not failures; ``5xx`` and
transport errors are.
"""
from __future__ import annotations

import argparse
import asyncio
import collections
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time

import httpx
import numpy as np


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


async def client_loop(client: httpx.AsyncClient, deadline: float, scenario: dict,
                      latencies: dict[str, list[float]], statuses: dict[str, collections.Counter],
                      errors: collections.Counter) -> None:
    requests = (("POST /api/runs", "POST", "/api/runs", scenario), ("GET /api/health", "GET", "/api/health", None),
                ("GET /api/runs", "GET", "/api/runs", None))
    while time.monotonic() < deadline:
        for name, method, url, body in requests:
            start = time.perf_counter()
            try:
                response = await client.request(method, url, json=body)
            except httpx.HTTPError as exc:
                errors[f"{name}: {type(exc).__name__}"] += 1
                continue
            latencies[name].append(time.perf_counter() - start)
            statuses[name][response.status_code] += 1


async def load(base: str, clients: int, seconds: float, scenario: dict):
    latencies: dict[str, list[float]] = collections.defaultdict(list)
    statuses: dict[str, collections.Counter] = collections.defaultdict(collections.Counter)
    errors: collections.Counter = collections.Counter()
    limits = httpx.Limits(max_connections=clients, max_keepalive_connections=clients)
    async with httpx.AsyncClient(base_url=base, timeout=120, limits=limits) as client:
        deadline = time.monotonic() + seconds
        await asyncio.gather(*(client_loop(client, deadline, scenario, latencies, statuses, errors)
                               for _ in range(clients)))
    return latencies, statuses, errors


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--clients", type=int, default=50)
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--run-duration-s", type=float, default=2.0)
    args = parser.parse_args()
    scenario = {"controller": {"type": "pd"}, "reference": {"type": "hover", "position_m": [0, 0, 1]},
                "duration_s": args.run_duration_s}
    port = free_port()
    with tempfile.TemporaryDirectory() as data:
        env = {**os.environ, "QUADSAT_DATA_DIR": data, "QUADSAT_LIVE_VIEW": "false", "QUADSAT_HOST": "127.0.0.1"}
        server = subprocess.Popen([sys.executable, "-m", "server.cli", "serve", "--port", str(port),
                                   "--log-level", "warning"], env=env, start_new_session=True)
        base = f"http://127.0.0.1:{port}"
        try:
            deadline = time.monotonic() + 120
            while True:
                try:
                    if httpx.get(f"{base}/api/health", timeout=1).status_code == 200:
                        break
                except httpx.TransportError:
                    pass
                if time.monotonic() > deadline or server.poll() is not None:
                    raise SystemExit("server did not start")
                time.sleep(0.2)
            httpx.post(f"{base}/api/runs", json=scenario, timeout=120).raise_for_status()  # compiled loop loaded
            latencies, statuses, errors = asyncio.run(load(base, args.clients, args.seconds, scenario))
        finally:
            os.killpg(server.pid, signal.SIGTERM)
            server.wait(30)
    print(f"{args.clients} clients for {args.seconds:g} s against http://127.0.0.1 "
          f"(runs of {args.run_duration_s:g} s simulated):")
    for name in ("POST /api/runs", "GET /api/health", "GET /api/runs"):
        ms = np.array(latencies.get(name, [])) * 1e3
        counts = ", ".join(f"{code}: {n}" for code, n in sorted(statuses[name].items()))
        if ms.size:
            print(f"  {name:16s} n={ms.size:5d}  p50 {np.percentile(ms, 50):8.1f} ms  p95 {np.percentile(ms, 95):8.1f} ms"
                  f"  p99 {np.percentile(ms, 99):8.1f} ms  ({counts})")
        else:
            print(f"  {name:16s} no answers")
    server_errors = sum(n for s in statuses.values() for code, n in s.items() if code >= 500)
    print(f"  5xx answers: {server_errors}; transport errors: {sum(errors.values())} {dict(errors) or ''}")


if __name__ == "__main__":
    main()
