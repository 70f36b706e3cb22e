"""The ground loop's Crazyflie link (cflib): full-state setpoints, pose from the state estimate or an external source.

Setpoints go out as cflib's ``Commander.send_full_state_setpoint`` (position, velocity,
acceleration, the heading's quaternion, yaw rate; the Crazyflie's world frame is the lab frame,
z up). The pose comes either from the Crazyflie's own state estimate, logged at
:data:`LOG_PERIOD_MS` in the compressed ``stateEstimateZ`` variables (millimetres, mm/s and the
compressed quaternion: one 16-byte log block), or from an external position source (motion
capture) given as a callable, which is also forwarded to the Crazyflie's estimator with
``extpos.send_extpose``. Round trips are measured with CRTP link echo packets (port
``LINKCTRL``, channel 0, which the firmware returns as they are, in the format of cflib's own
``link_statistics.Latency`` pings with a header of this link's); the pose age is the log
timestamp's lag behind the ground clock (offset taken from the least-delayed block) plus half the
quickest round trip; log blocks missing from the timestamps' sequence count as lost.

There is no arming feedback in the CRTP setpoint protocol: :meth:`CrazyflieLink.request_engage`
sends the supervisor's arming request (firmware 2023.06 and later; older firmware ignores it) and
the vehicle counts as engaged from then on. Landing stops the low-level stream
(``send_notify_setpoint_stop``) and hands over to the high-level commander's ``land``.
"""
from __future__ import annotations

import math
import os
import struct
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Any

import numpy as np

from sim_core.flight.ground_loop import LinkError, Pose, Setpoint

LOG_PERIOD_MS = 10
"""Period of the pose log block (ms)."""
LOG_VARIABLES = ("stateEstimateZ.x", "stateEstimateZ.y", "stateEstimateZ.z", "stateEstimateZ.vx",
                 "stateEstimateZ.vy", "stateEstimateZ.vz", "stateEstimateZ.quat")
"""Logged pose: int16 mm, int16 mm/s, uint32 compressed quaternion (16 bytes)."""
LAND_S = 3.0
"""Duration of the high-level commander's landing (s)."""
WIRE_LIMIT = 32.767
"""Largest magnitude a full-state field carries (int16 thousandths: m, m/s, m/s², deg/s)."""
LINKCTRL_PORT = 0x0F
ECHO_CHANNEL = 0
PROBE_HEADER = 0x71
"""First byte of this link's echo probes: cflib's own ``Latency`` pings the same way (``'<Bd'``: header and a
timestamp) with header 0 and ignores other headers, and this link ignores its pings."""


class CrazyflieLink:
    """A cflib ``Crazyflie`` as the ground loop's :class:`~sim_core.flight.ground_loop.VehicleLink`.

    Parameters
    ----------
    crazyflie : cflib.crazyflie.Crazyflie
        Its link opened (by :meth:`radio` for a radio URI, or by the caller).
    pose_source : callable, optional
        An external position source: returns the newest :class:`Pose` (or None); also forwarded to
        the Crazyflie as ``extpose``. Default: the Crazyflie's state estimate, logged.
    clock : callable
        Monotonic clock (s).
    """

    def __init__(self, crazyflie: Any, pose_source: Callable[[], Pose | None] | None = None,
                 clock: Callable[[], float] = time.monotonic, uri: str | None = None) -> None:
        self.cf = crazyflie
        self.uri = uri
        self.name = f"crazyflie {uri or 'link'}"
        self.pose_source = pose_source
        self.clock = clock
        self._lock = threading.Lock()
        self._pose: Pose | None = None
        self._engaged = False
        self._link_error: str | None = None
        self._round_trips: deque[float] = deque(maxlen=2000)
        self._lag_min = math.inf
        self._last_timestamp: int | None = None
        self._blocks = 0
        self._lost = 0
        self._land_time: float | None = None
        self._sync: Any = None
        self._log_config: Any = None

    @classmethod
    def radio(cls, uri: str, toc_cache_dir: str | os.PathLike[str] | None = None) -> CrazyflieLink:
        """A link that connects to ``uri`` in :meth:`open` (cflib's radio, USB or UDP drivers).

        Parameters
        ----------
        uri : str
            cflib URI, e.g. ``radio://0/80/2M/E7E7E7E7E7``.
        toc_cache_dir : str or path, optional
            Folder where cflib caches the vehicle's log and parameter tables of contents (created
            by cflib; ``quadsat fly-loop`` passes one under its data directory). None: no cache,
            nothing is written (the tables are read from the vehicle at every connection).

        Returns
        -------
        CrazyflieLink
        """
        from cflib.crazyflie import Crazyflie

        return cls(Crazyflie(rw_cache=None if toc_cache_dir is None else os.fspath(toc_cache_dir)), uri=uri)

    # -- VehicleLink
    def open(self, timeout_s: float) -> None:
        """Connect (a radio URI: through ``SyncCrazyflie``, resetting the Kalman estimator), watch the link, start the pose log.

        Parameters
        ----------
        timeout_s : float
            How long to wait for the connection (s).
        """
        from cflib.crtp.crtpstack import CRTPPort

        if self.uri is not None:
            import cflib.crtp
            from cflib.crazyflie.syncCrazyflie import SyncCrazyflie

            cflib.crtp.init_drivers()
            self._sync = SyncCrazyflie(self.uri, cf=self.cf)
            try:
                self._sync.open_link()
            except Exception as exc:
                raise LinkError(f"cannot connect to {self.uri}: {exc}") from None
            self.cf.param.set_value("kalman.resetEstimation", "1")
            time.sleep(0.1)
            self.cf.param.set_value("kalman.resetEstimation", "0")
            time.sleep(2.0)
        self.cf.connection_lost.add_callback(self._on_lost)
        self.cf.disconnected.add_callback(lambda uri: self._on_lost(uri, "disconnected"))
        self.cf.add_port_callback(CRTPPort.LINKCTRL, self._on_linkctrl)
        if self.pose_source is None:
            self._start_log()

    def _start_log(self) -> None:
        from cflib.crazyflie.log import LogConfig

        config = LogConfig(name="quadsat_pose", period_in_ms=LOG_PERIOD_MS)
        for name in LOG_VARIABLES:
            config.add_variable(name, "uint32_t" if name.endswith("quat") else "int16_t")
        self.cf.log.add_config(config)
        config.data_received_cb.add_callback(self._on_log)
        config.start()
        self._log_config = config

    def _on_lost(self, uri: str, message: str) -> None:
        self._link_error = f"{uri}: {message}"

    def _on_log(self, timestamp: int, data: dict[str, int], _config: Any) -> None:
        from cflib.utils.encoding import decompress_quaternion

        now = self.clock()
        lag = now - timestamp / 1000.0
        self._lag_min = min(self._lag_min, lag)
        if self._last_timestamp is not None:
            gap = round((timestamp - self._last_timestamp) / LOG_PERIOD_MS)
            if gap > 1:
                self._lost += gap - 1
        self._last_timestamp = timestamp
        self._blocks += 1
        qx, qy, qz, qw = decompress_quaternion(data["stateEstimateZ.quat"])
        quick = min(self._round_trips) if self._round_trips else 0.0
        pose = Pose(now, max(0.0, lag - self._lag_min) + 0.5 * quick,
                    np.array([data["stateEstimateZ.x"], data["stateEstimateZ.y"], data["stateEstimateZ.z"]]) / 1000.0,
                    np.array([data["stateEstimateZ.vx"], data["stateEstimateZ.vy"], data["stateEstimateZ.vz"]]) / 1000.0,
                    np.array([qw, qx, qy, qz]))
        with self._lock:
            self._pose = pose

    def _on_linkctrl(self, packet: Any) -> None:
        data = bytes(packet.data)
        if packet.channel != ECHO_CHANNEL or len(data) != 9 or data[0] != PROBE_HEADER:
            return
        sent = struct.unpack("<d", data[1:9])[0]
        rtt = self.clock() - sent
        if 0.0 <= rtt < 10.0:
            self._round_trips.append(rtt)

    def poll(self) -> Pose | None:
        """The newest pose: from the external source (forwarded as ``extpose``) or the state-estimate log."""
        if self.pose_source is not None:
            pose = self.pose_source()
            if pose is not None and (self._pose is None or pose.sample_s > self._pose.sample_s):
                q = pose.quaternion
                self.cf.extpos.send_extpose(*(float(v) for v in pose.position_m), float(q[1]), float(q[2]),
                                            float(q[3]), float(q[0]))
                self._pose = pose
            return self._pose
        with self._lock:
            return self._pose

    def send(self, setpoint: Setpoint) -> None:
        """Send a full-state setpoint (position, velocity, acceleration, the heading's quaternion, yaw rate).

        Parameters
        ----------
        setpoint : Setpoint
        """
        half = 0.5 * setpoint.yaw_rad
        orientation = [0.0, 0.0, math.sin(half), math.cos(half)]  # qx, qy, qz, qw: the heading
        # cflib packs every field as int16 thousandths (mm, mm/s, mm/s², millidegrees/s): keep inside that range
        values = [np.clip(np.asarray(v, dtype=float), -WIRE_LIMIT, WIRE_LIMIT)
                  for v in (setpoint.position_m, setpoint.velocity_m_s, setpoint.acceleration_m_s2)]
        rate = float(np.clip(math.degrees(setpoint.yaw_rate_rad_s), -WIRE_LIMIT, WIRE_LIMIT))
        self.cf.commander.send_full_state_setpoint(*([float(x) for x in v] for v in values), orientation, 0.0, 0.0, rate)

    def request_engage(self) -> None:
        """Send the supervisor's arming request; the vehicle counts as engaged from then on."""
        try:
            self.cf.supervisor.send_arming_request(True)
        except Exception:  # older cflib / firmware: no supervisor, the setpoints alone engage
            pass
        self._engaged = True

    def engaged(self) -> bool:
        """Whether arming was requested."""
        return self._engaged

    def probe(self) -> None:
        """Send a link echo probe carrying the send time."""
        from cflib.crtp.crtpstack import CRTPPacket

        packet = CRTPPacket()
        packet.set_header(LINKCTRL_PORT, ECHO_CHANNEL)
        packet.data = struct.pack("<Bd", PROBE_HEADER, self.clock())
        self.cf.send_packet(packet)

    def alive(self) -> bool:
        """False once cflib reported the connection lost or closed."""
        return self._link_error is None

    def land(self) -> None:
        """Release the low-level stream and land with the high-level commander."""
        self.cf.commander.send_notify_setpoint_stop()
        self.cf.high_level_commander.land(0.0, LAND_S)
        self._land_time = self.clock()

    def landed(self) -> bool:
        """Whether the landing's duration (plus 0.5 s) has passed since LAND."""
        return self._land_time is not None and self.clock() - self._land_time > LAND_S + 0.5

    def statistics(self) -> dict[str, Any]:
        """Round trips (s), the one-way send latency estimate, log blocks received and missing."""
        rtt = list(self._round_trips)
        return {"round_trip_s": rtt, "send_latency_s": 0.5 * float(np.median(rtt)) if rtt else 0.0,
                "messages_received": self._blocks, "messages_lost": self._lost}

    def close(self) -> None:
        """Stop the log and close the link this object opened."""
        if self._log_config is not None:
            try:
                self._log_config.stop()
            except Exception:
                pass
        if self._sync is not None:
            self._sync.close_link()
