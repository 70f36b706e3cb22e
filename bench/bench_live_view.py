"""Speed of the viser live view. Prints figures; asserts nothing (machines are shared and noisy).

    python bench/bench_live_view.py [--seconds 4] [--rate 30] [--browser]

- frames per second the playback thread reaches while a 60 s satellite emulation plays at 1x
  (aim >= 30), with no client and, with ``--browser``, with Debian's chromium connected;
- what ``publish()`` costs the thread that calls it (the API's request thread), p50 / p95;
- how much the playing view slows other work in the process: the same simulation timed with the
  view stopped and playing (p50 of 10), the ratio printed.
"""
from __future__ import annotations

import argparse
import socket
import statistics
import time

from server.live_view import LiveView
from sim_core.satellite.emulation import emulation_scenario
from sim_core.simulate import simulate


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def timed(fn, repeats: int) -> list[float]:
    out = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        out.append(time.perf_counter() - start)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=4.0, help="measuring window per figure (s)")
    parser.add_argument("--rate", type=float, default=30.0, help="requested render rate (Hz)")
    parser.add_argument("--browser", action="store_true", help="also measure with chromium connected")
    args = parser.parse_args()

    scenario = emulation_scenario({"satellite": {"preset": "cubesat_3u"}, "vehicle": "os4"}, controller="pd")
    result = simulate(scenario)  # compile outside the timings
    print(f"run: {scenario.duration_s:g} s lab flight, {len(result.time_s)} rows")

    sim_alone = statistics.median(timed(lambda: simulate(scenario), 10))

    view = LiveView(port=free_port(), rate_hz=args.rate)
    view.start()
    try:
        publish = timed(lambda: view.publish("bench", result), 20)
        print(f"publish(): p50 {1e3 * statistics.median(publish):.2f} ms, "
              f"p95 {1e3 * sorted(publish)[int(0.95 * len(publish))]:.2f} ms")
        view.publish("bench", result)
        time.sleep(args.seconds)
        print(f"render rate, no client: {view.frame_rate_hz:.1f} frames/s (asked {args.rate:g})")
        sim_playing = statistics.median(timed(lambda: simulate(scenario), 10))
        print(f"simulate() p50: {1e3 * sim_alone:.1f} ms alone, {1e3 * sim_playing:.1f} ms while the view plays "
              f"({sim_playing / sim_alone:.2f}x)")
        if args.browser:
            from playwright.sync_api import sync_playwright

            with sync_playwright() as p:
                browser = p.chromium.launch(executable_path="/usr/bin/chromium", headless=True,
                                            args=["--no-sandbox", "--disable-gpu"])
                page = browser.new_page()
                page.goto(view.url)
                page.wait_for_selector("text=Connected", timeout=30_000)
                view.restart()
                time.sleep(args.seconds)
                print(f"render rate, chromium connected: {view.frame_rate_hz:.1f} frames/s")
                browser.close()
    finally:
        view.stop()


if __name__ == "__main__":
    main()
