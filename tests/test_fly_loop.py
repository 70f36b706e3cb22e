"""The ground loop against the software vehicle over real MAVLink (pymavlink on loopback UDP).

Each test runs ``quadsat``'s software vehicle (the compiled simulator stepped in real time behind
PX4-like MAVLink) on a thread and the ground loop against it, both bounded in time. Timing figures
are printed (the issue's ≥ 45 Hz of 50 is measured by the CLI runs README quotes); the one timing check
is a loose one, half the asked rate, which only a loop that does not pace itself in real time fails.
"""
from __future__ import annotations

import contextlib
import json
import math
import socket
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from sim_core.flight import ground_loop
from sim_core.flight.ground_loop import GroundLoop, LoopSettings, build_plan
from sim_core.flight.mavlink import NedConvention
from sim_core.satellite.request import MappingRequest

ROOT = Path(__file__).resolve().parents[1]
V_BAR = json.loads((ROOT / "examples" / "satellite" / "v_bar_approach_6u.json").read_text())


def short_spec(**lab) -> dict:
    """The 6U V-bar approach at the example's time scale (30 s for 2840 s), closing 80 m in a 5 s lab flight."""
    spec = json.loads(json.dumps(V_BAR))
    spec["lab"]["time_scale"] = 30.0 / 2840.0
    spec["lab"].update(lab)
    spec["satellite"]["maneuver"].update(start_along_track_m=-100, end_along_track_m=-20)
    spec["satellite"]["duration_s"] = 473.0
    return spec


FAST = dict(takeoff_s=1.0, approach_s=2.0, settle_s=0.5, hold_s=0.3, probe_s=0.5, land_wait_s=3.0,
            connect_timeout_s=10.0, engage_timeout_s=10.0)


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def software_vehicle(spec: dict, link_delay_s: float = 0.0, limit_s: float = 60.0):
    """A :class:`SoftwareVehicle` serving a fresh loopback port on a thread; yields (vehicle, ground URL)."""
    from server.commands.vehicle_sim import vehicle_scenario
    from sim_core.flight.vehicle_sim import SoftwareVehicle

    port = free_port()
    scenario, home = vehicle_scenario(spec, "integral_lqr")
    vehicle = SoftwareVehicle(scenario, f"udpout:127.0.0.1:{port}", home_m=home, link_delay_s=link_delay_s)
    stop = threading.Event()
    summary: dict = {}
    thread = threading.Thread(target=lambda: summary.update(vehicle.run(stop=stop, duration_s=limit_s)), daemon=True)
    thread.start()
    try:
        yield vehicle, f"udpin:127.0.0.1:{port}"
    finally:
        stop.set()
        thread.join(10)
        vehicle.summary = summary


def fly(spec: dict, url: str, sleep=time.sleep, **settings) -> tuple[ground_loop.LoopPlan, ground_loop.LoopResult]:
    from sim_core.flight.mavlink_link import MavlinkLink

    plan = build_plan(MappingRequest.model_validate(spec), LoopSettings(**{**FAST, **settings}))
    link = MavlinkLink(url, rotor_speeds=True)
    try:
        result = GroundLoop(plan, link, sleep=sleep).run()
    finally:
        link.close()
    return plan, result


def event_time(result, prefix: str) -> float:
    return next(e["t_s"] for e in result.events if e["event"].startswith(prefix))


def test_loop_flies_the_emulation_like_the_simulator():
    """Flown in real time against the software vehicle: setpoints paced in real time, each received as sent, and the
    verdict of the simulated emulation with a final error of its size."""
    from sim_core.simulate import simulate

    spec = short_spec()
    with software_vehicle(spec) as (vehicle, url):
        plan, result = fly(spec, url)
    assert result.outcome == "complete", result.reason
    report = ground_loop.report(plan, result)
    link = report["link"]
    print("link", json.dumps(link))
    assert link["setpoint_rate_hz"] >= 25.0  # 50 Hz asked; 49.99 measured on a quiet machine (README)
    # every setpoint of the maneuver went over MAVLink: the vehicle's decoded ones include the loop's rows
    received = np.array([ref[0:3] for _, ref in vehicle.setpoints])
    sent = result.rows["setpoint_position_m"]
    nearest = np.min(np.linalg.norm(received[None, :, :] - sent[::25, None, :], axis=2), axis=1)
    assert np.all(nearest < 1e-5)  # float32 over the wire
    assert vehicle.land_commands, "the loop lands at the end"
    flown = report["emulation"]
    simulated = simulate(plan.scenario).metrics["emulation"]
    print("flown", flown["verdict"], flown["final_error_m"], flown["max_error_percent"],
          "simulated", simulated["verdict"], simulated["final_error_m"], simulated["max_error_percent"])
    assert flown["verdict"] == simulated["verdict"] == "faithful"
    assert flown["mode"] == "in_the_loop" and flown["lab_forces"] == "calibrate"
    assert flown["final_error_m"] <= 2.0 * max(simulated["final_error_m"], 1e-3)
    # the twin started where the loop's satellite did, and the law identified the vehicle's thrust scale
    assert flown["twin_error_percent"] <= plan.lab.fidelity_tolerance_percent
    assert flown["identified_thrust_scale"] == pytest.approx(1.0, abs=0.05)
    assert flown["samples"] == result.rows["time_s"].shape[0] > 0.5 * plan.duration_s * 50
    # the flown track is mapped back with the simulator's own code: recompute one figure from the rows
    sm = plan.scenario.reference.similarity()
    t_orbit = sm.time_to_orbit(result.rows["time_s"])
    sat = plan.scenario.reference.satellite
    planned, _, _ = sat.maneuver.kinematics(t_orbit, sat.mean_motion_rad_s, sat.maneuver_duration_s)
    error = np.linalg.norm(sm.position_to_orbit(result.rows["position_m"]) - planned, axis=1)
    assert flown["max_error_m"] == pytest.approx(float(error.max()), rel=1e-9)


def test_pose_loss_lands_and_says_why():
    """A vehicle that goes silent mid-maneuver: the loop sends LAND once the pose is older than the limit."""
    spec = short_spec()
    with software_vehicle(spec) as (vehicle, url):
        def sleep(dt: float) -> None:
            started = [e for e in loop_events if e["event"] == "emulation start"]
            if started and time.monotonic() > started[0]["t_s"] + 1.0 and not vehicle.mute:
                vehicle.mute = True
            time.sleep(dt)

        loop_events: list = []
        from sim_core.flight.mavlink_link import MavlinkLink

        plan = build_plan(MappingRequest.model_validate(spec), LoopSettings(**FAST))
        link = MavlinkLink(url, rotor_speeds=True)
        loop = GroundLoop(plan, link, sleep=sleep)
        loop_events = loop.events
        result = loop.run()
        link.close()
        time.sleep(0.3)
    assert result.outcome == "aborted" and result.abort_kind == "pose_lost", result.reason
    assert "pose lost" in result.reason and "0.25 s" in result.reason
    assert vehicle.land_commands, "the vehicle received LAND"
    silent = vehicle.last_sent_s
    print(f"LAND reached the vehicle {vehicle.land_commands[0] - silent:.3f} s after its last message "
          f"(limit on the pose age {plan.settings.max_pose_age_s} s)")
    assert vehicle.land_commands[0] > silent


def test_ctrl_c_lands():
    """KeyboardInterrupt (Ctrl-C) during the maneuver: LAND is sent and the outcome says so."""
    spec = short_spec()
    with software_vehicle(spec) as (vehicle, url):
        box: dict = {}

        def sleep(dt: float) -> None:
            started = [e for e in box["loop"].events if e["event"] == "emulation start"]
            if started and time.monotonic() > started[0]["t_s"] + 0.5:
                raise KeyboardInterrupt
            time.sleep(dt)

        from sim_core.flight.mavlink_link import MavlinkLink

        plan = build_plan(MappingRequest.model_validate(spec), LoopSettings(**FAST))
        link = MavlinkLink(url, rotor_speeds=True)
        box["loop"] = GroundLoop(plan, link, sleep=sleep)
        result = box["loop"].run()
        deadline = time.monotonic() + 2.0
        while not vehicle.land_commands and time.monotonic() < deadline:
            time.sleep(0.01)
        link.close()
    assert result.abort_kind == "interrupted" and result.outcome == "aborted"
    assert vehicle.land_commands
    assert any(e["event"] == "LAND sent" for e in result.events)


def test_leaving_the_geofence_holds_at_the_boundary_then_lands():
    """A push on the vehicle during the maneuver (a 6 N upward lab force from 0.5 s on, which the satellite's
    thrust cannot hold) drives it out of the volume: the loop holds a point inside the fence (zero velocity and
    acceleration), then lands."""
    from sim_core.layout import D_FORCE
    from sim_core.flight.mavlink_link import MavlinkLink

    spec = short_spec()
    with software_vehicle(spec) as (vehicle, url):
        box: dict = {}

        def sleep(dt: float) -> None:
            started = [e for e in box["loop"].events if e["event"] == "emulation start"]
            if started and time.monotonic() > started[0]["t_s"] + 0.5:
                vehicle.stepper.packed.disturbances[0, D_FORCE + 2] = 6.0
            time.sleep(dt)

        plan = build_plan(MappingRequest.model_validate(spec), LoopSettings(**{**FAST, "hold_s": 0.5}))
        link = MavlinkLink(url, rotor_speeds=True)
        box["loop"] = GroundLoop(plan, link, sleep=sleep)
        result = box["loop"].run()
        link.close()
    assert result.abort_kind == "geofence", result.reason
    assert "left the geofence: z" in result.reason
    lo, hi = plan.geofence()
    t_stop = event_time(result, "stop: left the geofence")
    t_land = vehicle.land_commands[0]
    held = [ref for t, ref in vehicle.setpoints if t_stop + 0.05 < t < t_land]
    assert len(held) >= 10
    for ref in held:
        assert np.all(ref[0:3] >= lo) and np.all(ref[0:3] <= hi)
        assert np.allclose(ref[3:9], 0.0, atol=1e-6)
    print(f"held {len(held)} setpoints at {held[-1][0:3]} before LAND; reason: {result.reason}")


def test_added_delay_without_compensation_is_refused_before_take_off_with_the_figure():
    """lab_forces pass (the GNC closes through the vehicle and the link): 100 ms each way, no prediction, is refused."""
    spec = short_spec(lab_forces="pass")
    with software_vehicle(spec, link_delay_s=0.1) as (vehicle, url):
        plan, result = fly(spec, url, compensate_latency=False, probe_s=1.0)
    assert result.outcome == "refused"
    check = result.stability
    print("stability", json.dumps({k: check[k] for k in ("delay_s", "uncompensated_delay_s", "vehicle_lag_s", "time_scale",
                                                          "minimum_time_scale", "delay_margin_s",
                                                          "phase_margin_with_delay_deg", "spectral_radius")}))
    assert check["delay_s"] >= 0.15  # 100 ms each way: half the round trip plus the pose's age
    assert check["decides"] and check["minimum_time_scale"] > check["time_scale"]
    assert "refused" in result.reason and "ms" in result.reason and "λ_T" in result.reason
    assert not vehicle.armed and vehicle.received.get("COMMAND_LONG", 0) == 0  # nothing was armed


def test_model_following_with_added_delay_flies_and_reports_the_bound():
    """lab_forces calibrate: the satellite is integrated in orbit, so 100 ms each way only delays the tracking; the
    bound is reported (decides: false) and the flight is stable: it flies to its end, its track near the twin's and
    its Δv near the twin's (no oscillation burning propellant)."""
    spec = short_spec()
    with software_vehicle(spec, link_delay_s=0.1) as (vehicle, url):
        plan, result = fly(spec, url, probe_s=1.0)
    assert result.outcome == "complete", result.reason
    check = result.stability
    assert check["ok"] and not check["decides"] and check["delay_s"] >= 0.15
    flown = ground_loop.report(plan, result)["emulation"]
    print("delayed", flown["verdict"], flown["final_error_m"], flown["twin_error_percent"], flown["satellite_delta_v_m_s"],
          flown["twin_delta_v_m_s"], check["reason"])
    assert flown["complete"] and flown["left_flight_volume_at_s"] is None
    assert flown["twin_error_percent"] <= 2.0 * plan.lab.fidelity_tolerance_percent
    assert flown["satellite_delta_v_m_s"] == pytest.approx(flown["twin_delta_v_m_s"], rel=0.15)


def test_delay_margin_matches_closed_form_and_sampled_loop():
    """With a vehicle of negligible lag the bound's delay margin (coupled loop with a Padé delay) is the double
    integrator's φ λ_T / ω_c of the weakest axis, and the sampled MIMO loop (delay in whole periods) is stable below
    it and unstable above."""
    spec = json.loads(json.dumps(V_BAR))
    spec["lab"]["lab_forces"] = "pass"
    plan = build_plan(MappingRequest.model_validate(spec), LoopSettings(vehicle_lag_s=1e-4, compensate_latency=False))
    check = ground_loop.stability_check(plan, 0.0)
    margin = check["delay_margin_s"]
    g = ground_loop.loop_gains(plan.emulation)
    k, m, n, lam = g["gain"], g["mass_kg"], g["mean_motion_rad_s"], g["time_scale"]
    closed = []
    for j, c in enumerate((3 * n * n, 0.0, -n * n)):
        kp, kd = k[j, j] / m - c, k[j, 3 + j] / m
        wc = math.sqrt(0.5 * (kd * kd + math.sqrt(kd**4 + 4 * kp * kp)))
        closed.append(math.atan2(kd * wc, kp) / wc * lam)
    below = ground_loop.stability_check(plan, 0.8 * margin)
    above = ground_loop.stability_check(plan, 1.25 * margin)
    print(f"delay margin {margin * 1e3:.1f} ms (closed form {min(closed) * 1e3:.1f} ms); spectral radius "
          f"{below['spectral_radius']:.4f} at 0.8x, {above['spectral_radius']:.4f} at 1.25x")
    assert margin == pytest.approx(min(closed), rel=0.05)
    assert below["stable"] and not above["stable"]
    assert below["spectral_radius"] < 1.0 < above["spectral_radius"]
    assert not above["ok"] and "refused" in above["reason"]


def test_vehicle_lag_comes_from_its_closed_loop_model_with_motor_lag():
    """The bound's vehicle is the closed-loop model of vehicle_loop (motor lag included), not a fixed figure: a
    slower motor model gives a longer lag and a larger minimum time scale."""
    from sim_core.satellite.vehicle_loop import scenario_acceleration_response

    spec = json.loads(json.dumps(V_BAR))
    spec["lab"]["lab_forces"] = "pass"
    plan = build_plan(MappingRequest.model_validate(spec), LoopSettings())
    assert plan.vehicle.lag_s == pytest.approx(scenario_acceleration_response(plan.scenario).lag_s, rel=1e-12)
    slow = json.loads(json.dumps(spec))
    slow["vehicle"] = {"preset": "os4",
                       "motor_time_constant_s": 2.0 * plan.scenario.nominal_vehicle.motor_time_constant_s + 0.02}
    slower = build_plan(MappingRequest.model_validate(slow), LoopSettings())
    assert slower.vehicle.lag_s > plan.vehicle.lag_s
    assert (ground_loop.stability_check(slower, 0.0)["minimum_time_scale"]
            > ground_loop.stability_check(plan, 0.0)["minimum_time_scale"])


def test_ned_attitude_round_trip_and_axes():
    from sim_core import quaternion

    c = NedConvention(37.0, (1.0, -2.0, 0.5))
    q = quaternion.normalize(np.array([0.8, 0.2, -0.3, 0.4]))
    qn = c.attitude(q)
    assert np.allclose(c.attitude_to_lab(qn), quaternion.canonical(q))
    # body forward is forward in both; body up (FLU z) is minus body down (FRD z)
    assert np.allclose(quaternion.rotate(qn, [1, 0, 0]), c.vector(quaternion.rotate(q, [1, 0, 0])))
    assert np.allclose(quaternion.rotate(qn, [0, 0, 1]), -c.vector(quaternion.rotate(q, [0, 0, 1])))
    yaw = 0.7
    assert float(c.yaw_to_lab(c.yaw(yaw))) == pytest.approx(yaw)


def test_dry_run_prints_plan_and_first_setpoints(capsys):
    from server.cli import main

    path = ROOT / "examples" / "satellite" / "v_bar_approach_6u.json"
    assert main(["fly-loop", str(path), "--link", "mavlink", "--dry-run", "--messages", "3"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["dry_run"] and len(out["first_setpoints"]) == 3
    assert out["stability"]["ok"] and out["setpoints"] == 1501
    first = out["first_setpoints"][0]
    assert first["position_m"] == pytest.approx(out["start_position_m"])
    assert main(["fly-loop", str(path), "--link", "crazyflie"]) == 2
    assert "--uri" in capsys.readouterr().err
    assert main(["fly-loop", str(path), "--link", "mavlink", "--dry-run", "--max-pose-age", "0"]) == 2
    assert "max_pose_age_s" in capsys.readouterr().err
