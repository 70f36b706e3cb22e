"""The Crazyflie side over cflib itself, with cflib's link driver replaced (no radio here).

cflib finds a link driver for a URI among ``cflib.crtp.CLASSES`` (each a ``CRTPDriver``: connect,
send_packet, receive_packet, close); the tests register :class:`FirmwareDouble` there, open a real
``cflib.crazyflie.Crazyflie`` on it, and decode every CRTP packet cflib sends: the ground loop's
full-state setpoints, the link echo probes, the landing, and the high-level commander's trajectory
memory writes, definitions and starts of a multi-upload flight, checked against a model of the
firmware's trajectory memory (the flying trajectory's pieces, and after it ends the piece it holds).
"""
from __future__ import annotations

import functools
import json
import queue
import struct
import threading
import time
from pathlib import Path

import numpy as np
import pytest

cflib = pytest.importorskip("cflib")
import cflib.crtp  # noqa: E402
from cflib.crazyflie import Crazyflie  # noqa: E402
from cflib.crazyflie.mem import MemoryElement  # noqa: E402
from cflib.crazyflie.mem.trajectory_memory import TrajectoryMemory  # noqa: E402
from cflib.crtp.crtpdriver import CRTPDriver  # noqa: E402
from cflib.crtp.crtpstack import CRTPPacket, CRTPPort  # noqa: E402
from cflib.crtp.exceptions import WrongUriType  # noqa: E402
from cflib.utils.encoding import decompress_quaternion  # noqa: E402

from sim_core.flight import crazyflie as cfexport  # noqa: E402
from sim_core.flight.ground_loop import GroundLoop, LoopSettings, Pose, build_plan  # noqa: E402
from sim_core.satellite.specification import MappingRequest  # noqa: E402

URI = "quadsat-test://0"
TYPE_FULL_STATE = 6
MEM_WRITE_CHANNEL = 2
TRAJECTORY_MEMORY_ID = 3


class FirmwareDouble(CRTPDriver):
    """A CRTP link driver that answers as a Crazyflie's firmware would for what these tests use.

    Records every packet; acknowledges trajectory-memory writes (and stores their bytes); returns
    link echo packets; keeps the high-level commander's definitions and which trajectory is active
    since when, and records every write that overlaps the active trajectory's bytes.
    """

    instance: FirmwareDouble | None = None
    clock = staticmethod(time.monotonic)

    def __init__(self) -> None:
        super().__init__()
        self.needs_resending = False
        self.incoming: queue.Queue[CRTPPacket] = queue.Queue()
        self.sent: list[tuple[float, int, int, bytes]] = []
        self.memory = bytearray(4096)
        self.definitions: dict[int, tuple[int, int]] = {}
        self.active: tuple[int, float] | None = None  # trajectory id, start time
        self.overlaps: list[str] = []
        self.log: list[str] = []
        self.lock = threading.Lock()

    def connect(self, uri, radio_link_statistics_callback, link_error_callback):
        if not uri.startswith("quadsat-test://"):
            raise WrongUriType("not a test URI")
        FirmwareDouble.instance = self

    def send_packet(self, pk):
        data = bytes(pk.data)
        with self.lock:
            self.sent.append((self.clock(), pk.port, pk.channel, data))
        if pk.port == CRTPPort.MEM and pk.channel == MEM_WRITE_CHANNEL:
            mem_id, addr = struct.unpack("<BI", data[:5])
            chunk = data[5:]
            if self.active is not None:
                offset, pieces = self.definitions[self.active[0]]
                lo, hi = offset, offset + pieces * cfexport.PIECE_BYTES
                if addr < hi and addr + len(chunk) > lo:
                    self.overlaps.append(f"write of bytes {addr}..{addr + len(chunk)} while trajectory "
                                         f"{self.active[0]} (bytes {lo}..{hi}) is flying or held")
            self.memory[addr:addr + len(chunk)] = chunk
            reply = CRTPPacket()
            reply.set_header(CRTPPort.MEM, MEM_WRITE_CHANNEL)
            reply.data = struct.pack("<BIB", mem_id, addr, 0)
            self.incoming.put(reply)
        elif pk.port == CRTPPort.LINKCTRL and pk.channel == 0:
            echo = CRTPPacket()
            echo.set_header(CRTPPort.LINKCTRL, 0)
            echo.data = data
            self.incoming.put(echo)
        elif pk.port == CRTPPort.SETPOINT_HL:
            command = data[0]
            if command == 6:  # define trajectory
                _, tid, _, _, offset, pieces = struct.unpack("<BBBBIB", data)
                self.definitions[tid] = (offset, pieces)
                self.log.append(f"define {tid} {offset} {pieces}")
            elif command in (5, 13):  # start trajectory (old / new protocol)
                tid = data[4] if command == 5 else data[5]
                self.active = (tid, self.clock())
                self.log.append(f"start {tid}")
            elif command in (7, 8, 4, 12, 3):
                self.log.append({7: "takeoff", 8: "land", 4: "go_to", 12: "go_to", 3: "stop"}[command])

    def receive_packet(self, wait=0):
        try:
            return self.incoming.get(timeout=wait if wait and wait > 0 else 0.001)
        except queue.Empty:
            return None

    def get_status(self):
        return "test double"

    def get_name(self):
        return "quadsat-test"

    def scan_interface(self, address=None):
        return []

    def close(self):
        pass


@pytest.fixture
def crazyflie():
    cflib.crtp.CLASSES.insert(0, FirmwareDouble)
    cf = Crazyflie()
    cf.open_link(URI)
    try:
        yield cf, FirmwareDouble.instance
    finally:
        cf.close_link()
        cflib.crtp.CLASSES.remove(FirmwareDouble)


def full_state(data: bytes) -> dict:
    fields = struct.unpack("<BhhhhhhhhhIhhh", data)
    assert fields[0] == TYPE_FULL_STATE
    qx, qy, qz, qw = decompress_quaternion(fields[10])
    return {"position_m": np.array(fields[1:4]) / 1000.0, "velocity_m_s": np.array(fields[4:7]) / 1000.0,
            "acceleration_m_s2": np.array(fields[7:10]) / 1000.0, "yaw_rad": 2.0 * np.arctan2(qz, qw)}


def test_ground_loop_over_cflib_sends_full_state_setpoints(crazyflie):
    """The loop flies a short emulation through cflib: an ideal vehicle (the pose is the last setpoint) fed as
    an external position source; every full-state packet cflib sends decodes to the loop's setpoint."""
    from sim_core.flight.crazyflie_link import CrazyflieLink

    cf, firmware = crazyflie
    spec = json.loads((Path(__file__).resolve().parents[1] / "examples/satellite/v_bar_approach_6u.json").read_text())
    spec["lab"]["time_scale"] = 30.0 / 2840.0
    spec["satellite"]["maneuver"].update(start_along_track_m=-100, end_along_track_m=-20)
    spec["satellite"]["duration_s"] = 190.0  # 2 s in the lab
    state = {"p": np.zeros(3), "v": np.zeros(3), "t": time.monotonic()}

    def mocap() -> Pose:
        """A point-mass vehicle: the last full-state setpoint's acceleration plus stiff feedback onto its state."""
        with firmware.lock:
            last = next((d for _, port, _, d in reversed(firmware.sent)
                         if port == CRTPPort.COMMANDER_GENERIC and d[0] == TYPE_FULL_STATE), None)
        now = time.monotonic()
        dt, state["t"] = min(now - state["t"], 0.05), now
        if last is not None:
            sp = full_state(last)
            a = sp["acceleration_m_s2"] + 25.0 * (sp["position_m"] - state["p"]) + 10.0 * (sp["velocity_m_s"] - state["v"])
            state["p"] = state["p"] + state["v"] * dt + 0.5 * a * dt * dt
            state["v"] = state["v"] + a * dt
        return Pose(now, 0.0, state["p"].copy(), state["v"].copy(), np.array([1.0, 0.0, 0.0, 0.0]))

    plan = build_plan(MappingRequest.model_validate(spec),
                      LoopSettings(takeoff_s=0.5, approach_s=0.5, settle_s=0.2, hold_s=0.2, probe_s=0.3,
                                   land_wait_s=0.0, settle_tolerance_m=0.01))
    link = CrazyflieLink(cf, pose_source=mocap)
    result = GroundLoop(plan, link).run()
    assert result.outcome == "complete", result.reason
    setpoints = [(t, full_state(d)) for t, port, _, d in firmware.sent
                 if port == CRTPPort.COMMANDER_GENERIC and d[0] == TYPE_FULL_STATE]
    assert len(setpoints) == result.setpoints_sent
    rows = result.rows["setpoint_position_m"]
    decoded = np.array([sp["position_m"] for _, sp in setpoints])
    nearest = np.min(np.abs(decoded[None, :, :] - rows[:, None, :]).max(axis=2), axis=1)
    assert np.all(nearest < 0.001)  # cflib truncates to whole millimetres on the wire
    accelerations = np.array([sp["acceleration_m_s2"] for _, sp in setpoints])
    assert np.abs(accelerations).max() > 0.01  # the satellite's acceleration is fed forward
    assert result.link["round_trip_probes"] > 0 and result.link["latency_ms_p50"] >= 0
    # the landing: the low-level stream is released, then the high-level commander lands
    assert firmware.log[-1] == "land"
    print("cflib loop", json.dumps(result.link))


def trajectory_memory(cf):
    """cflib's trajectory memory element, registered for write callbacks as cflib's memory discovery does."""
    memory = TrajectoryMemory(TRAJECTORY_MEMORY_ID, MemoryElement.TYPE_TRAJ, 4096, cf.mem)
    cf.mem.mem_write_cb.add_callback(memory.write_done)
    cf.mem.mem_write_failed_cb.add_callback(memory.write_failed)
    return memory


@functools.lru_cache(maxsize=1)
def _circle(duration_s: float):
    from sim_core.flight.export import fit_scenario
    from sim_core.scenario import load_scenario

    scenario = load_scenario({"reference": {"type": "circle", "radius_m": 3.0, "period_s": 30.0, "center_m": [0, 0, 1.5]},
                              "controller": {"type": "lqr"}, "duration_s": duration_s})
    return cfexport.flight_of(fit_scenario(scenario).polynomial)[0]


def test_reupload_never_writes_the_flying_or_held_trajectory(crazyflie):
    """A 200 s flight of several uploads flown through cflib's own high-level commander and trajectory memory:
    no write touches the active trajectory's bytes, and each upload starts as the previous ends."""
    cf, firmware = crazyflie
    flight = _circle(200.0)
    uploads = cfexport.build_uploads(flight, pieces_per_upload=10)
    assert len(uploads) >= 3 and all(up.pieces <= cfexport.HALF_MEMORY_PIECES for up in uploads)
    assert {up.offset for up in uploads} == {0, cfexport.HALF_MEMORY_BYTES}
    memory = trajectory_memory(cf)
    clock = {"t": 0.0}
    FirmwareDouble.clock = staticmethod(lambda: clock["t"])
    try:
        def sleep(dt: float) -> None:
            clock["t"] += max(0.0, dt)

        start = flight.evaluate(np.array([flight.start_s]))[0]
        held = cfexport.fly_uploads(cf.high_level_commander, cfexport.memory_writer(memory), uploads, start,
                                    cfexport.FlightPlan(), clock=lambda: clock["t"], sleep=sleep, log=lambda m: None)
    finally:
        FirmwareDouble.clock = staticmethod(time.monotonic)
    assert firmware.overlaps == []
    assert held["held_s"] == 0.0
    starts = [t for t, port, _, d in firmware.sent if port == CRTPPort.SETPOINT_HL and d[0] in (5, 13)]
    gaps = np.diff(starts)
    assert np.allclose(gaps, [up.duration_s for up in uploads[:-1]])  # no hold at the boundaries
    # what is in memory at the end is the last two uploads, bit for bit
    for up in uploads[-2:]:
        assert bytes(firmware.memory[up.offset:up.offset + len(up.data)]) == up.data
    print("high-level commander sequence:", firmware.log)


def test_old_single_buffer_order_is_what_the_double_checks_catch(crazyflie):
    """The check is not vacuous: writing the next upload at offset 0 while the vehicle holds the end of the
    previous one (the old order) is reported as an overlap."""
    cf, firmware = crazyflie
    flight = _circle(200.0)
    uploads = cfexport.build_uploads(flight, pieces_per_upload=10)
    memory = trajectory_memory(cf)
    commander = cf.high_level_commander
    for up in uploads[:2]:
        memory.trajectory = list(up.trajectory)
        assert memory.write_data_sync(start_addr=0)
        commander.define_trajectory(up.trajectory_id, 0, up.pieces)
        commander.start_trajectory(up.trajectory_id, 1.0)
    assert firmware.overlaps
