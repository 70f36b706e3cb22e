"""The viser live view on its own: runs published or streamed move the quadrotor frame along their
positions (read back from the scene handles), and the replay controls (called directly and through
the GUI handles, as a click would) do what they say."""
from __future__ import annotations

import re
import socket
import threading
import time
import urllib.request

import numpy as np
import pytest

from server.live_view import (ROTOR_DIRECTIONS, ROTOR_LAYOUT, SPEED_MAX, SPEED_MIN, STATUS_PERIOD_S, LiveView,
                              camera_pose)
from server.live_view.scene import CAMERA_FOV_DEG
from sim_core import quaternion
from sim_core.scenario import load_scenario
from sim_core.simulate import simulate


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def run():
    """A PD flight from the origin to a hover point: the position changes over the whole run."""
    scenario = load_scenario({
        "name": "pd to hover point", "controller": {"type": "pd"},
        "reference": {"type": "hover", "position_m": [1.0, -0.5, 1.5], "yaw_rad": 0.6},
        "duration_s": 4.0,
    })
    return simulate(scenario, record_every=10)


@pytest.fixture()
def view():
    v = LiveView(host="127.0.0.1", port=free_port(), autoplay=False)
    v.start()
    yield v
    v.stop()


def expected_position(result, t: float) -> np.ndarray:
    return np.array([np.interp(t, result.time_s, result.states[:, k]) for k in range(3)])


def test_published_run_moves_the_quad_frame_along_its_positions(view, run):
    view.publish("r1", run)
    assert view.selected_run_id == "r1" and view.playing
    view.advance(0.0)
    np.testing.assert_allclose(view.quad_handle.position, run.states[0, 0:3], atol=1e-9)
    seen = []
    for _ in range(30):
        view.advance(0.15)
        t = view.playback_time_s
        seen.append(view.quad_handle.position.copy())
        np.testing.assert_allclose(view.quad_handle.position, expected_position(run, t), atol=1e-6)
        # The attitude shown is the run's attitude (nearest rows bracket it).
        assert abs(np.linalg.norm(view.quad_handle.wxyz) - 1.0) < 1e-9
    # It played to the end (4 s at 1x in 30 x 0.15 s = 4.5 s of wall time) and stopped there.
    assert view.playback_time_s == pytest.approx(run.time_s[-1])
    assert not view.playing
    np.testing.assert_allclose(seen[-1], run.states[-1, 0:3], atol=1e-9)
    # The frame really travelled: from the origin to the hover point.
    assert np.linalg.norm(seen[-1] - seen[0]) > 1.0
    np.testing.assert_allclose(view.quad_handle.wxyz, run.states[-1, 6:10] / np.linalg.norm(run.states[-1, 6:10]),
                               atol=1e-9)


def test_streamed_run_shows_its_newest_row_then_replays(view, run):
    rows = len(run.time_s)
    chunks = np.array_split(np.arange(rows), 8)
    for chunk in chunks:
        view.stream("live", run.time_s[chunk], run.states[chunk], reference=run.reference[chunk],
                    scenario=run.scenario)
        view.advance(1 / 30)
        # While it computes, the view follows the newest row.
        np.testing.assert_allclose(view.quad_handle.position, run.states[chunk[-1], 0:3], atol=1e-9)
        assert view.playback_time_s == pytest.approx(run.time_s[chunk[-1]])
    view.finish("live")
    view.advance(0.5)
    assert not view.playing and view.playback_time_s == pytest.approx(run.time_s[-1])
    view.restart()
    view.advance(0.0)
    np.testing.assert_allclose(view.quad_handle.position, run.states[0, 0:3], atol=1e-9)
    view.advance(1.0)
    np.testing.assert_allclose(view.quad_handle.position, expected_position(run, 1.0), atol=1e-6)


def test_replay_controls_through_the_gui_handles(view, run):
    handles = view._handles
    view.publish("a", run)
    view.publish("b", run, label="second run")
    assert view.selected_run_id == "b"
    view.advance(1.0)
    assert view.playback_time_s == pytest.approx(1.0)

    handles["pause"].value = True          # a click: viser calls on_click synchronously
    assert not view.playing
    view.advance(1.0)
    assert view.playback_time_s == pytest.approx(1.0)
    held = view.quad_handle.position.copy()
    view.advance(0.5)
    np.testing.assert_array_equal(view.quad_handle.position, held)

    handles["speed"].value = 2.0
    assert view.speed == 2.0
    handles["play"].value = True
    view.advance(0.5)
    assert view.playback_time_s == pytest.approx(2.0)

    handles["restart"].value = True
    assert view.playing and view.playback_time_s == pytest.approx(0.0)
    view.advance(0.25)
    assert view.playback_time_s == pytest.approx(0.5)
    np.testing.assert_allclose(view.quad_handle.position, expected_position(run, 0.5), atol=1e-6)

    # Which run: the dropdown lists both by name and arrival time; choosing the first plays it from its start.
    view.advance(0.0)
    options = handles["run"].options
    assert len(options) == 2
    assert options[0].startswith(f"{run.scenario.name} · ") and options[1].startswith("second run · ")
    handles["run"].value = options[0]
    assert view.selected_run_id == "a" and view.playback_time_s == pytest.approx(0.0) and view.playing

    # Speed is limited to 0.25x .. 10x.
    view.set_speed(100.0)
    assert view.speed == SPEED_MAX
    view.set_speed(0.0)
    assert view.speed == SPEED_MIN
    view.advance(0.0)
    assert handles["speed"].value == SPEED_MIN  # the slider shows the speed set from Python
    with pytest.raises(KeyError):
        view.select("no such run")


def test_rotors_turn_in_their_own_directions(view, run):
    view.publish("r", run)
    view.advance(0.0)
    before = [r.wxyz.copy() for r in view._handles["rotors"]]
    view.advance(0.1)
    after = [r.wxyz.copy() for r in view._handles["rotors"]]
    # Each rotor frame turns about body z; 1 and 3 clockwise seen from above, 2 and 4 the other way.
    angles = [2 * np.arctan2(a[3], a[0]) - 2 * np.arctan2(b[3], b[0]) for a, b in zip(after, before)]
    angles = [(x + np.pi) % (2 * np.pi) - np.pi for x in angles]
    assert angles[0] < 0 and angles[2] < 0 and angles[1] > 0 and angles[3] > 0
    view.pause()
    still = [r.wxyz.copy() for r in view._handles["rotors"]]
    view.advance(0.1)
    for a, b in zip(still, view._handles["rotors"]):
        np.testing.assert_array_equal(a, b.wxyz)


def test_port_moves_when_busy_and_the_page_is_served(run):
    with socket.socket() as blocker:
        blocker.bind(("127.0.0.1", 0))
        blocker.listen()
        busy = blocker.getsockname()[1]
        view = LiveView(host="127.0.0.1", port=busy, autoplay=False)
        view.start()
        try:
            assert view.port != busy
            assert view.url == f"http://127.0.0.1:{view.port}/"
            with urllib.request.urlopen(view.url, timeout=10) as response:
                assert response.status == 200 and b"<html" in response.read().lower()
        finally:
            view.stop()


def test_playback_thread_plays_while_runs_are_published_from_other_threads(run):
    view = LiveView(host="127.0.0.1", port=free_port(), rate_hz=60.0)
    view.start()
    try:
        errors = []

        def publisher(k: int) -> None:
            try:
                for j in range(5):
                    view.publish(f"t{k}-{j}", run)
                    view.set_speed(SPEED_MAX)
            except Exception as exc:  # pragma: no cover - the assertion below reports it
                errors.append(exc)

        threads = [threading.Thread(target=publisher, args=(k,)) for k in range(3)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        assert not errors
        assert len(view.run_ids()) == 15
        # At 10x a 4 s run takes 0.4 s of wall time; wait (generously) for the thread to finish it.
        deadline = time.monotonic() + 30
        while view.playing and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not view.playing
        time.sleep(0.2)  # a frame or two after the end
        np.testing.assert_allclose(view.quad_handle.position, run.states[-1, 0:3], atol=1e-9)
        assert view.frames_rendered > 5
    finally:
        view.stop()


def test_satellite_group_holds_the_attitude_and_follows_the_lvlh_track(view):
    from sim_core.satellite.emulation import emulation_scenario

    scenario = emulation_scenario({"satellite": {"preset": "cubesat_3u", "duration_s": 1500.0,
                                                 "attitude": {"yaw_deg": 30.0}}, "vehicle": "os4"}, controller="pd")
    result = simulate(scenario, record_every=20)
    view.publish("sat", result)
    view.set_speed(10.0)
    sm = scenario.reference.similarity()
    sat = scenario.reference.satellite
    body = view.satellite_handle
    view.advance(0.0)
    assert view._handles["sat_root"].visible
    for _ in range(6):
        view.advance(0.5)
        t_orbit = view.playback_time_s / sm.time_scale
        r, _, _ = sat.maneuver.kinematics(np.array([t_orbit]), sat.mean_motion_rad_s, sat.maneuver_duration_s)
        # The satellite body sits on its own LVLH track (drawn × λ_L) ...
        np.testing.assert_allclose(body.position, r[0] * sm.length_scale, atol=2e-3 * np.abs(r).max() * sm.length_scale)
        # ... holding the attitude of the spec (body -> LVLH), whatever the time.
        held = sat.rotation_body_to_lvlh()
        np.testing.assert_allclose(quaternion.to_rotation_matrix(body.wxyz), held, atol=1e-9)
        # The quadrotor's mapped-back marker is the flown lab position mapped to LVLH.
        mapped = sm.position_to_orbit(view.quad_handle.position) * sm.length_scale
        np.testing.assert_allclose(view._handles["sat_quad"].position, mapped, atol=1e-9)
    assert view.playback_time_s == pytest.approx(0.5 * scenario.duration_s)  # 6 × 0.5 s × 10


def test_a_plain_run_hides_the_satellite_group(view, run):
    view.publish("plain", run)
    view.advance(0.1)
    assert not view._handles["sat_root"].visible


def test_a_run_streamed_from_another_thread_plays_live_then_replays(run):
    from sim_core.satellite.emulation import emulation_scenario

    scenario = emulation_scenario({"satellite": {"preset": "cubesat_3u"}, "lab": {"flight_time_budget_s": 20.0},
                                   "vehicle": "os4"}, controller="pd")
    result = simulate(scenario, record_every=20)
    view = LiveView(host="127.0.0.1", port=free_port(), rate_hz=60.0)
    view.start()
    try:
        chunks = np.array_split(np.arange(len(result.time_s)), 10)
        seen = []

        def feeder() -> None:
            for chunk in chunks:
                view.stream("s", result.time_s[chunk], result.states[chunk], reference=result.reference[chunk],
                            scenario=scenario, label="streamed")
                time.sleep(0.1)
                seen.append(view.quad_handle.position.copy())

        thread = threading.Thread(target=feeder)
        thread.start()
        thread.join()
        # While streaming, the renderer showed rows of the run (never anything else) ...
        rows = result.states[:, 0:3]
        for p in seen:
            assert np.min(np.linalg.norm(rows - p, axis=1)) < 1e-9
        # ... moving along it, and the satellite group came with the scenario.
        assert np.linalg.norm(seen[-1] - seen[0]) > 0.5
        assert view._handles["sat_root"].visible
        view.finish("s")
        view.set_speed(SPEED_MAX)
        view.restart()
        deadline = time.monotonic() + 30
        while view.playing and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(0.1)
        np.testing.assert_allclose(view.quad_handle.position, rows[-1], atol=1e-9)
        assert view.playback_time_s == pytest.approx(result.time_s[-1])
    finally:
        view.stop()


def test_rotor_layout_is_the_mixers(run):
    """The drawn rotors sit and spin where the mixer says: their thrusts and drag torques give U."""
    from sim_core.mixer import rotor_speeds_to_inputs

    vehicle = run.scenario.nominal_vehicle
    omega = np.array([300.0, 410.0, 520.0, 630.0])
    thrust = vehicle.thrust_coefficient * omega**2
    positions = ROTOR_LAYOUT * vehicle.arm_length_m
    torque = np.cross(positions, np.column_stack([np.zeros(4), np.zeros(4), thrust])).sum(axis=0)
    # A rotor spinning about +z (ROTOR_DIRECTIONS = +1) drags the body the other way (-z).
    yaw = -(ROTOR_DIRECTIONS * vehicle.drag_coefficient * omega**2).sum()
    np.testing.assert_allclose([thrust.sum(), torque[0], torque[1], yaw], rotor_speeds_to_inputs(omega, vehicle),
                               rtol=1e-12)


def inside_view(position, look_at, points, half_angle_deg=25.0) -> bool:
    axis = (look_at - position) / np.linalg.norm(look_at - position)
    rays = points - position
    cos = rays @ axis / np.linalg.norm(rays, axis=1)
    return bool(np.all(cos >= np.cos(np.radians(half_angle_deg))))


def test_camera_frames_the_flight_volume_and_the_vehicle(view, run):
    hex_id = "0123456789abcdef0123456789abcdef"
    view.publish(hex_id, run)
    view.advance(0.0)
    position, look_at = view.camera_pose
    lo, hi = np.array([-0.5, -1.0, 0.0]), np.array([1.5, 0.5, 2.0])  # the box around this flight
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    track_lo, track_hi = run.states[:, 0:3].min(axis=0), run.states[:, 0:3].max(axis=0)
    assert np.all(look_at >= track_lo - 0.6) and np.all(look_at <= track_hi + 0.6)
    assert inside_view(position, look_at, np.vstack([corners, run.states[[0, -1], 0:3]]))
    # Close enough that the frame is no speck: the volume fills a good part of the view.
    assert np.linalg.norm(position - look_at) < 4 * np.linalg.norm(hi - lo)
    # A client connecting later gets the same framing; the run list names the run, no hex id.
    assert np.allclose(view._server.initial_camera.look_at, look_at)
    options = view._handles["run"].options
    assert options == (f"{run.scenario.name} · {options[0].split(' · ')[-1]}",)
    assert hex_id not in options[0] and hex_id[:8] not in view._handles["status"].content


def test_camera_pose_fits_any_box():
    for lo, hi in (([-2, -2, 0], [2, 2, 3]), ([0, 0, 0], [10, 1, 1]), ([-0.2, -0.2, 0], [0.2, 0.2, 0.4])):
        lo, hi = np.array(lo, float), np.array(hi, float)
        position, look_at = camera_pose(lo, hi)
        corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        assert inside_view(position, look_at, corners)
        np.testing.assert_allclose(look_at, (lo + hi) / 2)


def test_satellite_group_sits_left_of_the_lab_clear_of_the_panel(view):
    from sim_core.satellite.emulation import emulation_scenario

    scenario = emulation_scenario({"satellite": {"preset": "cubesat_3u"}, "lab": {"flight_time_budget_s": 20.0},
                                   "vehicle": "os4"}, controller="pd")
    result = simulate(scenario, record_every=50)
    view.publish("sat-left", result)
    view.advance(0.0)
    lab = scenario.reference.lab
    sm = scenario.reference.similarity()
    sat = scenario.reference.satellite
    r, _, _ = sat.maneuver.kinematics(np.linspace(0, sat.maneuver_duration_s, 200), sat.mean_motion_rad_s,
                                      sat.maneuver_duration_s)
    drawn = view._handles["sat_root"].position + (r * sm.length_scale) @ np.asarray(sm.lab_from_lvlh).T
    assert drawn[:, 0].max() < lab.volume_min_m[0]  # wholly on the lab's -x side
    # "Frame the flight" shows both groups whole: the lab's corners and the satellite's track in view.
    position, look_at = view.camera_pose
    lo, hi = np.asarray(lab.volume_min_m), np.asarray(lab.volume_max_m)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    assert inside_view(position, look_at, np.vstack([corners, drawn]))
    assert view._server.initial_camera.fov == pytest.approx(np.radians(CAMERA_FOV_DEG))


def test_following_moves_in_until_the_quadrotor_is_big(view, run):
    """Follow the quadrotor: at most FOLLOW_DISTANCE_ARMS arm lengths away, so at an 800 px tall
    view and the scene's field of view the quadrotor (tip to tip) spans at least 80 px."""
    view.publish("follow", run)
    view.advance(0.0)
    framed, _ = view.camera_pose
    view.set_follow_vehicle(True)
    view.advance(0.05)
    position, look_at = view.camera_pose
    arm = view._handles["arm_length"]
    distance = float(np.linalg.norm(position - look_at))
    span_px = 2 * arm / (2 * distance * np.tan(np.radians(CAMERA_FOV_DEG / 2))) * 800
    assert span_px >= 80, span_px
    assert distance < float(np.linalg.norm(framed - look_at))


def test_a_name_that_ends_with_its_time_gets_no_second_one(run):
    from server.live_view.playback import track_of_result

    assert track_of_result("a", run, label="cubesat_3u circumnavigation · Integral LQR · 17:02:48").title \
        == "cubesat_3u circumnavigation · Integral LQR · 17:02:48"
    title = track_of_result("b", run, label="live view test").title
    assert title.startswith("live view test · ") and len(title.split(" · ")[-1]) == 8


@pytest.fixture(scope="module")
def formation_members():
    """The inspection formation (a station-keeping target, a chaser circumnavigating it) flown as
    one batch on one shared map, squeezed into a 6 s lab flight."""
    import json
    from pathlib import Path

    from sim_core.satellite.formation import fly_formation
    from sim_core.satellite.request import MappingRequest

    data = json.loads((Path(__file__).parents[1] / "examples/satellite/formation_inspection.json").read_text())
    data["lab"]["flight_time_budget_s"] = 6.0
    return fly_formation(MappingRequest.model_validate(data), record_every=20).runs


def test_a_formation_plays_one_quadrotor_per_member_together(view, formation_members):
    target, chaser = formation_members
    view.publish_formation("form-1", [("m1", target), ("m2", chaser)], "inspection pair")
    view.advance(0.0)
    # One entry in the run list for the whole formation, selected; one quadrotor per member.
    options = view._handles["run"].options
    assert len(options) == 1 and options[0].startswith("inspection pair · ")
    assert view.selected_run_id == "form-1"
    quads = view.member_quad_handles
    assert len(quads) == 2 and quads[0] is view.quad_handle
    member = view._handles["members"][0]
    assert member["quad"].visible and member["trail"].visible and member["reference"].visible
    view.set_speed(5.0)
    for _ in range(5):
        view.advance(0.4)
        t = view.playback_time_s
        # Each quadrotor is at its own member's flown position at the one playback time ...
        for quad, result in zip(view.member_quad_handles, formation_members):
            np.testing.assert_allclose(quad.position, expected_position(result, t), atol=1e-6)
        # ... and each satellite body on its own LVLH track (× λ_L), around the one target.
        for handles, result in ((view._handles, target), (member, chaser)):
            ref = result.scenario.reference
            sm, sat = ref.similarity(), ref.satellite
            r, _, _ = sat.maneuver.kinematics(np.array([t / sm.time_scale]), sat.mean_motion_rad_s,
                                              sat.maneuver_duration_s)
            np.testing.assert_allclose(handles["sat_body"].position, r[0] * sm.length_scale,
                                       atol=2e-3 * max(np.abs(r).max(), 1.0) * sm.length_scale)
    # The two quadrotors really fly apart (a station-keeper and a circumnavigator).
    assert np.linalg.norm(quads[0].position - quads[1].position) > 0.05
    # Paused, each member's trail ends where its quadrotor is.
    view.pause()
    view.seek(0.5 * view.playback_time_s)
    view.advance(0.0)
    trail = np.asarray(member["trail"].points)
    np.testing.assert_allclose(trail[-1, 1], quads[1].position, atol=1e-5)
    time.sleep(STATUS_PERIOD_S)  # the status is re-sent at most this often
    view.advance(0.0)
    status = view._handles["status"].content
    assert "formation of 2 quadrotors" in status
    # The status says where each quadrotor is, one line per member.
    for k, quad in enumerate(quads, start=1):
        shown = re.search(rf"member {k}: p = \(([-+0-9.]+), ([-+0-9.]+), ([-+0-9.]+)\) m", status)
        np.testing.assert_allclose([float(x) for x in shown.groups()], quad.position, atol=6e-4)

    # A single run afterwards shows one quadrotor again: the member's objects are hidden.
    view.publish("single", target)
    view.advance(0.0)
    assert len(view.member_quad_handles) == 1
    assert not member["quad"].visible and not member["trail"].visible and not member["sat_body"].visible


def test_members_published_with_member_labels_are_grouped(view, formation_members):
    target, chaser = formation_members
    view.publish("a", target, label="docking/member 1")
    view.publish("b", chaser, label="docking/member 2")
    view.advance(0.0)
    options = view._handles["run"].options
    assert len(options) == 1 and options[0].startswith("docking · "), options
    assert len(view.member_quad_handles) == 2
    view.advance(1.0)
    for quad, result in zip(view.member_quad_handles, formation_members):
        np.testing.assert_allclose(quad.position, expected_position(result, view.playback_time_s), atol=1e-6)
    # A second formation of the same name is a new entry, not a third member of the first.
    view.publish("c", target, label="docking/member 1")
    view.publish("d", chaser, label="docking/member 2")
    assert len(view.run_ids()) == 2
