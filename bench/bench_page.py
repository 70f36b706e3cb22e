"""Start-up of the web page: time to a complete form and to the first mapping preview, in headless
Debian chromium against a real ``quadsat serve``. Prints figures and ratios; asserts nothing
(machines are shared and noisy).

    python bench/bench_page.py [--loads 7] [--baseline main] [--url http://127.0.0.1:8000]

Each load is a fresh browser context (no cache, no stored form). It reads the page's own
``performance.mark`` points (``quadsat:boot``, ``fetched``, ``built``, ``mapping-answered``,
``preview``) and the resource timings, and prints the medians:

- **form complete**: navigation start to ``built`` (every field built and filled: what the user can
  edit), and to ``preview`` (the mapping preview drawn);
- where it goes: module scripts loaded, boot → presets + schema fetched, the form built, the first
  ``POST /api/mapping`` (server time), drawing the preview.

With ``--baseline REV`` (default ``main``) the same loads are made with the page files of ``REV``
(``git show REV:web/...``, served by intercepting the static requests; the API is the same
server), interleaved with the current page's, and the ratio baseline / current is printed.
A revision without the marks is timed to ``body[data-ready]`` and the first ``#mapping[data-state=ready]``.
"""
from __future__ import annotations

import argparse
import mimetypes
import os
import shutil
import socket
import statistics
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
                 "--no-first-run", "--disable-sync"]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_server(data: Path) -> tuple[str, subprocess.Popen]:
    port, viser = free_port(), free_port()
    env = {**os.environ, "QUADSAT_HOST": "127.0.0.1", "QUADSAT_PORT": str(port), "QUADSAT_VISER_PORT": str(viser),
           "QUADSAT_DATA_DIR": str(data), "QUADSAT_WORKERS": "1", "PYTHONPATH": str(REPO)}
    process = subprocess.Popen([sys.executable, "-m", "server.cli", "serve"], cwd=REPO, env=env,
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 180
    while time.monotonic() < deadline:
        try:
            with urllib.request.urlopen(url + "/api/health", timeout=2):
                return url, process
        except OSError:
            time.sleep(0.25)
    process.kill()
    raise RuntimeError("quadsat serve did not start")


def baseline_files(rev: str) -> dict[str, bytes]:
    """``{path under web/: bytes}`` of revision ``rev``."""
    names = subprocess.run(["git", "ls-tree", "-r", "--name-only", rev, "web/"], cwd=REPO, check=True,
                           capture_output=True, text=True).stdout.split()
    return {n[len("web/"):]: subprocess.run(["git", "show", f"{rev}:{n}"], cwd=REPO, check=True, capture_output=True).stdout
            for n in names if not n.startswith("web/vendor/")}


MEASURE = """() => {
  const marks = Object.fromEntries(performance.getEntriesByType('mark').map(m => [m.name.replace('quadsat:', ''), m.startTime]));
  const res = performance.getEntriesByType('resource').map(r => [new URL(r.name).pathname, r.startTime, r.responseEnd]);
  return { marks, res, readyAt: window.__readyAt, previewAt: window.__previewAt };
}"""

# Timestamps for a page without marks: when body[data-ready] and the first ready preview appear.
OBSERVE = """(() => {
  const look = () => {
    if (!window.__readyAt && document.body && document.body.dataset.ready === 'true') window.__readyAt = performance.now();
    const m = document.querySelector('#mapping');
    if (!window.__previewAt && m && m.dataset.state === 'ready') window.__previewAt = performance.now();
  };
  new MutationObserver(look).observe(document, { subtree: true, attributes: true, childList: true });
})();"""


def load_once(browser, url: str, files: dict[str, bytes] | None) -> dict[str, float]:
    context = browser.new_context(viewport={"width": 1440, "height": 900})
    context.add_init_script(OBSERVE)
    page = context.new_page()
    if files is not None:
        def serve(route):
            path = route.request.url.split(url, 1)[1].split("?")[0].lstrip("/") or "index.html"
            if path in files:
                kind = mimetypes.guess_type(path)[0] or "application/octet-stream"
                route.fulfill(status=200, body=files[path], content_type=kind)
            else:
                route.continue_()
        page.route(f"{url}/**", serve)
    page.goto(url + "/")
    page.wait_for_selector("body[data-ready=true]", timeout=60_000)
    page.wait_for_selector("#mapping[data-state=ready]", timeout=60_000)
    page.wait_for_timeout(50)
    d = page.evaluate(MEASURE)
    context.close()
    m = d["marks"]
    scripts = [end for path, _, end in d["res"] if path.startswith("/js/")]
    mapping = [(start, end) for path, start, end in d["res"] if path == "/api/mapping"]
    out = {"form complete": m.get("built", d["readyAt"]), "preview drawn": m.get("preview", d["previewAt"]),
           "modules loaded": max(scripts) if scripts else float("nan")}
    if "built" in m:
        out["boot -> presets + schema"] = m["fetched"] - m["boot"]
        out["form built"] = m["built"] - m["fetched"]
        out["first POST /api/mapping"] = mapping[0][1] - mapping[0][0] if mapping else float("nan")
        out["preview drawn after the answer"] = m["preview"] - m["mapping-answered"]
    return out


def median_table(samples: list[dict[str, float]]) -> dict[str, float]:
    keys = samples[0].keys()
    return {k: statistics.median(s[k] for s in samples) for k in keys}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--loads", type=int, default=7, help="page loads per variant (default 7)")
    parser.add_argument("--baseline", default="main", help="git revision whose web/ is the baseline ('' for none)")
    parser.add_argument("--url", default=None, help="a running server (default: start one)")
    args = parser.parse_args()

    from playwright.sync_api import sync_playwright

    tmp = Path(tempfile.mkdtemp(prefix="bench-page-"))
    process = None
    try:
        url = args.url
        if url is None:
            url, process = start_server(tmp)
        files = baseline_files(args.baseline) if args.baseline else None
        current: list[dict[str, float]] = []
        base: list[dict[str, float]] = []
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)
            load_once(browser, url, None)  # warm the server (first mapping, imports)
            for _ in range(args.loads):
                current.append(load_once(browser, url, None))
                if files is not None:
                    base.append(load_once(browser, url, files))
            browser.close()
        now = median_table(current)
        print(f"page start-up, median of {args.loads} loads (ms from navigation start), this tree:")
        for k, v in now.items():
            print(f"  {k:34s} {v:8.0f}")
        if base:
            then = median_table(base)
            print(f"baseline {args.baseline} (same server, loads interleaved):")
            for k in ("modules loaded", "form complete", "preview drawn"):
                print(f"  {k:34s} {then[k]:8.0f}   ratio baseline/this {then[k] / now[k]:.2f}")
        try:
            print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
        except OSError:
            pass
    finally:
        if process is not None:
            process.terminate()
            process.wait(timeout=20)
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
