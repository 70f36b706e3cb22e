"""The viser live view of a real ``quadsat serve`` in chromium: the page links it, its canvas renders
the scene of the run just published (the reference and trail colours are on screen), and its
replay controls act on the playback."""
from __future__ import annotations

import time

import numpy as np
from PIL import Image

from server.live_view import REFERENCE_COLOR, SATELLITE_TRACK_COLOR, TRAIL_COLOR


def emulation_scenario(server) -> dict:
    """A quick emulation (20 s lab flight) built like the page builds it: through the mapping."""
    request = {"satellite": {"preset": "cubesat_3u"}, "lab": {"flight_time_budget_s": 20.0}, "vehicle": "os4"}
    status, mapping = server.post("/api/mapping", request)
    assert status == 200, mapping
    trajectory = mapping["trajectory"]
    return {
        "name": "live view test", "vehicle": {"preset": "os4"},
        "controller": {"type": "pd", "tilt_max_deg": 10.0},
        "reference": {"type": "satellite", "satellite": {"preset": "cubesat_3u"}, "lab": {"flight_time_budget_s": 20.0}},
        "initial_state": {"position_m": trajectory["position_m"][0], "velocity_m_s": trajectory["velocity_m_s"][0]},
        "duration_s": mapping["lab"]["duration_s"],
    }


def colour_share(image: Image.Image, rgb, tolerance=40) -> float:
    pixels = np.asarray(image.convert("RGB"), dtype=int)
    close = np.all(np.abs(pixels - np.array(rgb)) <= tolerance, axis=-1)
    return float(close.mean())


def sized_canvas(page):
    """viser makes two canvases, a 0×0 overlay first: wait for the one with a size."""
    page.wait_for_function(
        "() => [...document.querySelectorAll('canvas')].some(c => c.width > 100 && c.height > 100)", timeout=60_000)
    for c in page.locator("canvas").all():
        box = c.bounding_box()
        if box and box["width"] > 100 and box["height"] > 100:
            return c
    raise AssertionError("no sized canvas")


def test_live_view_renders_the_published_run_and_its_controls_work(page, open_form, browser, server, tmp_path):
    live = server.get("/api/live")
    assert live["enabled"] and live["url"].startswith("http://127.0.0.1:")
    status, run = server.post("/api/runs", emulation_scenario(server))
    assert status == 201, run

    # The form page links the live view and can embed it.
    open_form(page)
    page.click("button[data-tab=live]")
    page.wait_for_selector("#tab-live[data-state=enabled]")
    assert page.get_attribute("#live-open", "href") == live["url"]
    assert page.get_attribute("#live-link", "href") == live["url"]
    page.click("#live-embed")
    assert page.get_attribute("#live-frame", "src") == live["url"]
    page.click("#live-embed")  # close it again: two software-rendered viewers would slow each other
    assert page.locator("#live-frame").count() == 0

    viewer = page.context.new_page()
    viewer.set_viewport_size({"width": 1280, "height": 800})
    viewer.goto(live["url"])
    canvas = sized_canvas(viewer)
    # The client connects ~1.5 s after load and the scene fades in over ~2 s more.
    viewer.wait_for_selector("text=Connected", timeout=30_000)
    box = canvas.bounding_box()
    region = (int(box["x"]), int(box["y"]), int(box["x"] + box["width"]), int(box["y"] + box["height"]))
    deadline = time.monotonic() + 30
    while True:
        path = tmp_path / "live_view.png"
        viewer.screenshot(path=str(path))
        shot = Image.open(path).crop(region)
        shares = {name: colour_share(shot, rgb) for name, rgb in
                  (("reference", REFERENCE_COLOR), ("trail", TRAIL_COLOR), ("satellite", SATELLITE_TRACK_COLOR))}
        if all(v > 2e-4 for v in shares.values()) or time.monotonic() > deadline:
            break
        time.sleep(0.5)
    assert all(v > 2e-4 for v in shares.values()), f"scene not drawn: colour shares {shares}"
    # It is a rendered scene, not a blank canvas.
    assert np.asarray(shot.convert("L"), dtype=float).std() > 5

    # The GUI names the run (name and arrival time, no hex id), the legend is open, and the panel
    # has its own column: the scene's canvas ends where the panel begins.
    viewer.wait_for_selector("text=/live view test · [0-9]{2}:[0-9]{2}:[0-9]{2}/", state="attached")
    assert run["id"] not in viewer.inner_text("body") and run["id"][:8] not in viewer.inner_text("body")
    assert viewer.locator("text=/Blue: reference/").first.is_visible()
    panel = viewer.locator("text=Playback").first.bounding_box()
    assert box["x"] + box["width"] <= panel["x"] + 1, (box, panel)

    def shown_time() -> float:
        text = viewer.locator("text=/t = [0-9.]+ \\//").first.inner_text()
        return float(text.split("t = ")[1].split(" /")[0])

    viewer.get_by_role("button", name="Restart").click()
    viewer.wait_for_selector("text=/· playing ·/")
    assert shown_time() < 5.0  # back near the start of the 20 s flight
    viewer.get_by_role("button", name="Pause").click()
    viewer.wait_for_selector("text=/· paused ·/")
    held = shown_time()
    time.sleep(0.6)
    assert shown_time() == held
    viewer.get_by_role("button", name="Play").click()
    viewer.wait_for_selector("text=/· playing ·/")
    viewer.wait_for_function(f"() => /t = ([0-9.]+) \\//.exec(document.body.innerText) && Number(/t = ([0-9.]+) \\//.exec(document.body.innerText)[1]) > {held}")
    viewer.screenshot(path=str(tmp_path / "live_view_restarted.png"))
    viewer.close()


def dark_span_px(image: Image.Image, box: tuple[int, int, int, int]) -> int:
    """Width (px) of the near-black pixels (the quadrotor's hub, arms and blades) inside ``box``."""
    pixels = np.asarray(image.convert("RGB").crop(box), dtype=int)
    dark = np.all(pixels < 95, axis=-1) & (pixels.max(axis=-1) - pixels.min(axis=-1) < 30)
    cols = np.flatnonzero(dark.any(axis=0))
    return int(cols[-1] - cols[0] + 1) if cols.size else 0


def test_following_the_quadrotor_shows_it_large(page, server, tmp_path):
    """The issue's measurement: about 20 px at the default framing; followed, at least 80 px."""
    live = server.get("/api/live")
    status, run = server.post("/api/runs", {**emulation_scenario(server), "name": "follow test"})
    assert status == 201, run
    viewer = page.context.new_page()
    viewer.set_viewport_size({"width": 1280, "height": 800})
    viewer.goto(live["url"])
    canvas = sized_canvas(viewer)
    viewer.wait_for_selector("text=Connected", timeout=30_000)
    viewer.wait_for_selector("text=/follow test · [0-9]{2}:[0-9]{2}:[0-9]{2}/", state="attached", timeout=30_000)
    viewer.get_by_role("button", name="Pause").click()
    box = canvas.bounding_box()
    centre = (int(box["x"] + box["width"] / 2), int(box["y"] + box["height"] / 2))
    # Followed, the quadrotor sits at the centre of the view: look at the middle 600 × 400 px.
    region = (centre[0] - 300, centre[1] - 200, centre[0] + 300, centre[1] + 200)
    viewer.get_by_label("Follow the quadrotor").check()
    time.sleep(2.5)  # the camera moves in on the next frames, the client renders
    path = tmp_path / "live_view_followed.png"
    viewer.screenshot(path=str(path))
    span = dark_span_px(Image.open(path), region)
    assert span >= 80, span
    viewer.close()
