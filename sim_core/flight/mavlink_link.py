"""The ground loop's MAVLink link (pymavlink): PX4 OFFBOARD or ArduPilot GUIDED.

Pose: ``LOCAL_POSITION_NED`` (position, velocity) and ``ATTITUDE_QUATERNION``, turned into the lab
frame with the export's :class:`~sim_core.flight.mavlink.NedConvention`. Setpoints:
``SET_POSITION_TARGET_LOCAL_NED`` in ``MAV_FRAME_LOCAL_NED`` with position, velocity, acceleration
and yaw (type mask :data:`~sim_core.flight.mavlink.TYPE_MASK`). Timing: ``TIMESYNC`` requests
(answered by PX4 and ArduPilot) give the round trip and the vehicle's clock offset, and with that
offset each pose's age on arrival (``now − (time_boot_ms + offset)``); a vehicle that does not
answer ``TIMESYNC`` gives ages of 0 on arrival (the loop still measures the age since). Lost
messages are counted from MAVLink's sequence numbers (pymavlink's ``mav_loss``).
"""
from __future__ import annotations

import math
import time
from collections import deque
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from sim_core.flight.ground_loop import LinkError, Pose, Setpoint
from sim_core.flight.mavlink import FRAME, SOURCE_COMPONENT, SOURCE_SYSTEM, TYPE_MASK, NedConvention

HEARTBEAT_TIMEOUT_S = 3.0
"""The link counts as dropped when no HEARTBEAT came for this long (s); PX4 sends one a second."""
OFFBOARD_MODES = {"OFFBOARD", "GUIDED"}


class MavlinkLink:
    """A pymavlink connection to one vehicle, as the ground loop's :class:`~sim_core.flight.ground_loop.VehicleLink`.

    Parameters
    ----------
    connection : str
        pymavlink connection string: ``udpin:127.0.0.1:14540`` to listen where a vehicle (PX4 SITL,
        ``quadsat vehicle-sim``) sends, ``udpout:HOST:PORT``, ``tcp:HOST:PORT``, a serial port.
    mode : {"OFFBOARD", "GUIDED"}
        The mode that follows setpoints: PX4 ``OFFBOARD`` or ArduPilot ``GUIDED``.
    convention : NedConvention, optional
        Lab ↔ local NED.
    clock : callable
        Monotonic clock (s), the same the loop uses.
    """

    def __init__(self, connection: str, mode: str = "OFFBOARD", convention: NedConvention | None = None,
                 clock: Any = time.monotonic) -> None:
        self.name = f"mavlink {connection}"
        self.connection = connection
        self.mode = mode.upper()
        self.convention = convention or NedConvention()
        self.clock = clock
        self.master: Any = None
        self._position: Any = None
        self._attitude = np.array([1.0, 0.0, 0.0, 0.0])
        self._pose: Pose | None = None
        self._last_heartbeat = -math.inf
        self._armed = False
        self._flightmode = ""
        self._round_trips: deque[float] = deque(maxlen=2000)
        self._offsets: deque[tuple[float, float]] = deque(maxlen=50)  # (round trip, offset ns)
        self._received = 0
        self._boot = clock()
        self._landed_after_land = False
        self._land_sent = False
        self._loss_at_open = 0

    # -- VehicleLink
    def open(self, timeout_s: float) -> None:
        """Open the connection and wait for the vehicle's HEARTBEAT (:class:`LinkError` after ``timeout_s``)."""
        from pymavlink import mavutil

        from sim_core.flight.mavlink import use_mavlink2

        use_mavlink2()

        try:
            self.master = mavutil.mavlink_connection(self.connection, source_system=SOURCE_SYSTEM,
                                                     source_component=SOURCE_COMPONENT, autoreconnect=True)
        except Exception as exc:  # bad address, port in use
            raise LinkError(f"cannot open {self.connection}: {exc}") from None
        heartbeat = self.master.wait_heartbeat(timeout=timeout_s)
        if heartbeat is None:
            raise LinkError(f"no HEARTBEAT on {self.connection} within {timeout_s:g} s")
        self._on_message(heartbeat)
        self.poll()
        self._loss_at_open = int(getattr(self.master, "mav_loss", 0))  # what was sent before we listened is not lost

    def poll(self) -> Pose | None:
        """Handle every message that arrived; the newest pose (lab frame), None before the first."""
        while True:
            msg = self.master.recv_match(blocking=False)
            if msg is None:
                break
            self._on_message(msg)
        return self._pose

    def _on_message(self, msg: Any) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            return
        self._received += 1
        now = self.clock()
        if kind == "HEARTBEAT":
            if msg.get_srcComponent() != self.master.target_component and self.master.target_component:
                return
            self._last_heartbeat = now
            self._armed = bool(msg.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED)
            self._flightmode = str(self.master.flightmode)
            if self._land_sent and not self._armed:
                self._landed_after_land = True
        elif kind == "ATTITUDE_QUATERNION":
            self._attitude = self.convention.attitude_to_lab(np.array([msg.q1, msg.q2, msg.q3, msg.q4]))
        elif kind == "LOCAL_POSITION_NED":
            age = 0.0
            offset = self._clock_offset_ns()
            if offset is not None:
                age = max(0.0, (self._now_ns() - (msg.time_boot_ms * 1_000_000 + offset)) * 1e-9)
            c = self.convention
            self._pose = Pose(now, age, c.position_to_lab(np.array([msg.x, msg.y, msg.z])),
                              c.vector_to_lab(np.array([msg.vx, msg.vy, msg.vz])), self._attitude.copy())
        elif kind == "TIMESYNC" and msg.tc1 != 0:
            # our request echoed: ts1 is our send time (ns), tc1 the vehicle's clock when it answered
            rtt = (self._now_ns() - msg.ts1) * 1e-9
            if 0.0 <= rtt < 10.0:
                self._round_trips.append(rtt)
                offset = 0.5 * (msg.ts1 + self._now_ns()) - msg.tc1
                self._offsets.append((rtt, offset))
        elif kind == "STATUSTEXT":
            pass

    def _now_ns(self) -> int:
        return int((self.clock() - self._boot) * 1e9) + 1  # never 0: tc1 = 0 marks a request

    def _clock_offset_ns(self) -> float | None:
        """Ground-minus-vehicle clock offset from the quickest recent TIMESYNC exchanges (ns)."""
        if not self._offsets:
            return None
        best = sorted(self._offsets)[: max(1, len(self._offsets) // 4)]
        return float(np.median([o for _, o in best]))

    def send(self, setpoint: Setpoint) -> None:
        """Send ``SET_POSITION_TARGET_LOCAL_NED`` (position, velocity, acceleration, yaw) in local NED."""
        c = self.convention
        p = c.position(setpoint.position_m)
        v = c.vector(setpoint.velocity_m_s)
        a = c.vector(setpoint.acceleration_m_s2)
        yaw = float(c.yaw(setpoint.yaw_rad))
        boot_ms = int((self.clock() - self._boot) * 1000.0) & 0xFFFFFFFF
        self.master.mav.set_position_target_local_ned_send(
            boot_ms, self.master.target_system, self.master.target_component, FRAME, TYPE_MASK,
            *(float(x) for x in p), *(float(x) for x in v), *(float(x) for x in a), yaw, 0.0)

    def request_engage(self) -> None:
        """Arm (``MAV_CMD_COMPONENT_ARM_DISARM``), then switch to the offboard mode; called until engaged."""
        m = self.master
        if not self._armed:
            m.mav.command_long_send(m.target_system, m.target_component, mavlink2.MAV_CMD_COMPONENT_ARM_DISARM,
                                    0, 1, 0, 0, 0, 0, 0, 0)
        elif self._flightmode.upper() != self.mode:
            m.set_mode(self.mode)

    def engaged(self) -> bool:
        """Whether the last HEARTBEAT says armed and in the offboard mode."""
        return self._armed and self._flightmode.upper() == self.mode

    def probe(self) -> None:
        """Send a ``TIMESYNC`` request (its answer gives the round trip and the clock offset)."""
        self.master.mav.timesync_send(0, self._now_ns())

    def alive(self) -> bool:
        """False when no HEARTBEAT came for :data:`HEARTBEAT_TIMEOUT_S`."""
        return self.clock() - self._last_heartbeat <= HEARTBEAT_TIMEOUT_S

    def land(self) -> None:
        """Send ``MAV_CMD_NAV_LAND`` (three times: UDP may lose one)."""
        m = self.master
        for _ in range(3):  # UDP: one may be lost; LAND is idempotent
            m.mav.command_long_send(m.target_system, m.target_component, mavlink2.MAV_CMD_NAV_LAND,
                                    0, 0, 0, 0, math.nan, 0, 0, 0)
        self._land_sent = True

    def landed(self) -> bool:
        """Whether the vehicle reported disarmed after LAND."""
        return self._landed_after_land

    def statistics(self) -> dict[str, Any]:
        """Round trips (s), the one-way send latency estimate, messages received and lost since opening."""
        rtt = list(self._round_trips)
        return {"round_trip_s": rtt, "send_latency_s": 0.5 * float(np.median(rtt)) if rtt else 0.0,
                "messages_received": self._received,
                "messages_lost": (int(getattr(self.master, "mav_loss", 0)) - self._loss_at_open
                                  if self.master is not None else 0)}

    def close(self) -> None:
        """Close the connection."""
        if self.master is not None:
            self.master.close()
