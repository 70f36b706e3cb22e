"""A software vehicle: quadsat's own simulator stepped in real time behind a MAVLink endpoint, as PX4 SITL.

``quadsat vehicle-sim SPEC --mavlink udpout:127.0.0.1:14540`` lets ``quadsat fly-loop`` (or
``quadsat fly mavlink``) be tried without hardware. The vehicle is the scenario's (plant, its own
position controller, wind, gusts, sensor noise); it is stepped by the project's compiled loop
(:func:`sim_core.integrate.run_batch`, one member, one control period per call, the state, the
controller's memory and the gust filter carried from call to call), with the latest setpoint held
between messages as PX4 holds its trajectory setpoint. It speaks enough of PX4's MAVLink:

- sends ``HEARTBEAT`` (1 Hz; ``MAV_AUTOPILOT_PX4``, armed flag, PX4 custom mode),
  ``LOCAL_POSITION_NED`` and ``ATTITUDE_QUATERNION`` (``telemetry_rate_hz``, the pose with the
  scenario's sensor noise), ``COMMAND_ACK``, and answers ``TIMESYNC``;
- takes ``MAV_CMD_COMPONENT_ARM_DISARM``, ``MAV_CMD_DO_SET_MODE`` (OFFBOARD only while setpoints
  stream, as PX4), ``SET_POSITION_TARGET_LOCAL_NED`` and ``MAV_CMD_NAV_LAND``; without setpoints
  for :data:`OFFBOARD_LOSS_S` in OFFBOARD it lands (PX4's offboard-loss failsafe);
- rests on the floor (z = home height) while disarmed or on the ground, and disarms on touching down
  after a landing.

``link_delay_s`` holds every message, both ways, that long before it is handled or sent.
"""
from __future__ import annotations

import heapq
import itertools
import math
import threading
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from sim_core.flight.mavlink import NedConvention
from sim_core.layout import X_POSITION, X_QUATERNION, X_ROTOR_SPEED, X_VELOCITY

if TYPE_CHECKING:
    from sim_core.scenario import Scenario

OFFBOARD_LOSS_S = 1.0
"""PX4's ``COM_OF_LOSS_T``: OFFBOARD without setpoints this long lands (s)."""
SETPOINT_FRESH_S = 0.5
"""OFFBOARD is accepted only if a setpoint came within this (s)."""
LAND_SPEED_M_S = 0.5
"""Descent speed in AUTO.LAND (m/s)."""
PX4_MAIN_OFFBOARD = 6
PX4_MAIN_POSCTL = 3
PX4_MAIN_AUTO = 4
PX4_SUB_AUTO_LAND = 6
MAX_CATCH_UP = 20
"""Control periods the software vehicle computes at once to catch up with the wall clock."""
VEHICLE_SYSTEM = 1
VEHICLE_COMPONENT = 1


class Stepper:
    """One scenario's vehicle advanced one control period at a time by the compiled simulator.

    Parameters
    ----------
    scenario : Scenario
        Plant, controller, disturbances, rates and seed. Its reference is not used: each step is
        given the setpoint to track. A satellite reference's in-the-loop vector is switched off
        (the satellite's law runs on the ground).
    """

    def __init__(self, scenario: Scenario) -> None:
        from sim_core.integrate import ACCUMULATOR_SIZE, BatchArrays
        from sim_core.simulate import RECORD_SIZE, build_controller, pack_batch

        self.scenario = scenario
        controller = build_controller(scenario)
        packed = pack_batch([scenario], [controller])
        packed.emulation[:] = 0.0  # the vehicle tracks what it is sent
        self.packed = packed
        self.substeps = scenario.substeps
        self.dt = scenario.physics_dt_s
        self.period_s = self.substeps * self.dt
        self._acc = np.zeros((1, ACCUMULATOR_SIZE))
        self._status = np.zeros((1, 2))
        self._arrays = BatchArrays(packed.state, packed.plant, packed.nominal, packed.disturbances, packed.seeds,
                                   packed.kinds, packed.parameters, packed.parameter_index, packed.memory,
                                   packed.gust, packed.emulation, packed.emulation_memory, self._acc, self._status)
        self._rec = np.zeros((1, 2, RECORD_SIZE))
        self._sat = np.zeros((1, 2, 3))
        self._ref = np.zeros((1, self.substeps + 1, 15))
        self.steps = 0
        self._initial_memory = packed.memory.copy()
        single_thread()


    @property
    def state(self) -> np.ndarray:
        """(17,) ``[p, v, q, ω, Ω]`` of the vehicle (lab), a view: the caller may place it (e.g. on the floor)."""
        return self.packed.state[0]

    def reset_controller(self) -> None:
        """Clear the controller's memory (integrators) as a flight stack does on arming."""
        self.packed.memory[:] = self._initial_memory

    def warm_up(self) -> None:
        """Load (or compile) the compiled loop with one step on the current state, then restore everything it changed.

        A first call may take from a second (loading numba's cache) to minutes (compiling); a
        real-time vehicle must not take it in its first control period.
        """
        p = self.packed
        saved = [a.copy() for a in (p.state, p.memory, p.gust, p.emulation_memory, self._acc, self._status)]
        reference = np.zeros(15)
        reference[0:3] = p.state[0, 0:3]
        reference[11] = 1.0
        self.step(reference)
        for target, value in zip((p.state, p.memory, p.gust, p.emulation_memory, self._acc, self._status), saved):
            target[...] = value
        self.steps = 0

    def step(self, reference: np.ndarray) -> str | None:
        """Advance one control period tracking ``reference`` (15,) held over it; the divergence reason, if any."""
        from sim_core.integrate import DIVERGENCE_REASONS, ChunkArrays, run_batch

        self._ref[0, :, :] = reference
        chunk = ChunkArrays(self._ref, self._rec, self._sat, self.dt, self.substeps, max(1, self.steps), 1,
                            self.substeps, self.packed.limits.copy())
        run_batch(self._arrays, chunk)
        self.steps += 1
        code = int(self._status[0, 0])
        if code:
            self._status[0] = (0.0, np.nan)
            return DIVERGENCE_REASONS.get(code, f"code {code}")
        return None


def single_thread() -> None:
    """Run the compiled loop on the calling thread only (numba's setting is per thread).

    One member has nothing to share between threads, and starting the parallel loop's workers
    costs far more than the step: ``bench/bench_vehicle_step.py`` measured 0.065 ms a control
    period on one thread against 2.1 ms with two (32x) on the shared two-core machine, and up to
    39 ms with two under heavier load.
    """
    import numba

    numba.set_num_threads(1)


class _Delayed:
    """Messages held for the link delay (a heap of (release time, order, item))."""

    def __init__(self, delay_s: float) -> None:
        self.delay_s = delay_s
        self._heap: list[tuple[float, int, Any]] = []
        self._order = itertools.count()

    def put(self, now: float, item: Any) -> None:
        """Hold ``item`` until ``now`` plus the delay."""
        heapq.heappush(self._heap, (now + self.delay_s, next(self._order), item))

    def due(self, now: float) -> list[Any]:
        """The items whose time has come, in order."""
        out = []
        while self._heap and self._heap[0][0] <= now:
            out.append(heapq.heappop(self._heap)[2])
        return out


class SoftwareVehicle:
    """The simulated vehicle behind a MAVLink connection (see the module's description).

    Parameters
    ----------
    scenario : Scenario
        The vehicle (plant, controller, disturbances, control rate, seed).
    connection : str
        pymavlink connection string; ``udpout:127.0.0.1:14540`` sends to a ground station listening there.
    home_m : sequence of 3 floats
        Where it stands when it starts (lab, m); z is the floor.
    link_delay_s : float
        Added delay of every message, each way (s).
    telemetry_rate_hz : float
        Rate of ``LOCAL_POSITION_NED`` and ``ATTITUDE_QUATERNION`` (Hz).
    convention : NedConvention, optional
        Lab ↔ local NED (as the ground station's).
    clock : callable
        Monotonic clock (s).
    """

    def __init__(self, scenario: Scenario, connection: str, home_m: tuple[float, float, float] = (0.0, 0.0, 0.0),
                 link_delay_s: float = 0.0, telemetry_rate_hz: float = 100.0,
                 convention: NedConvention | None = None, clock: Callable[[], float] = time.monotonic,
                 log: Callable[[str], None] = lambda _m: None) -> None:
        if not (0.0 <= link_delay_s <= 5.0 and math.isfinite(link_delay_s)):
            from sim_core.errors import ParameterError

            raise ParameterError("link_delay_s", f"must be 0 to 5 s, got {link_delay_s!r}")
        if not (0.0 < telemetry_rate_hz <= 1000.0):
            from sim_core.errors import ParameterError

            raise ParameterError("telemetry_rate_hz", f"must be in (0, 1000] Hz, got {telemetry_rate_hz!r}")
        self.scenario = scenario
        self.connection = connection
        self.home = np.asarray(home_m, dtype=float)
        self.convention = convention or NedConvention()
        self.clock = clock
        self.log = log
        self.stepper = Stepper(scenario)
        self.stepper.warm_up()
        self.telemetry_period_s = 1.0 / telemetry_rate_hz
        self.outgoing = _Delayed(link_delay_s)
        self.incoming = _Delayed(link_delay_s)
        noise = scenario.disturbances
        self._noise = (noise.position_noise_m, noise.velocity_noise_m_s)
        self._rng = np.random.default_rng(scenario.seed + 1)
        self.armed = False
        self.mode = "POSCTL"
        self.airborne = False
        self.setpoint: np.ndarray | None = None  # (15,) lab reference
        self.setpoint_time = -math.inf
        self.land_from: np.ndarray | None = None
        self.land_started = 0.0
        self.events: list[tuple[float, str]] = []
        self.received: dict[str, int] = {}
        self.setpoints: list[tuple[float, np.ndarray]] = []  # (time handled, lab reference) of every setpoint
        self.land_commands: list[float] = []                 # times a LAND command was handled
        self.last_sent_s = -math.inf                         # when the last message went out
        self.mute = False                                    # True: send nothing (a vehicle that died)
        self.master: Any = None
        self._boot = clock()
        self._rest()

    # -- the vehicle
    def _rest(self) -> None:
        """Stand on the floor at the home position, level, rotors at hover speed, at rest."""
        x = self.stepper.state
        x[:] = self.scenario.initial_vector()
        x[X_POSITION:X_POSITION + 3] = self.home
        x[X_VELOCITY:X_VELOCITY + 3] = 0.0
        x[X_QUATERNION:X_QUATERNION + 4] = (1.0, 0.0, 0.0, 0.0)
        x[X_QUATERNION + 4:X_ROTOR_SPEED] = 0.0

    def _event(self, text: str) -> None:
        self.events.append((self.clock(), text))
        self.log(text)

    def _time_boot_ms(self) -> int:
        return int((self.clock() - self._boot) * 1000.0) & 0xFFFFFFFF

    def _reference(self, now: float) -> np.ndarray | None:
        """What the vehicle's controller tracks now (None: it rests)."""
        if self.mode == "AUTO.LAND" and self.land_from is not None:
            ref = np.zeros(15)
            down = max(self.home[2], self.land_from[2] - LAND_SPEED_M_S * (now - self.land_started))
            ref[0:3] = (self.land_from[0], self.land_from[1], down)
            ref[5] = -LAND_SPEED_M_S if down > self.home[2] else 0.0
            ref[9] = self.land_from[3]
            ref[11], ref[14] = math.cos(0.5 * ref[9]), math.sin(0.5 * ref[9])
            return ref
        if self.mode == "OFFBOARD" and self.armed and self.setpoint is not None:
            return self.setpoint
        if self.armed and self.airborne and self.setpoint is not None:  # hold the last setpoint's position
            ref = self.setpoint.copy()
            ref[3:9] = 0.0
            return ref
        return None

    def _start_land(self, why: str) -> None:
        if self.mode == "AUTO.LAND":
            return
        x = self.stepper.state
        yaw = math.atan2(2.0 * (x[6] * x[9] + x[7] * x[8]), 1.0 - 2.0 * (x[8] ** 2 + x[9] ** 2))
        self.land_from = np.array([x[0], x[1], x[2], yaw])
        self.land_started = self.clock()
        self.mode = "AUTO.LAND"
        self._event(f"AUTO.LAND ({why})")

    def step(self, now: float) -> None:
        """One control period of the vehicle."""
        if self.mode == "OFFBOARD" and now - self.setpoint_time > OFFBOARD_LOSS_S:
            self._start_land("offboard setpoints lost")
        ref = self._reference(now)
        x = self.stepper.state
        if ref is None or not self.armed:
            self._rest_on(x)
            return
        reason = self.stepper.step(ref)
        if reason is not None:
            self._event(f"diverged: {reason}")
            self.armed = False
            self._rest()
            return
        if x[2] > self.home[2] + 0.05:
            self.airborne = True
        if x[2] <= self.home[2]:  # the floor
            x[2] = self.home[2]
            if x[5] < 0:
                x[3:6] = 0.0
            if self.mode == "AUTO.LAND" and self.airborne:
                self.armed = False
                self.airborne = False
                self.mode = "POSCTL"
                self._event("landed, disarmed")
                self._rest_on(x)

    def _rest_on(self, x: np.ndarray) -> None:
        x[X_VELOCITY:X_VELOCITY + 3] = 0.0
        x[X_QUATERNION + 4:X_ROTOR_SPEED] = 0.0
        x[2] = max(x[2], self.home[2]) if self.airborne else self.home[2]

    # -- MAVLink
    def _custom_mode(self) -> int:
        if self.mode == "OFFBOARD":
            return PX4_MAIN_OFFBOARD << 16
        if self.mode == "AUTO.LAND":
            return (PX4_MAIN_AUTO << 16) | (PX4_SUB_AUTO_LAND << 24)
        return PX4_MAIN_POSCTL << 16

    def _queue(self, msg: Any, now: float) -> None:
        self.outgoing.put(now, msg)

    def _telemetry(self, now: float) -> None:
        x = self.stepper.state
        p, v = x[0:3].copy(), x[3:6].copy()
        if self._noise[0] > 0:
            p += self._noise[0] * self._rng.standard_normal(3)
        if self._noise[1] > 0:
            v += self._noise[1] * self._rng.standard_normal(3)
        c = self.convention
        pn, vn = c.position(p), c.vector(v)
        q = c.attitude(x[6:10])
        boot = self._time_boot_ms()
        self._queue(mavlink2.MAVLink_local_position_ned_message(boot, *(float(a) for a in pn), *(float(a) for a in vn)), now)
        w = x[10:13]
        frd = (float(w[0]), float(-w[1]), float(-w[2]))
        self._queue(mavlink2.MAVLink_attitude_quaternion_message(boot, *(float(a) for a in q), *frd), now)

    def _heartbeat(self, now: float) -> None:
        base = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mavlink2.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
        state = mavlink2.MAV_STATE_ACTIVE if self.armed else mavlink2.MAV_STATE_STANDBY
        self._queue(mavlink2.MAVLink_heartbeat_message(mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_PX4, base,
                                                       self._custom_mode(), state, 3), now)

    def _ack(self, command: int, result: int, now: float) -> None:
        self._queue(mavlink2.MAVLink_command_ack_message(command, result), now)

    def handle(self, msg: Any, now: float) -> None:
        """React to one (delayed) message from the ground station."""
        kind = msg.get_type()
        self.received[kind] = self.received.get(kind, 0) + 1
        if kind == "SET_POSITION_TARGET_LOCAL_NED":
            c = self.convention
            ref = np.zeros(15)
            ref[0:3] = c.position_to_lab(np.array([msg.x, msg.y, msg.z]))
            ref[3:6] = c.vector_to_lab(np.array([msg.vx, msg.vy, msg.vz]))
            ref[6:9] = c.vector_to_lab(np.array([msg.afx, msg.afy, msg.afz]))
            yaw = float(c.yaw_to_lab(msg.yaw))
            ref[9] = yaw
            ref[11], ref[14] = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
            self.setpoint = ref
            self.setpoint_time = now
            self.setpoints.append((now, ref))
        elif kind == "COMMAND_LONG":
            cmd = msg.command
            if cmd == mavlink2.MAV_CMD_COMPONENT_ARM_DISARM:
                if msg.param1 >= 0.5:
                    if not self.armed:
                        self.armed = True
                        self.stepper.reset_controller()
                        self._event("armed")
                else:
                    self.armed = False
                    self.mode = "POSCTL"
                    self._event("disarmed")
                self._ack(cmd, mavlink2.MAV_RESULT_ACCEPTED, now)
            elif cmd == mavlink2.MAV_CMD_DO_SET_MODE:
                main = int(msg.param2)
                if main == PX4_MAIN_OFFBOARD:
                    if now - self.setpoint_time <= SETPOINT_FRESH_S:
                        self.mode = "OFFBOARD"
                        self._event("OFFBOARD")
                        self._ack(cmd, mavlink2.MAV_RESULT_ACCEPTED, now)
                    else:
                        self._ack(cmd, mavlink2.MAV_RESULT_DENIED, now)
                elif main == PX4_MAIN_AUTO and int(msg.param3) == PX4_SUB_AUTO_LAND:
                    self._start_land("mode LAND")
                    self._ack(cmd, mavlink2.MAV_RESULT_ACCEPTED, now)
                else:
                    self._ack(cmd, mavlink2.MAV_RESULT_UNSUPPORTED, now)
            elif cmd == mavlink2.MAV_CMD_NAV_LAND:
                self.land_commands.append(now)
                self._start_land("MAV_CMD_NAV_LAND")
                self._ack(cmd, mavlink2.MAV_RESULT_ACCEPTED, now)
            else:
                self._ack(cmd, mavlink2.MAV_RESULT_UNSUPPORTED, now)
        elif kind == "TIMESYNC" and msg.tc1 == 0:
            boot_ns = int((now - self._boot) * 1e9) + 1
            self._queue(mavlink2.MAVLink_timesync_message(boot_ns, msg.ts1), now)

    def run(self, stop: threading.Event | None = None, duration_s: float | None = None,
            on_ready: Callable[[], None] | None = None) -> dict[str, Any]:
        """Serve the connection in real time until ``stop`` is set or ``duration_s`` passes; a summary."""
        from pymavlink import mavutil

        from sim_core.flight.mavlink import use_mavlink2

        use_mavlink2()

        self.master = mavutil.mavlink_connection(self.connection, source_system=VEHICLE_SYSTEM,
                                                 source_component=VEHICLE_COMPONENT)
        stop = stop or threading.Event()
        single_thread()
        start = self.clock()
        next_step = start
        next_telemetry = start
        next_heartbeat = start
        steps = 0
        late = 0
        period = self.stepper.period_s
        if on_ready is not None:
            on_ready()
        try:
            while not stop.is_set():
                now = self.clock()
                if duration_s is not None and now - start > duration_s:
                    break
                while True:
                    msg = self.master.recv_match(blocking=False)
                    if msg is None:
                        break
                    if msg.get_type() != "BAD_DATA":
                        self.incoming.put(now, msg)
                for msg in self.incoming.due(now):
                    self.handle(msg, now)
                due = int((now - start) / period) + 1 - steps
                if due > 0:
                    # real time: catch up on the periods a busy machine delayed (at most MAX_CATCH_UP at once);
                    # what is beyond is skipped (the vehicle's time then lags the wall clock) and counted
                    if due > MAX_CATCH_UP:
                        late += due - MAX_CATCH_UP
                        start += (due - MAX_CATCH_UP) * period
                        due = MAX_CATCH_UP
                    for _ in range(due):
                        self.step(now)
                        steps += 1
                    next_step = start + steps * period
                if now >= next_telemetry:
                    self._telemetry(now)
                    next_telemetry = max(next_telemetry + self.telemetry_period_s, now)
                if now >= next_heartbeat:
                    self._heartbeat(now)
                    next_heartbeat += 1.0
                for msg in self.outgoing.due(now):
                    if not self.mute:
                        self.master.mav.send(msg)
                        self.last_sent_s = self.clock()
                wake = min(next_step, next_telemetry, next_heartbeat)
                time.sleep(max(0.0, min(wake - self.clock(), 0.002)))
        finally:
            self.master.close()
        return {"steps": steps, "steps_late": late, "events": self.events, "received": dict(self.received)}
