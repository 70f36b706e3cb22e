"""The real paths of ``fly mavlink`` and ``fly crazyflie`` without hardware.

MAVLink: a PX4-like stand-in autopilot on the loopback interface (pymavlink both ends) answers with
heartbeats (armed once commanded) and a local position, and records the commands and setpoints it
receives; nothing goes beyond 127.0.0.1. Crazyflie: cflib's Crazyflie replaced by a recorder of the
memory writes, parameters and high-level commander calls.
"""
from __future__ import annotations

import socket
import threading
import time

import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

from sim_core.flight import mavlink
from sim_core.flight.export import fit_scenario
from sim_core.scenario import load_scenario


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class StandInAutopilot(threading.Thread):
    """A PX4-like vehicle: records (time, message) of what the ground station sends."""

    def __init__(self, port: int) -> None:
        super().__init__(daemon=True)
        self.link = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1)
        self.received: list[tuple[str, object]] = []
        self.armed = False
        self.stop = threading.Event()

    def run(self) -> None:
        last_beat = 0.0
        while not self.stop.is_set():
            now = time.monotonic()
            if now - last_beat > 0.05:
                base = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mavlink2.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
                self.link.mav.heartbeat_send(mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_PX4, base, 0,
                                             mavlink2.MAV_STATE_ACTIVE)
                self.link.mav.local_position_ned_send(0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
                last_beat = now
            msg = self.link.recv_match(blocking=True, timeout=0.01)
            if msg is None:
                continue
            kind = msg.get_type()
            if kind == "COMMAND_LONG" and msg.command == mavlink2.MAV_CMD_COMPONENT_ARM_DISARM:
                self.armed = msg.param1 == 1
            self.received.append((kind, msg))


@pytest.fixture
def autopilot():
    port = free_udp_port()
    vehicle = StandInAutopilot(port)
    vehicle.start()
    yield port, vehicle
    vehicle.stop.set()
    vehicle.join(timeout=2)


def test_fly_mavlink_arms_switches_to_offboard_streams_and_lands(autopilot):
    port, vehicle = autopilot
    # a short rest-to-rest move (no transitions needed): 0.3 m along lab x in about 1.5 s
    scenario = load_scenario({"reference": {"type": "waypoints", "points_m": [[0, 0, 1], [0.3, 0, 1]], "speed_m_s": 0.2},
                              "duration_s": 1.5})
    sp = mavlink.setpoints(fit_scenario(scenario).polynomial, 50.0)
    log: list[str] = []
    mavlink.fly(f"udp:127.0.0.1:{port}", sp, mode="OFFBOARD", approach_s=0.2, log=log.append)
    time.sleep(0.3)
    kinds = [k for k, _ in vehicle.received]
    arm = kinds.index("COMMAND_LONG")
    commands = [m.command for k, m in vehicle.received if k == "COMMAND_LONG"]
    assert commands[0] == mavlink2.MAV_CMD_COMPONENT_ARM_DISARM and commands[-1] == mavlink2.MAV_CMD_NAV_LAND
    assert mavlink2.MAV_CMD_DO_SET_MODE in commands or "SET_MODE" in kinds  # mavutil's set_mode for PX4
    setpoints = [m for k, m in vehicle.received if k == "SET_POSITION_TARGET_LOCAL_NED"]
    assert kinds.index("SET_POSITION_TARGET_LOCAL_NED") < arm  # streaming before arming and OFFBOARD
    streamed = np.array([[m.x, m.y, m.z] for m in setpoints[-sp.count:]])
    assert np.allclose(streamed, sp.position_ned_m, atol=1e-5)  # the exported setpoints, in order, last
    assert all(m.type_mask == mavlink.TYPE_MASK and m.coordinate_frame == mavlink.FRAME for m in setpoints)
    land = max(i for i, (k, m) in enumerate(vehicle.received) if k == "COMMAND_LONG")
    assert land > max(i for i, (k, _) in enumerate(vehicle.received) if k == "SET_POSITION_TARGET_LOCAL_NED")
    boot = np.array([m.time_boot_ms for m in setpoints[-sp.count:]])
    assert np.all(np.diff(boot) >= 0)  # time since the link came up, increasing
    assert any("armed" in line for line in log) and any("land" in line for line in log)


class FakeCrazyflie:
    """Records what ``crazyflie.fly`` does with cflib's Crazyflie (memory, parameters, high-level commander)."""

    def __init__(self, rw_cache=None, fail_on=None):
        self.calls: list[tuple] = []
        self.fail_on = fail_on
        outer = self

        class Memory:
            size = 4096
            trajectory: list = []

            def write_data_sync(self, start_addr=0):
                outer.calls.append(("write", len(b"".join(bytes(p.pack()) for p in self.trajectory)), start_addr))
                return True

        class Mems:
            def get_mems(self, kind):
                return [Memory()]

        class Params:
            def set_value(self, name, value):
                outer.calls.append(("param", name, value))

        class Commander:
            def __getattr__(self, name):
                def call(*args, **kwargs):
                    outer.calls.append((name, *args))
                    if name == outer.fail_on:
                        raise RuntimeError("radio lost")
                return call

        self.mem, self.param, self.high_level_commander = Mems(), Params(), Commander()


@pytest.fixture
def fake_cflib(monkeypatch):
    """cflib's Crazyflie and SyncCrazyflie replaced by recorders; yields (made, set_fail_on)."""
    import cflib.crazyflie
    import cflib.crazyflie.syncCrazyflie
    import cflib.crtp

    from sim_core.flight import crazyflie

    made: list[FakeCrazyflie] = []
    fail = {"on": None}

    class FakeSync:
        def __init__(self, uri, cf):
            self.cf = cf

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            return False

    def make(rw_cache=None):
        made.append(FakeCrazyflie(rw_cache, fail["on"]))
        return made[-1]

    monkeypatch.setattr(cflib.crtp, "init_drivers", lambda: None)
    monkeypatch.setattr(cflib.crazyflie, "Crazyflie", make)
    monkeypatch.setattr(cflib.crazyflie.syncCrazyflie, "SyncCrazyflie", FakeSync)
    monkeypatch.setattr(crazyflie.time, "sleep", lambda s: None)
    yield made, lambda name: fail.update(on=name)


@pytest.mark.parametrize("fail_on", [None, "start_trajectory"])
def test_fly_crazyflie_calls_the_high_level_commander_in_order_and_lands_on_failure(fake_cflib, fail_on):
    from sim_core.flight import crazyflie

    made, set_fail_on = fake_cflib
    set_fail_on(fail_on)
    scenario = load_scenario({"reference": {"type": "circle", "radius_m": 0.5, "period_s": 10.0, "center_m": [0, 0, 1.2]},
                              "duration_s": 5.0})
    poly = fit_scenario(scenario).polynomial
    if fail_on:
        with pytest.raises(RuntimeError, match="radio lost"):
            crazyflie.fly("radio://0/80/2M/E7E7E7E7E7", poly, log=lambda _: None)
    else:
        crazyflie.fly("radio://0/80/2M/E7E7E7E7E7", poly, log=lambda _: None)
    names = [c[0] for c in made[0].calls]
    flight, _ = crazyflie.flight_of(poly)
    assert names[:3] == ["param", "param", "write"] and made[0].calls[2][1:] == (132 * flight.pieces, 0)
    assert names[3:6] == ["define_trajectory", "takeoff", "go_to"]
    assert made[0].calls[3][1:] == (1, 0, flight.pieces)
    start = flight.evaluate(np.array([flight.start_s]))[0]
    assert made[0].calls[5][1:4] == pytest.approx(tuple(start[:3]))  # go_to the lead-in's start, at rest
    assert "start_trajectory" in names and names[-2:] == ["land", "stop"]  # lands even when the flight failed


def test_fly_crazyflie_flies_several_uploads_one_after_the_other(fake_cflib):
    from sim_core.flight import crazyflie
    from sim_core.flight.piecewise import fit_piecewise

    made, _ = fake_cflib
    scenario = load_scenario({"reference": {"type": "figure_eight", "period_s": 3.0}, "duration_s": 60.0})
    poly = fit_piecewise(scenario.reference.sample, 60.0, max_error_m=2e-5, use_spare_pieces=False).polynomial
    uploads = crazyflie.build_uploads(crazyflie.flight_of(poly)[0])
    assert len(uploads) >= 3
    crazyflie.fly("radio://0/80/2M/E7E7E7E7E7", poly, log=lambda _: None)
    calls = [c for c in made[0].calls if c[0] in ("write", "define_trajectory", "start_trajectory")]
    # double-buffered: uploads 0 and 1 before take-off, then each next one while the one before it flies,
    # into the half the finished one used (offsets 0 and 1980 in turn)
    def write(up):
        return [("write", len(up.data), up.offset), ("define_trajectory", up.trajectory_id, up.offset, up.pieces)]

    expected = write(uploads[0]) + write(uploads[1])
    for up in uploads:
        expected += [("start_trajectory", up.trajectory_id, 1.0)]
        if 1 <= up.index < len(uploads) - 1:
            expected += write(uploads[up.index + 1])
    assert [c[:4] if c[0] == "define_trajectory" else c[:3] for c in calls] == expected
    assert [up.offset for up in uploads[:4]] == [0, crazyflie.HALF_MEMORY_BYTES, 0, crazyflie.HALF_MEMORY_BYTES]
    assert {up.trajectory_id for up in uploads} == {1, 2}  # two definitions in turn, however many uploads
    names = [c[0] for c in made[0].calls]
    assert names.index("takeoff") > names.index("write") and names[-2:] == ["land", "stop"]


def _exported_circle(folder):
    """A circle exported for the Crazyflie: it starts and ends moving, so fly adds a lead-in and a lead-out."""
    from sim_core.flight.export import export_flight

    scenario = load_scenario({"reference": {"type": "circle", "radius_m": 0.5, "period_s": 10.0, "center_m": [0, 0, 1.2]},
                              "duration_s": 5.0})
    return export_flight(scenario, "crazyflie", folder)


def test_the_exported_byte_count_is_what_fly_crazyflie_writes_to_the_trajectory_memory(fake_cflib, tmp_path, capsys):
    from server.cli import main

    made, _ = fake_cflib
    summary = _exported_circle(tmp_path / "flight").summary
    assert summary["flight_pieces"] > summary["pieces"]  # the transitions are uploaded too
    assert main(["fly", "crazyflie", str(tmp_path / "flight"), "--uri", "radio://0/80/2M/E7E7E7E7E7"]) == 0
    written = sum(c[1] for c in made[0].calls if c[0] == "write")
    assert summary["bytes"] == written  # before: 132 × the fit's pieces, short of the lead-in and lead-out
    assert summary["upload_bytes"] == [c[1] for c in made[0].calls if c[0] == "write"]


@pytest.fixture
def crazyflie_without_radio(monkeypatch):
    """cflib's real ``Crazyflie`` (its TOC cache made as cflib makes it) with a ``SyncCrazyflie`` that finds no radio."""
    import cflib.crazyflie.syncCrazyflie
    import cflib.crtp

    made = []

    class NoRadio:
        def __init__(self, uri, cf):
            made.append(cf)

        def __enter__(self):
            raise RuntimeError("no radio")

        def __exit__(self, *exc):
            return False

    monkeypatch.setattr(cflib.crtp, "init_drivers", lambda: None)
    monkeypatch.setattr(cflib.crazyflie.syncCrazyflie, "SyncCrazyflie", NoRadio)
    return made


def test_fly_crazyflie_keeps_cflibs_cache_in_the_data_directory_not_the_current_one(crazyflie_without_radio, tmp_path,
                                                                                    monkeypatch, capsys):
    from server.cli import main

    _exported_circle(tmp_path / "flight")
    work, data = tmp_path / "work", tmp_path / "data"
    work.mkdir()
    monkeypatch.chdir(work)
    monkeypatch.setenv("QUADSAT_DATA_DIR", str(data))
    assert main(["fly", "crazyflie", str(tmp_path / "flight"), "--uri", "radio://0/80/2M/E7E7E7E7E7"]) == 1
    assert "no radio" in capsys.readouterr().err and len(crazyflie_without_radio) == 1
    assert list(work.iterdir()) == []  # cflib's examples' ./cache was made here before
    assert (data / "cflib-cache").is_dir()


def test_fly_loops_crazyflie_link_keeps_cflibs_cache_in_the_data_directory(tmp_path, monkeypatch):
    import argparse

    from server.commands.fly_loop import _link

    work, data = tmp_path / "work", tmp_path / "data"
    work.mkdir()
    monkeypatch.chdir(work)
    monkeypatch.setenv("QUADSAT_DATA_DIR", str(data))
    link = _link(argparse.Namespace(link="crazyflie", uri="radio://0/80/2M/E7E7E7E7E7"))
    assert link.uri == "radio://0/80/2M/E7E7E7E7E7"
    assert list(work.iterdir()) == [] and (data / "cflib-cache").is_dir()
