"""The satellite in the loop on a real quadrotor: a real-time ground-station loop (docs/DESIGN.md §13.1).

Every control period the loop reads the vehicle's newest pose from a :class:`VehicleLink`, predicts
it forward over the link's measured delay, runs the satellite's compiled law (the same
``satellite_command`` the simulator runs, through :func:`satellite_law`) and sends the setpoint it
produces: the measured position and velocity (so the vehicle adds no stiffness of its own) with the
satellite's scaled acceleration as feed-forward and the satellite's heading. Before that it takes
off and approaches the start point, and it lands when the pose is older than a limit, the link
drops, the vehicle leaves the lab's volume (after holding at the boundary) or the operator stops it.

The loop itself is pure: it talks to the vehicle only through the link (MAVLink:
:mod:`sim_core.flight.mavlink_link`, Crazyflie: :mod:`sim_core.flight.crazyflie_link`), reads time
from an injected clock and waits with an injected sleep, so tests run it against a software
vehicle on loopback (:mod:`sim_core.flight.vehicle_sim`).
"""
from __future__ import annotations

import dataclasses
import functools
import math
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
from numpy.typing import NDArray

from sim_core.dynamics import FULL_STATE_SIZE

if TYPE_CHECKING:
    from sim_core.satellite.specification import LabSpec, MappingRequest
    from sim_core.scenario import Scenario
    from sim_core.simulate import RunResult

Array = NDArray[np.float64]


# --- the satellite law, through one adapter ------------------------------------------------------------
# Everything this module needs from the satellite emulation goes through the functions of this block,
# so the emulation's modules can be reorganised by re-pointing them here.

def satellite_law(seen: Array, planned: Array, emulation: Array, memory: Array, control_period_s: float,
                  setpoint_out: Array, thrust_out: Array, delta_v_out: Array) -> bool:
    """One control step of the emulated satellite's compiled GNC (the simulator's own law).

    Parameters
    ----------
    seen : ndarray (17,)
        Measured quadrotor state ``[p, v, q, ω, Ω]`` (lab; ω and Ω may be zero).
    planned : ndarray (15,)
        The planned maneuver at this step, scaled to the lab (reference layout).
    emulation : ndarray
        The emulation vector (:func:`emulation_parameters`).
    memory : ndarray
        The law's memory (:func:`emulation_memory`), updated in place.
    control_period_s : float
        Lab time since the previous step (s).
    setpoint_out : ndarray (15,)
        Written: the reference the vehicle flies (position, velocity, acceleration, yaw, yaw rate).
    thrust_out : ndarray (3,)
        Written: the satellite's commanded thrust in LVLH after saturation (N).
    delta_v_out : ndarray (3,)
        Written: velocity change the delivered thrust gives over this step (m/s, orbit).

    Returns
    -------
    bool
        Whether the thrust saturated on some body axis.
    """
    from sim_core.satellite.in_the_loop import satellite_command

    return bool(satellite_command(seen, planned, emulation, memory, float(control_period_s), setpoint_out,
                                  thrust_out, delta_v_out))


def emulation_parameters(scenario: Scenario) -> Array:
    """The emulation vector of an emulation scenario (its satellite reference's)."""
    return np.array(scenario.reference.emulation_vector(), dtype=float)


def emulation_memory() -> Array:
    """A fresh memory for :func:`satellite_law`."""
    from sim_core.satellite.in_the_loop import EMULATION_MEMORY_SIZE

    return np.zeros(EMULATION_MEMORY_SIZE)


def in_the_loop(emulation: Array) -> bool:
    """Whether the vector asks for the satellite in the loop (not a replay of the plan)."""
    from sim_core.satellite.in_the_loop import E_MODE

    return bool(emulation[E_MODE] > 0.5)


def loop_gains(emulation: Array) -> dict[str, Any]:
    """What the stability check needs of the satellite's GNC: gain K (3, 6), mass, mean motion, λ_T."""
    from sim_core.satellite import in_the_loop as law

    return {"gain": emulation[law.E_GAIN:law.E_GAIN + 18].reshape(3, 6).copy(),
            "mass_kg": float(emulation[law.E_MASS_MODEL]), "mean_motion_rad_s": float(emulation[law.E_MEAN_MOTION]),
            "time_scale": float(emulation[law.E_TIME_SCALE]), "feedback": bool(emulation[law.E_FEEDBACK] > 0.5)}


def emulation_block(scenario: Scenario, run: RunResult) -> dict[str, Any]:
    """The ``emulation`` block of a flown run: the same code ``quadsat map --emulate`` reports with."""
    return scenario.reference.extra_metrics(run)["emulation"]


# --- what the loop exchanges with a vehicle --------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class Pose:
    """A measured vehicle state, lab frame (z up).

    ``received_s`` is the ground clock (s) when it arrived, ``age_s`` how old it already was then
    (sample to receipt, from the link's clock synchronisation; 0 when the link cannot tell).
    """

    received_s: float
    age_s: float
    position_m: Array
    velocity_m_s: Array
    quaternion: Array  # scalar first, body → lab

    @property
    def sample_s(self) -> float:
        """Ground-clock time the pose was measured (s)."""
        return self.received_s - self.age_s


@dataclasses.dataclass(frozen=True)
class Setpoint:
    """What the vehicle is asked to fly, lab frame: position (m), velocity (m/s), acceleration (m/s²), yaw (rad), yaw rate (rad/s)."""

    position_m: Array
    velocity_m_s: Array
    acceleration_m_s2: Array
    yaw_rad: float
    yaw_rate_rad_s: float = 0.0

    @classmethod
    def hold(cls, position_m: Array, yaw_rad: float) -> Setpoint:
        """Hold still at ``position_m`` with heading ``yaw_rad``."""
        return cls(np.asarray(position_m, dtype=float).copy(), np.zeros(3), np.zeros(3), float(yaw_rad))


class VehicleLink(Protocol):
    """What the ground loop needs of a link to a vehicle (MAVLink, cflib, or a test double)."""

    name: str

    def open(self, timeout_s: float) -> None:
        """Connect; raise :class:`LinkError` if the vehicle does not answer within ``timeout_s``."""

    def poll(self) -> Pose | None:
        """Read what arrived; the newest pose so far (None before the first)."""

    def send(self, setpoint: Setpoint) -> None:
        """Send one setpoint."""

    def request_engage(self) -> None:
        """Ask the vehicle to arm and follow setpoints (PX4 OFFBOARD, ArduPilot GUIDED); called repeatedly."""

    def engaged(self) -> bool:
        """Whether the vehicle is armed and follows the setpoints."""

    def probe(self) -> None:
        """Send one round-trip probe (MAVLink TIMESYNC, CRTP echo)."""

    def alive(self) -> bool:
        """False once the link has dropped (no heartbeat within its timeout, radio lost)."""

    def land(self) -> None:
        """Command a landing at the current position (sent more than once where the link may drop a packet)."""

    def landed(self) -> bool:
        """Whether the vehicle reports it has landed (disarmed)."""

    def statistics(self) -> dict[str, Any]:
        """``round_trip_s`` (list), ``messages_received``, ``messages_lost``, ``send_latency_s`` (one-way estimate)."""

    def close(self) -> None:
        """Release the link."""


class LinkError(RuntimeError):
    """The link could not be opened or the vehicle refused a command."""


# --- settings and the plan -----------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class LoopSettings:
    """How the ground loop flies.

    Attributes
    ----------
    rate_hz : float
        Setpoint rate (Hz); the satellite law runs at it.
    max_pose_age_s : float
        Land when the newest pose is older than this (s).
    takeoff_s, approach_s, settle_s : float
        Climb to the start height, go to the start point, and hold there before the maneuver (s).
    settle_tolerance_m, settle_max_s : float
        After ``settle_s``, hold on until the vehicle is this close to the start point and five times
        this slow (m, m/s), at most ``settle_max_s`` more (s).
    hold_s : float
        Hold at the geofence boundary (or at the end) before landing (s).
    geofence_margin_m : float
        Distance beyond the lab's volume tolerated before the fence acts (m).
    compensate_latency : bool
        Predict the pose forward over the measured pose age and send latency.
    vehicle_lag_s : float
        The vehicle's own delay from acceleration command to acceleration (s), for the stability check.
    min_phase_margin_deg : float
        Refuse before take-off when the satellite loop's phase margin with the uncompensated delay falls below it.
    probe_s : float
        Time spent measuring the link before take-off (s).
    connect_timeout_s, engage_timeout_s : float
        Wait for the first pose, and for arming and the offboard mode (s).
    land_wait_s : float
        After LAND, wait this long for the vehicle to report it has landed (s).
    force : bool
        Fly although the stability check refuses.
    """

    rate_hz: float = 50.0
    max_pose_age_s: float = 0.25
    takeoff_s: float = 3.0
    approach_s: float = 4.0
    settle_s: float = 1.0
    settle_tolerance_m: float = 0.002
    settle_max_s: float = 5.0
    hold_s: float = 1.0
    geofence_margin_m: float = 0.0
    compensate_latency: bool = True
    vehicle_lag_s: float = 0.086
    min_phase_margin_deg: float = 30.0
    probe_s: float = 1.0
    connect_timeout_s: float = 10.0
    engage_timeout_s: float = 10.0
    land_wait_s: float = 10.0
    force: bool = False

    def __post_init__(self) -> None:
        checks = {"rate_hz": 0 < self.rate_hz <= 500, "max_pose_age_s": 0 < self.max_pose_age_s <= 5,
                  "takeoff_s": 0 < self.takeoff_s <= 60, "approach_s": 0 < self.approach_s <= 120,
                  "settle_s": 0 <= self.settle_s <= 60, "settle_tolerance_m": 0 < self.settle_tolerance_m <= 1,
                  "settle_max_s": 0 <= self.settle_max_s <= 120, "hold_s": 0 <= self.hold_s <= 60,
                  "geofence_margin_m": 0 <= self.geofence_margin_m <= 5, "vehicle_lag_s": 0 <= self.vehicle_lag_s <= 2,
                  "min_phase_margin_deg": 0 <= self.min_phase_margin_deg < 90, "probe_s": 0 <= self.probe_s <= 30,
                  "connect_timeout_s": 0 < self.connect_timeout_s <= 600,
                  "engage_timeout_s": 0 < self.engage_timeout_s <= 600, "land_wait_s": 0 <= self.land_wait_s <= 600}
        for name, ok in checks.items():
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and ok):
                from sim_core.errors import ParameterError

                raise ParameterError(name, f"out of range: {value!r}")


@dataclasses.dataclass
class LoopPlan:
    """What the loop flies: the emulation scenario, its planned lab reference at the loop's steps, the law's vector."""

    request: MappingRequest
    scenario: Scenario
    settings: LoopSettings
    emulation: Array
    planned: Array      # (K + 1, 15) planned lab reference at the loop's steps
    time_s: Array       # (K + 1,) lab times of the steps from the maneuver's start

    @property
    def lab(self) -> LabSpec:
        return self.scenario.reference.lab

    @property
    def duration_s(self) -> float:
        return float(self.scenario.duration_s)

    @property
    def start_position_m(self) -> Array:
        return self.planned[0, 0:3].copy()

    @property
    def start_yaw_rad(self) -> float:
        from sim_core.trajectories.base import REF_YAW

        return float(self.planned[0, REF_YAW])

    def geofence(self) -> tuple[Array, Array]:
        """Lower and upper corners of the fence: the lab's volume widened by the margin (m)."""
        margin = self.settings.geofence_margin_m
        return (np.asarray(self.lab.volume_min_m, dtype=float) - margin,
                np.asarray(self.lab.volume_max_m, dtype=float) + margin)


def build_plan(request: MappingRequest, settings: LoopSettings | None = None, controller: Any = "integral_lqr") -> LoopPlan:
    """The plan of a mapping request: the emulation scenario ``quadsat map --emulate`` flies, sampled at the loop's rate.

    Raises
    ------
    ParameterError, pydantic.ValidationError
        An invalid request.
    """
    from sim_core.satellite.emulation import emulation_scenario

    settings = settings or LoopSettings()
    scenario = emulation_scenario(request, controller=controller)
    steps = int(math.floor(scenario.duration_s * settings.rate_hz + 1e-9))
    t = np.arange(steps + 1) / settings.rate_hz
    planned = np.ascontiguousarray(scenario.reference.sample(t))
    return LoopPlan(request, scenario, settings, emulation_parameters(scenario), planned, t)


def warm_up(plan: LoopPlan) -> None:
    """Run the compiled law once on copies (loading it from numba's cache takes longer than a control period)."""
    seen = np.zeros(FULL_STATE_SIZE)
    seen[6] = 1.0
    out = np.empty(plan.planned.shape[1])
    satellite_law(seen, plan.planned[0].copy(), plan.emulation.copy(), emulation_memory(), 1.0 / plan.settings.rate_hz,
                  out, np.zeros(3), np.zeros(3))


# --- the stability check -----------------------------------------------------------------------------------

def stability_check(plan: LoopPlan, delay_s: float, jitter_s: float = 0.0) -> dict[str, Any]:
    """The satellite loop's margin against the vehicle's and the link's delay (lab time).

    The satellite's GNC closes its loop through the vehicle: the vehicle realises the commanded
    acceleration and its measured state comes back late by the pose age, the send latency and the
    vehicle's own lag. Per LVLH axis the loop is a double integrator under ``a = (c − k_p/M) x −
    (k_d/M) ẋ`` (orbit time; c the CW stiffness of the axis) with crossover ``ω_c`` and phase margin
    ``φ``; a delay ``τ`` (lab) costs ``ω_c τ / λ_T`` of it. The delay margin is ``φ λ_T / ω_c``.
    The loop's latency compensation predicts the median delay away, so what is left is the
    vehicle's lag and the jitter; without compensation the whole delay counts. The check also
    computes the spectral radius of the sampled MIMO loop (CW model, the full gain, the delay in
    whole control periods).

    Parameters
    ----------
    plan : LoopPlan
    delay_s : float
        Measured pose age plus send latency (lab s, median).
    jitter_s : float
        Spread of that delay (95th percentile minus median, s).

    Returns
    -------
    dict
        ``delay_s``, ``vehicle_lag_s``, ``uncompensated_delay_s``, ``delay_margin_s``,
        ``phase_margin_deg`` (without delay) and ``phase_margin_with_delay_deg`` (worst axis),
        ``spectral_radius``, ``stable``, ``ok`` and ``reason``.
    """
    settings = plan.settings
    out: dict[str, Any] = {"delay_s": float(delay_s), "jitter_s": float(jitter_s),
                           "vehicle_lag_s": settings.vehicle_lag_s, "compensated": settings.compensate_latency,
                           "min_phase_margin_deg": settings.min_phase_margin_deg}
    uncompensated = settings.vehicle_lag_s + (jitter_s if settings.compensate_latency else delay_s)
    out["uncompensated_delay_s"] = float(uncompensated)
    if not in_the_loop(plan.emulation):
        out.update(ok=True, stable=True, reason="replay: the satellite's GNC does not close a loop through the vehicle")
        return out
    g = loop_gains(plan.emulation)
    lam_t, n, mass, k = g["time_scale"], g["mean_motion_rad_s"], g["mass_kg"], g["gain"]
    if not g["feedback"]:
        out.update(ok=True, stable=True, reason="the satellite's GNC flies open loop (feedback off): no loop to destabilise")
        return out
    stiffness = np.array([3.0 * n * n, 0.0, -n * n])
    margins, phases = [], []
    for j in range(3):
        kp = k[j, j] / mass - stiffness[j]
        kd = k[j, 3 + j] / mass
        if kp <= 0 and kd <= 0:
            continue
        w2 = 0.5 * (kd * kd + math.sqrt(kd**4 + 4.0 * kp * kp))
        wc = math.sqrt(w2)
        pm = math.atan2(kd * wc, kp)  # arg L = atan2(kd ω, kp) − π at |L| = 1
        margins.append(pm / wc * lam_t)
        phases.append((pm, wc / lam_t))
    if not margins:
        out.update(ok=True, stable=True, reason="no feedback axis")
        return out
    out["delay_margin_s"] = float(min(margins))
    out["phase_margin_deg"] = float(math.degrees(min(p for p, _ in phases)))
    with_delay = min(math.degrees(p - w * uncompensated) for p, w in phases)
    out["phase_margin_with_delay_deg"] = float(with_delay)
    out["crossover_lab_rad_s"] = float(max(w for _, w in phases))
    radius = _sampled_spectral_radius(k, mass, n, 1.0 / settings.rate_hz / lam_t,
                                      int(math.ceil(uncompensated * settings.rate_hz - 1e-9)))
    out["spectral_radius"] = radius
    out["stable"] = bool(radius < 1.0)
    ok = out["stable"] and with_delay >= settings.min_phase_margin_deg
    out["ok"] = bool(ok)
    figure = (f"the satellite loop keeps {with_delay:.1f} deg of phase margin with {1e3 * uncompensated:.0f} ms "
              f"of uncompensated delay (vehicle lag {1e3 * settings.vehicle_lag_s:.0f} ms + "
              + (f"link jitter {1e3 * jitter_s:.0f} ms" if settings.compensate_latency else f"link delay {1e3 * delay_s:.0f} ms")
              + f"); delay margin {1e3 * out['delay_margin_s']:.0f} ms, sampled-loop spectral radius {radius:.4f}")
    out["reason"] = figure if ok else (f"refused: {figure}; at least {settings.min_phase_margin_deg:g} deg "
                                       "is required (lengthen the time scale, lower the link latency, or --force)")
    return out


def _sampled_spectral_radius(gain: Array, mass: float, n: float, h: float, delay_steps: int) -> float:
    """Spectral radius of the sampled satellite loop: the vehicle integrates ``a_k = (A_cw − K/M) x_{k−d}`` (orbit units)."""
    from sim_core.satellite.relative_motion import cw_system_matrix

    d = max(0, int(delay_steps))
    phi = np.block([[np.eye(3), h * np.eye(3)], [np.zeros((3, 3)), np.eye(3)]])
    gamma = np.vstack([0.5 * h * h * np.eye(3), h * np.eye(3)])
    feedback = gamma @ (cw_system_matrix(n)[3:6] - gain / mass)  # (6, 6)
    size = 6 * (d + 1)
    m = np.zeros((size, size))
    m[0:6, 0:6] = phi
    m[0:6, 6 * d:6 * d + 6] += feedback
    for i in range(d):
        m[6 * (i + 1):6 * (i + 2), 6 * i:6 * i + 6] = np.eye(6)
    return float(np.max(np.abs(np.linalg.eigvals(m))))


# --- the loop ------------------------------------------------------------------------------------------------

class Aborted(Exception):
    """The flight stopped early; ``reason`` says why (pose lost, link lost, geofence, operator)."""

    def __init__(self, kind: str, reason: str) -> None:
        super().__init__(reason)
        self.kind, self.reason = kind, reason


@dataclasses.dataclass
class LoopResult:
    """What a flight did: outcome, its events, the recorded rows and the link's figures."""

    outcome: str                       # complete | refused | aborted
    reason: str
    abort_kind: str | None
    events: list[dict[str, Any]]
    stability: dict[str, Any] | None
    rows: dict[str, Array]
    link: dict[str, Any]
    setpoints_sent: int
    emulation_started_s: float | None  # ground clock at the maneuver's start

    @property
    def ok(self) -> bool:
        return self.outcome == "complete"


POLL_S = 0.002
"""Between setpoints the loop reads the link this often (s)."""
_ROW_SHAPES: dict[str, tuple[int, ...]] = {
    "time_s": (), "position_m": (3,), "velocity_m_s": (3,), "quaternion": (4,), "setpoint_position_m": (3,),
    "setpoint_velocity_m_s": (3,), "setpoint_acceleration_m_s2": (3,), "setpoint_yaw_rad": (), "thrust_n": (3,),
    "delta_v_m_s": (), "saturated": (), "pose_age_s": ()}


def _percentiles(values: list[float]) -> dict[str, float | None]:
    if not values:
        return {"p50": None, "p95": None, "max": None}
    a = np.asarray(values, dtype=float)
    return {"p50": float(np.percentile(a, 50)), "p95": float(np.percentile(a, 95)), "max": float(a.max())}


def _blend(a: Array, b: Array, duration_s: float, yaw: float) -> Callable[[float], Setpoint]:
    """Minimum-jerk setpoints from ``a`` to ``b`` over ``duration_s``, with their velocity and acceleration
    (so a vehicle with integral action winds up nothing on the way), as a function of s in [0, 1]."""
    d = np.asarray(b, dtype=float) - np.asarray(a, dtype=float)

    def at(s: float) -> Setpoint:
        s = min(max(s, 0.0), 1.0)
        shape = s**3 * (10.0 - 15.0 * s + 6.0 * s * s)
        rate = 30.0 * s * s * (1.0 - s) ** 2 / duration_s
        curvature = 60.0 * s * (1.0 - s) * (1.0 - 2.0 * s) / duration_s**2
        return Setpoint(np.asarray(a, dtype=float) + shape * d, rate * d, curvature * d, float(yaw))

    return at


class GroundLoop:
    """Fly a :class:`LoopPlan` through a :class:`VehicleLink` in real time.

    Parameters
    ----------
    plan : LoopPlan
    link : VehicleLink
    clock : callable
        Monotonic time (s); ``time.monotonic`` by default.
    sleep : callable
        Waits (s); ``time.sleep`` by default. A ``KeyboardInterrupt`` raised from it (Ctrl-C) lands.
    log : callable
        Progress messages.
    """

    def __init__(self, plan: LoopPlan, link: VehicleLink, clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep, log: Callable[[str], None] = lambda _m: None) -> None:
        self.plan, self.link, self.clock, self.sleep, self.log = plan, link, clock, sleep, log
        self.settings = plan.settings
        self.period_s = 1.0 / self.settings.rate_hz
        self.events: list[dict[str, Any]] = []
        self.pose: Pose | None = None
        self.last_setpoint: Setpoint | None = None
        self.fence_active = False
        self.setpoints_sent = 0
        self._emulation_sent = 0
        self._pose_ages: list[float] = []
        self._rows: dict[str, list[Any]] = {k: [] for k in (
            "time_s", "position_m", "velocity_m_s", "quaternion", "setpoint_position_m", "setpoint_velocity_m_s",
            "setpoint_acceleration_m_s2", "setpoint_yaw_rad", "thrust_n", "delta_v_m_s", "saturated", "pose_age_s")}
        self._t0: float | None = None
        self._t_end: float | None = None
        self._next_probe = 0.0

    # -- small helpers
    def _event(self, what: str, **data: Any) -> None:
        self.events.append({"t_s": self.clock(), "event": what, **data})
        self.log(what)

    def _send(self, sp: Setpoint) -> None:
        self.link.send(sp)
        self.last_setpoint = sp
        self.setpoints_sent += 1

    def _pose_age(self, now: float) -> float:
        return math.inf if self.pose is None else max(0.0, now - self.pose.sample_s)

    def _read(self, now: float) -> Pose:
        """Poll the link; the newest pose, after the pose-age, link and geofence checks."""
        pose = self.link.poll()
        if pose is not None:
            self.pose = pose
        if now >= self._next_probe:
            self.link.probe()
            self._next_probe = now + 0.2
        if not self.link.alive():
            raise Aborted("link_lost", f"the link to the vehicle dropped ({self.link.name})")
        age = self._pose_age(now)
        if age > self.settings.max_pose_age_s:
            raise Aborted("pose_lost", "pose lost: the newest pose is "
                          + ("missing" if self.pose is None else f"{age:.3f} s old")
                          + f" (limit {self.settings.max_pose_age_s:g} s)")
        self._pose_ages.append(age)
        assert self.pose is not None
        lo, hi = self.plan.geofence()
        p = self.pose.position_m
        inside = bool(np.all(p >= lo) and np.all(p <= hi))
        if inside:
            self.fence_active = True
        elif self.fence_active:
            axis = int(np.argmax(np.maximum(lo - p, p - hi)))
            raise Aborted("geofence", f"left the geofence: {'xyz'[axis]} = {p[axis]:.3f} m outside "
                          f"[{lo[axis]:.3f}, {hi[axis]:.3f}] m")
        return self.pose

    def _wait_until(self, deadline: float) -> None:
        """Wait for ``deadline``, reading the link every :data:`POLL_S` meanwhile (fresh poses, exact arrival times)."""
        while True:
            delay = deadline - self.clock()
            if delay <= 0:
                return
            pose = self.link.poll()
            if pose is not None:
                self.pose = pose
            self.sleep(min(delay, POLL_S))

    def _stream(self, duration_s: float, setpoint_at: Callable[[float], Setpoint], check: bool = True) -> None:
        """Send ``setpoint_at(s)`` (s from 0 to 1 over ``duration_s``) at the loop rate."""
        start = self.clock()
        steps = max(1, int(round(duration_s * self.settings.rate_hz)))
        for k in range(steps + 1):
            now = self.clock()
            if check:
                self._read(now)
            else:
                pose = self.link.poll()
                self.pose = pose or self.pose
            self._send(setpoint_at(k / steps))
            self._wait_until(start + (k + 1) * self.period_s)

    # -- the phases
    def _connect(self) -> Pose:
        self.link.open(self.settings.connect_timeout_s)
        deadline = self.clock() + self.settings.connect_timeout_s
        while True:
            pose = self.link.poll()
            if pose is not None:
                self.pose = pose
                self._event("connected", position_m=pose.position_m.tolist())
                return pose
            if self.clock() > deadline:
                raise Aborted("pose_lost", f"no pose from the vehicle within {self.settings.connect_timeout_s:g} s")
            self.sleep(self.period_s)

    def _measure_link(self) -> dict[str, Any]:
        """Probe the link before take-off; the stability check with what was measured."""
        end = self.clock() + self.settings.probe_s
        while self.clock() < end:
            pose = self.link.poll()
            self.pose = pose or self.pose
            if self.clock() >= self._next_probe:
                self.link.probe()
                self._next_probe = self.clock() + 0.05
            self.sleep(min(0.002, max(0.0, end - self.clock())))
        stats = self.link.statistics()
        ages: list[float] = []
        delay = self._delay_s()
        rtt = stats.get("round_trip_s") or []
        if self.pose is not None:
            ages.append(self._pose_age(self.clock()))
        jitter = 0.0
        if len(rtt) >= 2:
            jitter = 0.5 * float(np.percentile(rtt, 95) - np.percentile(rtt, 50))
        check = stability_check(self.plan, delay, jitter)
        check["measured"] = {"round_trip_ms": {k: (None if v is None else 1e3 * v) for k, v in _percentiles(rtt).items()},
                             "probes_answered": len(rtt), "pose_age_s": ages[-1] if ages else None}
        return check

    def _delay_s(self) -> float:
        """Median delay between a pose's measurement and its setpoint's effect: pose age on arrival plus send latency."""
        stats = self.link.statistics()
        send = float(stats.get("send_latency_s") or 0.0)
        age = self.pose.age_s if self.pose is not None else 0.0
        return age + send

    def _engage(self) -> None:
        assert self.pose is not None
        ground = self.pose.position_m.copy()
        yaw = self.plan.start_yaw_rad
        hold = Setpoint.hold(ground, yaw)
        deadline = self.clock() + self.settings.engage_timeout_s
        next_request = self.clock() + 1.0  # PX4 wants setpoints streaming before OFFBOARD
        while not self.link.engaged():
            now = self.clock()
            if now > deadline:
                raise Aborted("refused", f"the vehicle did not arm and enter offboard control within "
                              f"{self.settings.engage_timeout_s:g} s")
            pose = self.link.poll()
            self.pose = pose or self.pose
            self._send(hold)
            if now >= next_request:
                self.link.request_engage()
                next_request = now + 0.5
            self._wait_until(now + self.period_s)
        self._event("engaged")

    def _takeoff_and_approach(self) -> None:
        assert self.pose is not None
        ground = self.pose.position_m.copy()
        start = self.plan.start_position_m
        yaw = self.plan.start_yaw_rad
        above = np.array([ground[0], ground[1], start[2]])
        self._event("take-off", height_m=float(start[2]))
        self._stream(self.settings.takeoff_s, _blend(ground, above, self.settings.takeoff_s, yaw))
        self._event("approach", start_m=start.tolist())
        self._stream(self.settings.approach_s, _blend(above, start, self.settings.approach_s, yaw))
        self._stream(self.settings.settle_s, lambda s: Setpoint.hold(start, yaw))
        deadline = self.clock() + self.settings.settle_max_s
        hold = Setpoint.hold(start, yaw)
        while True:  # the emulation starts from rest on the start point, as the simulated one does
            now = self.clock()
            pose = self._read(now)
            offset = float(np.linalg.norm(pose.position_m - start))
            speed = float(np.linalg.norm(pose.velocity_m_s))
            if (offset <= self.settings.settle_tolerance_m and speed <= 5.0 * self.settings.settle_tolerance_m) or now > deadline:
                self._event("settled" if now <= deadline else "not settled: starting anyway",
                            offset_m=offset, speed_m_s=speed)
                return
            self._send(hold)
            self._wait_until(now + self.period_s)

    def _emulate(self) -> None:
        plan = self.plan
        emu = plan.emulation
        mem = emulation_memory()
        closed = in_the_loop(emu)
        seen = np.zeros(FULL_STATE_SIZE)
        out = np.empty(plan.planned.shape[1])
        thrust = np.zeros(3)
        dv = np.zeros(3)
        steps = plan.planned.shape[0]
        last_step = -1
        last_sample = -math.inf
        acceleration = np.zeros(3)
        t0 = self.clock()
        self._t0 = t0
        self._event("emulation start", duration_s=plan.duration_s)
        while True:
            now = self.clock()
            k = int(math.floor((now - t0) * self.settings.rate_hz + 1e-9))
            if k >= steps:
                break
            if k <= last_step:
                self._wait_until(t0 + (last_step + 1) * self.period_s)
                continue
            pose = self._read(now)
            dt = (k - last_step) * self.period_s if last_step >= 0 else self.period_s
            last_step = k
            if closed:
                tau = 0.0
                if self.settings.compensate_latency:
                    tau = self._pose_age(now) + float(self.link.statistics().get("send_latency_s") or 0.0) + 0.5 * self.period_s
                seen[0:3] = pose.position_m + pose.velocity_m_s * tau + 0.5 * acceleration * tau * tau
                seen[3:6] = pose.velocity_m_s + acceleration * tau
                seen[6:10] = pose.quaternion
                saturated = satellite_law(seen, plan.planned[k], emu, mem, dt, out, thrust, dv)
                sp = Setpoint(out[0:3].copy(), out[3:6].copy(), out[6:9].copy(), float(out[9]), float(out[10]))
            else:  # replay: the planned reference itself
                saturated = False
                ref = plan.planned[k]
                sp = Setpoint(ref[0:3].copy(), ref[3:6].copy(), ref[6:9].copy(), float(ref[9]), float(ref[10]))
            acceleration = sp.acceleration_m_s2
            self._send(sp)
            self._emulation_sent += 1
            if pose.sample_s > last_sample:
                last_sample = pose.sample_s
                r = self._rows
                r["time_s"].append(max(0.0, pose.sample_s - t0))
                r["position_m"].append(pose.position_m)
                r["velocity_m_s"].append(pose.velocity_m_s)
                r["quaternion"].append(pose.quaternion)
                r["setpoint_position_m"].append(sp.position_m)
                r["setpoint_velocity_m_s"].append(sp.velocity_m_s)
                r["setpoint_acceleration_m_s2"].append(sp.acceleration_m_s2)
                r["setpoint_yaw_rad"].append(sp.yaw_rad)
                r["thrust_n"].append(thrust.copy())
                r["delta_v_m_s"].append(float(np.linalg.norm(dv)))
                r["saturated"].append(bool(saturated))
                r["pose_age_s"].append(self._pose_age(now))
            self._wait_until(t0 + (k + 1) * self.period_s)
        self._t_end = self.clock()
        self._event("emulation end")

    def _hold(self, position_m: Array, check: bool) -> None:
        yaw = self.last_setpoint.yaw_rad if self.last_setpoint is not None else self.plan.start_yaw_rad
        self._stream(self.settings.hold_s, lambda s: Setpoint.hold(position_m, yaw), check=check)

    def _land(self) -> None:
        self.link.land()
        self._event("LAND sent")
        deadline = self.clock() + self.settings.land_wait_s
        while self.clock() < deadline and not self.link.landed():
            self.link.poll()
            self.sleep(self.period_s)
        if self.link.landed():
            self._event("landed")

    def run(self) -> LoopResult:
        """Connect, check the link, take off, approach, emulate, land. Never raises for a flight problem."""
        stability = None
        outcome, reason, kind = "complete", "the maneuver was flown to its end", None
        airborne = False
        try:
            try:
                warm_up(self.plan)  # load the compiled law now, not in the first control period
                self._connect()
                stability = self._measure_link()
                self._event("stability check", **{k: v for k, v in stability.items() if k in ("ok", "reason")})
                if not stability["ok"] and not self.settings.force:
                    raise Aborted("refused", stability["reason"])
                airborne = True
                self._engage()
                self._takeoff_and_approach()
                self._emulate()
                self._hold(self.pose.position_m.copy() if self.pose is not None else self.plan.start_position_m, check=True)
            except Aborted as exc:
                outcome = "refused" if exc.kind == "refused" else "aborted"
                reason, kind = exc.reason, exc.kind
                self._event(f"stop: {reason}", kind=kind)
                if exc.kind == "geofence" and self.pose is not None:
                    lo, hi = self.plan.geofence()
                    inner = self.settings.geofence_margin_m + 0.05
                    target = np.clip(self.pose.position_m, lo + inner, hi - inner)
                    self._event("hold at the geofence boundary", position_m=target.tolist())
                    try:
                        self._hold(target, check=False)
                    except KeyboardInterrupt:
                        pass
            if airborne:
                self._land()
        except KeyboardInterrupt:
            outcome, reason, kind = "aborted", "interrupted by the operator (Ctrl-C)", "interrupted"
            self._event(f"stop: {reason}", kind=kind)
            if airborne:
                try:
                    self.link.land()
                    self._event("LAND sent")
                except Exception as exc:  # the link may be gone; say so
                    self._event(f"LAND could not be sent: {exc}")
        except LinkError as exc:
            outcome, reason, kind = "aborted", str(exc), "link_lost"
            self._event(f"stop: {reason}", kind=kind)
            if airborne:
                self.link.land()
                self._event("LAND sent")
        return LoopResult(outcome, reason, kind, self.events, stability, self.rows(), self.link_figures(),
                          self.setpoints_sent, self._t0)

    # -- results
    def rows(self) -> dict[str, Array]:
        """The recorded rows as arrays (one per new pose during the maneuver)."""
        return {key: np.asarray(values, dtype=float).reshape((len(values),) + _ROW_SHAPES[key])
                for key, values in self._rows.items()}

    def link_figures(self) -> dict[str, Any]:
        """The ``link`` block: setpoint rate achieved, pose age and round-trip latency percentiles, messages lost."""
        stats = self.link.statistics()
        rtt = [1e3 * x for x in stats.get("round_trip_s") or []]
        ages = [1e3 * x for x in self._pose_ages]
        duration = (self._t_end - self._t0) if (self._t0 is not None and self._t_end is not None) else None
        rate = (self._emulation_sent / duration) if duration else None
        figures: dict[str, Any] = {"link": self.link.name, "setpoint_rate_hz": rate,
                                   "setpoint_rate_asked_hz": self.settings.rate_hz,
                                   "setpoints_sent": self.setpoints_sent, "emulation_setpoints": self._emulation_sent}
        for name, values in (("latency_ms", rtt), ("pose_age_ms", ages)):
            for q, v in _percentiles(values).items():
                figures[f"{name}_{q}"] = v
        figures["round_trip_probes"] = len(rtt)
        figures["messages_received"] = stats.get("messages_received")
        figures["messages_lost"] = stats.get("messages_lost")
        figures["send_latency_ms"] = 1e3 * float(stats.get("send_latency_s") or 0.0)
        return figures


# --- after the flight: the run the simulator's metrics read -----------------------------------------------

def flown_run(plan: LoopPlan, result: LoopResult) -> RunResult:
    """The flown rows as a one-member :class:`~sim_core.simulate.RunResult` (what ``map --emulate`` reports from).

    States are the measured pose (body rates and rotor speeds unknown: NaN; commands NaN); the
    accumulators hold the satellite's Δv, saturated and flown control steps (the lab energy is not
    measured: NaN); the status marks a flight that stopped early at its last row.
    """
    from sim_core.integrate import (A_ENERGY, A_SAT_CONTROL_STEPS, A_SAT_DELTA_V, A_SAT_SATURATED_STEPS,
                                    ACCUMULATOR_SIZE)
    from sim_core.simulate import RECORD_SIZE, BatchResult

    rows = result.rows
    t = rows["time_s"]
    count = t.shape[0]
    records = np.full((1, count, RECORD_SIZE), np.nan)
    if count:
        records[0, :, 0:3] = rows["position_m"]
        records[0, :, 3:6] = rows["velocity_m_s"]
        records[0, :, 6:10] = rows["quaternion"]
    thrust = np.zeros((1, count, 3))
    if count:
        thrust[0] = rows["thrust_n"]
    acc = np.zeros((1, ACCUMULATOR_SIZE))
    acc[0, A_SAT_DELTA_V] = float(np.sum(rows["delta_v_m_s"])) if count else 0.0
    acc[0, A_SAT_SATURATED_STEPS] = float(np.sum(rows["saturated"])) if count else 0.0
    acc[0, A_SAT_CONTROL_STEPS] = float(count)
    acc[0, A_ENERGY] = np.nan
    status = np.array([[0.0, np.nan]])
    if result.outcome != "complete" or (count and t[-1] < plan.duration_s - 2.0 / plan.settings.rate_hz - 0.25):
        status[0] = (1.0, float(t[-1]) if count else 0.0)
    reference = plan.scenario.reference.sample(t)[None] if count else np.zeros((1, 0, plan.planned.shape[1]))
    batch = BatchResult(scenarios=[plan.scenario], controllers=[], time_s=t, records=records, reference=reference,
                        accumulators=acc, status=status, record_every=1, wall_time_s=0.0, satellite_thrust=thrust)
    return _flown_run_class()(batch, 0)


@functools.lru_cache(maxsize=1)
def _flown_run_class() -> type:
    from sim_core.simulate import RunResult

    class FlownRun(RunResult):
        """A flown run: every recorded row is valid (the status marks an early stop, not a divergence)."""

        @property
        def valid_rows(self) -> int:
            return len(self.batch.time_s)

    return FlownRun


def report(plan: LoopPlan, result: LoopResult) -> dict[str, Any]:
    """``--out`` of ``quadsat fly-loop``: the emulation block (as ``map --emulate``), the link block, the flight."""
    out: dict[str, Any] = {"outcome": result.outcome, "reason": result.reason, "abort": result.abort_kind}
    if result.rows["time_s"].shape[0] >= 2:
        run = flown_run(plan, result)
        emulation = emulation_block(plan.scenario, run)
        emulation["lab_energy_j"] = None  # not measured on a real vehicle
        out["emulation"] = emulation
    else:
        out["emulation"] = None
    out["link"] = result.link
    out["stability"] = result.stability
    out["events"] = result.events
    out["run"] = {"controller": "the vehicle's own (position setpoints with acceleration feed-forward)",
                  "rate_hz": plan.settings.rate_hz, "duration_s": plan.duration_s,
                  "rows": int(result.rows["time_s"].shape[0]), "settings": dataclasses.asdict(plan.settings)}
    return out


def dry_run(plan: LoopPlan, count: int = 5, delay_s: float = 0.0) -> dict[str, Any]:
    """What ``fly-loop`` would do, without a vehicle: the sequence, the stability check at ``delay_s`` and the first setpoints.

    The first setpoints are the law's output with the vehicle exactly on the plan.
    """
    s = plan.settings
    emu = plan.emulation
    mem = emulation_memory()
    seen = np.zeros(FULL_STATE_SIZE)
    out = np.empty(plan.planned.shape[1])
    thrust, dv = np.zeros(3), np.zeros(3)
    first = []
    for k in range(min(count, plan.planned.shape[0])):
        ref = plan.planned[k]
        if in_the_loop(emu):
            seen[0:6] = ref[0:6]
            seen[6:10] = ref[11:15]
            satellite_law(seen, ref, emu, mem, 1.0 / s.rate_hz, out, thrust, dv)
        else:
            out[:] = ref
        first.append({"t_s": float(plan.time_s[k]), "position_m": out[0:3].tolist(), "velocity_m_s": out[3:6].tolist(),
                      "acceleration_m_s2": out[6:9].tolist(), "yaw_rad": float(out[9]),
                      "satellite_thrust_n": thrust.tolist()})
    lo, hi = plan.geofence()
    return {
        "dry_run": True,
        "mode": plan.lab.emulation_mode,
        "duration_s": plan.duration_s,
        "rate_hz": s.rate_hz,
        "setpoints": int(plan.planned.shape[0]),
        "start_position_m": plan.start_position_m.tolist(),
        "geofence_m": {"min": lo.tolist(), "max": hi.tolist()},
        "sequence": ["connect and wait for the first pose", f"measure the link for {s.probe_s:g} s (round trip, pose age)",
                     "stability check of the satellite loop with the measured delay (refuse before take-off if it fails)",
                     "stream hold setpoints, arm, enter offboard control (PX4 OFFBOARD / ArduPilot GUIDED)",
                     f"take off to the start height in {s.takeoff_s:g} s, approach the start point in {s.approach_s:g} s, "
                     f"hold {s.settle_s:g} s",
                     f"emulate {plan.duration_s:g} s at {s.rate_hz:g} Hz: pose -> predicted over the delay -> "
                     "satellite law -> setpoint",
                     f"hold {s.hold_s:g} s, land",
                     f"safety: land if the pose is older than {s.max_pose_age_s:g} s or the link drops; "
                     "hold at the boundary then land on leaving the geofence; Ctrl-C lands"],
        "stability": stability_check(plan, delay_s),
        "first_setpoints": first,
    }
