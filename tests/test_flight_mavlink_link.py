"""``fly mavlink``'s real path against a stand-in autopilot on the loopback interface (pymavlink both ends).

The stand-in answers like PX4: heartbeats (armed once commanded), a local position, and it records
the commands and setpoints it receives. No hardware and nothing beyond 127.0.0.1.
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
