"""Browser tests: a real ``quadsat serve`` on ephemeral loopback ports, driven by Debian's chromium
through Playwright (never a Playwright browser download; ``scripts/test.sh`` installs chromium).

Fixtures
--------
server
    One ``quadsat serve`` for the session (its own data directory, API and viser ports picked free,
    one batch worker), waited for on ``/api/health``; its log is printed if it fails.
browser
    Headless chromium with the flags the sandboxed CI needs.
page
    A fresh page per test; JavaScript errors on the page fail the test.
open_form
    Loads the form page and waits for its first mapping preview.
"""
from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path

import pytest

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
                 "--no-first-run", "--disable-sync"]
REPO = Path(__file__).resolve().parents[2]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Server:
    """A running ``quadsat serve``: its base URL and a small JSON client for test set-up."""

    def __init__(self, url: str, process: subprocess.Popen, log: Path) -> None:
        self.url = url
        self.process = process
        self.log = log

    def get(self, path: str):
        with urllib.request.urlopen(self.url + path, timeout=30) as r:
            return json.loads(r.read())

    def post(self, path: str, body) -> tuple[int, dict]:
        req = urllib.request.Request(self.url + path, data=json.dumps(body).encode(), method="POST",
                                     headers={"Content-Type": "application/json"})
        try:
            with urllib.request.urlopen(req, timeout=120) as r:
                return r.status, json.loads(r.read())
        except urllib.error.HTTPError as exc:
            return exc.code, json.loads(exc.read() or b"{}")

    def log_text(self) -> str:
        return self.log.read_text(errors="replace") if self.log.exists() else ""


@pytest.fixture(scope="session")
def server(tmp_path_factory):
    data = tmp_path_factory.mktemp("quadsat-data")
    port, viser_port = free_port(), free_port()
    env = {**os.environ, "QUADSAT_HOST": "127.0.0.1", "QUADSAT_PORT": str(port),
           "QUADSAT_VISER_PORT": str(viser_port), "QUADSAT_DATA_DIR": str(data), "QUADSAT_WORKERS": "1",
           "QUADSAT_LIVE_VIEW": "true"}
    env.pop("QUADSAT_API_TOKEN", None)
    entry = shutil.which("quadsat")
    command = [entry, "serve"] if entry else [sys.executable, "-m", "server.cli", "serve"]
    log = data / "serve.log"
    with open(log, "wb") as out:
        process = subprocess.Popen(command, cwd=REPO, env=env, stdout=out, stderr=subprocess.STDOUT)
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 120
    while True:
        if process.poll() is not None:
            raise RuntimeError(f"quadsat serve exited with {process.returncode}:\n{log.read_text(errors='replace')}")
        try:
            with urllib.request.urlopen(url + "/api/health", timeout=2) as r:
                if r.status == 200:
                    break
        except (urllib.error.URLError, ConnectionError, TimeoutError):
            pass
        if time.monotonic() > deadline:
            process.kill()
            raise RuntimeError(f"quadsat serve did not answer /api/health in 120 s:\n{log.read_text(errors='replace')}")
        time.sleep(0.25)
    yield Server(url, process, log)
    process.terminate()
    try:
        process.wait(timeout=20)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait(timeout=10)


@pytest.fixture(scope="session")
def browser():
    if not Path(CHROMIUM).exists():
        raise RuntimeError(f"{CHROMIUM} is missing: install Debian's chromium (apt-get install -y chromium); "
                           "scripts/test.sh does this")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)
        yield b
        b.close()


@pytest.fixture()
def page(browser, server):
    context = browser.new_context(viewport={"width": 1440, "height": 1000}, accept_downloads=True)
    p = context.new_page()
    errors: list[str] = []
    p.on("pageerror", lambda exc: errors.append(str(exc)))
    p.set_default_timeout(60_000)
    yield p
    context.close()
    assert not errors, f"JavaScript errors on the page: {errors}"


@pytest.fixture()
def open_form(server):
    """``open_form(page)``: load the form page and wait for it and its first mapping preview."""

    def load(page):
        page.goto(server.url + "/")
        page.wait_for_selector("body[data-ready=true]")
        page.wait_for_selector("#mapping[data-state=ready]")
        return page

    return load
