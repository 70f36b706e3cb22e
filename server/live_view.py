"""Live 3D view of quadrotor runs in viser, on its own port (docs/DESIGN.md §15, §17).

:class:`LiveView` keeps the runs it was given (:meth:`LiveView.publish` for a finished
:class:`~sim_core.simulate.RunResult`, :meth:`LiveView.stream` for a run fed in chunks while it
computes) and plays one of them back in a viser scene:

* ``/lab``: the flight volume (wireframe box), a floor grid, the reference trajectory (blue),
  the flown trail (orange) and the quadrotor ``/lab/quad`` (body axes, two arms, four rotors
  that turn in their own directions at a speed proportional to their rotor speed);
* ``/satellite``: for satellite emulations (``reference.type == "satellite"``), the target's
  LVLH frame beside the lab, the satellite's own track and the satellite body holding its
  attitude, plus the quadrotor's track mapped back to LVLH (drawn at the lab's length scale so
  both groups have the same size on screen).

GUI (viser's panel): which run to show, play / pause / restart, playback speed 0.25×–10× real
time, show the newest run automatically, show the satellite group.

Threading: one playback thread renders at ``rate_hz`` (30 Hz by default) and is the only writer
to the scene. :meth:`publish`, :meth:`stream` and the GUI callbacks (which run in viser's thread
pool) only change the playback state under ``self._lock``; the API thread that publishes a run
never waits on rendering.
"""
from __future__ import annotations

import dataclasses
import math
import threading
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

# Spin direction of each rotor about body +z (docs/DESIGN.md §6.2): rotors 1 and 3 turn clockwise seen from
# above (negative about +z), rotors 2 and 4 counter-clockwise.
ROTOR_DIRECTIONS = np.array([-1.0, 1.0, -1.0, 1.0])
# Rotor positions in the body frame, per arm length: 1 on +x, 2 on +y, 3 on -x, 4 on -y.
ROTOR_LAYOUT = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
# Drawn rotor spin rate / true rotor speed. A real rotor (~225 rad/s) would alias at 30 frames/s;
# at 1/25 of its speed a hovering rotor turns about 1.4 times a second and a faster rotor visibly
# faster.
ROTOR_VISUAL_FRACTION = 0.04
SPEED_MIN, SPEED_MAX = 0.25, 10.0
MAX_SAMPLES_PER_RUN = 20_000       # playback samples kept per run (finished runs are thinned)
MAX_SAMPLE_RATE_HZ = 120.0         # finer recorded rows than this are thinned on publish
TRAIL_SEGMENTS = 600               # most segments drawn for the flown trail and the reference
TRAIL_PERIOD_S = 0.1               # the trail and the status text are re-sent at most this often
STATUS_PERIOD_S = 0.2              # while playing (at once when playback stops or changes state)
NO_RUN = "(no run yet)"

REFERENCE_COLOR = (40, 110, 220)
TRAIL_COLOR = (240, 130, 20)
SATELLITE_TRACK_COLOR = (120, 60, 200)
MAPPED_BACK_COLOR = (240, 130, 20)

# Lab axes in LVLH coordinates by the default mapping (docs/DESIGN.md §3, §12): lab x = along-track (LVLH y),
# lab y = cross-track (LVLH z), lab z = radial (LVLH x); ``lab vector = M @ LVLH vector``.
LAB_FROM_LVLH = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])


def _quaternion_from_matrix(r: np.ndarray) -> np.ndarray:
    """Scalar-first unit quaternion of a rotation matrix (Shepperd's method)."""
    trace = np.trace(r)
    if trace > 0:
        s = 2.0 * math.sqrt(1.0 + trace)
        q = [0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s]
    else:
        i = int(np.argmax(np.diag(r)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(1.0 + r[i, i] - r[j, j] - r[k, k])
        q = [0.0] * 4
        q[0] = (r[k, j] - r[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (r[j, i] + r[i, j]) / s
        q[1 + k] = (r[k, i] + r[i, k]) / s
    q = np.asarray(q)
    return q / np.linalg.norm(q) * (1.0 if q[0] >= 0 else -1.0)


def _yaw_quaternion(angle_rad: float) -> tuple[float, float, float, float]:
    return (math.cos(angle_rad / 2), 0.0, 0.0, math.sin(angle_rad / 2))


def _polyline_segments(points: np.ndarray, max_segments: int = TRAIL_SEGMENTS) -> np.ndarray:
    """(S, 2, 3) segments through at most ``max_segments + 1`` of ``points`` (first and last kept)."""
    points = np.asarray(points, dtype=np.float32)
    points = points[np.all(np.isfinite(points), axis=1)]
    if len(points) < 2:
        base = points[0] if len(points) else np.zeros(3, dtype=np.float32)
        return np.stack([base, base])[None]
    if len(points) > max_segments + 1:
        idx = np.unique(np.linspace(0, len(points) - 1, max_segments + 1).round().astype(int))
        points = points[idx]
    return np.stack([points[:-1], points[1:]], axis=1)


def _box_edges(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(12, 2, 3) edges of the axis-aligned box between corners ``lo`` and ``hi``."""
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    edges = [(a, b) for a in range(8) for b in range(a + 1, 8) if bin(a ^ b).count("1") == 1]
    return np.array([[corners[a], corners[b]] for a, b in edges], dtype=np.float32)


def _disc_mesh(radius: float, segments: int = 24) -> tuple[np.ndarray, np.ndarray]:
    """A flat disc in the xy plane (triangle fan), double-sided by the material."""
    angles = np.linspace(0.0, 2 * np.pi, segments, endpoint=False)
    rim = np.column_stack([radius * np.cos(angles), radius * np.sin(angles), np.zeros(segments)])
    vertices = np.vstack([[0.0, 0.0, 0.0], rim]).astype(np.float32)
    faces = np.array([[0, 1 + i, 1 + (i + 1) % segments] for i in range(segments)], dtype=np.uint32)
    return vertices, faces


@dataclasses.dataclass
class SatelliteTrack:
    """What the satellite group draws for one run (LVLH coordinates, orbit metres).

    Attributes
    ----------
    time_s : ndarray (K,)
        Orbit time of each sample (s), ``lab time / λ_T``.
    position_m : ndarray (K, 3)
        The satellite's own relative position in LVLH (x radial, y along-track, z cross-track).
    attitude_wxyz : ndarray (4,)
        The held attitude, body -> LVLH, scalar first.
    length_scale, time_scale : float
        λ_L (lab m per orbit m), λ_T (lab s per orbit s).
    lab_from_lvlh : ndarray (3, 3)
        ``lab vector = M @ LVLH vector``: the satellite group is drawn in lab-aligned axes.
    to_orbit : callable
        Lab positions (…, 3) -> LVLH positions (…, 3) (the mapping's inverse).
    """

    time_s: np.ndarray
    position_m: np.ndarray
    attitude_wxyz: np.ndarray
    length_scale: float
    time_scale: float
    lab_from_lvlh: np.ndarray
    to_orbit: Any

    def lab_to_lvlh(self, lab_m: np.ndarray) -> np.ndarray:
        """Map lab positions (…, 3) back to LVLH orbit metres."""
        return np.asarray(self.to_orbit(np.asarray(lab_m, dtype=float)))


def satellite_track(result: Any) -> SatelliteTrack | None:
    """The satellite group's data for a run, or None when the run is not a satellite emulation.

    Uses the ``satellite`` reference's own similarity map (``reference.similarity()``): the
    satellite's track is its maneuver's kinematics at the orbit times of the run's rows, the
    quadrotor's track maps back with the map's inverse.
    """
    scenario = getattr(result, "scenario", None)
    reference = getattr(scenario, "reference", None)
    if getattr(reference, "type", None) != "satellite" or not hasattr(reference, "similarity"):
        return None
    sm = reference.similarity()
    sat = reference.satellite
    t_orbit = np.asarray(sm.time_to_orbit(np.asarray(result.time_s, dtype=float)))
    r, _, _ = sat.maneuver.kinematics(t_orbit, sat.mean_motion_rad_s, sat.maneuver_duration_s)
    attitude = _quaternion_from_matrix(np.asarray(sat.rotation_body_to_lvlh(), dtype=float))
    return SatelliteTrack(time_s=t_orbit, position_m=np.asarray(r, dtype=float), attitude_wxyz=attitude,
                          length_scale=float(sm.length_scale), time_scale=float(sm.time_scale),
                          lab_from_lvlh=np.asarray(sm.lab_from_lvlh, dtype=float), to_orbit=sm.position_to_orbit)


def flight_volume(result: Any, positions: np.ndarray, reference: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper corners (m) of the flight volume to draw.

    The satellite emulation's lab volume (``reference.lab.volume_min_m`` / ``volume_max_m``) when
    the scenario has one; otherwise the box around the reference and the flown track, with a 0.5 m
    margin and the floor at z = 0 when the flight stays above it.
    """
    reference_model = getattr(getattr(result, "scenario", None), "reference", None)
    lab = getattr(reference_model, "lab", None)
    lo, hi = getattr(lab, "volume_min_m", None), getattr(lab, "volume_max_m", None)
    if lo is not None and hi is not None:
        return np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    pts = [positions] + ([reference] if reference is not None else [])
    pts = np.concatenate([p[np.all(np.isfinite(p), axis=1)] for p in pts])
    if len(pts) == 0:
        pts = np.zeros((1, 3))
    lo, hi = pts.min(axis=0) - 0.5, pts.max(axis=0) + 0.5
    if pts[:, 2].min() >= 0:
        lo[2] = 0.0
    hi = np.maximum(hi, lo + 1.0)
    return lo, hi


@dataclasses.dataclass
class _RowsOf:
    """A result's (or a stream's) scenario with the times of the rows the view kept."""

    result: Any
    time_s: np.ndarray
    given_scenario: Any = None

    @property
    def scenario(self) -> Any:
        return self.given_scenario if self.given_scenario is not None else getattr(self.result, "scenario", None)


@dataclasses.dataclass
class _Track:
    """One run as the view plays it back."""

    run_id: str
    label: str
    time_s: np.ndarray
    position_m: np.ndarray
    wxyz: np.ndarray
    velocity_m_s: np.ndarray
    rotor_speeds_rad_s: np.ndarray
    reference_m: np.ndarray | None
    arm_length_m: float
    volume: tuple[np.ndarray, np.ndarray]
    satellite: SatelliteTrack | None = None
    scenario: Any = None
    complete: bool = True
    version: int = 0  # bumps whenever samples are added (streaming)

    @property
    def duration_s(self) -> float:
        return float(self.time_s[-1] - self.time_s[0]) if len(self.time_s) else 0.0

    @property
    def title(self) -> str:
        """The run's name with a short id, for the status line."""
        short = self.run_id if len(self.run_id) <= 10 else f"{self.run_id[:8]}…"
        name = self.label[len(self.run_id) + 3:] if self.label.startswith(f"{self.run_id} · ") else self.label
        return f"{name} ({short})" if name and name != self.run_id else short

    def index_at(self, t: float) -> tuple[int, float]:
        """Sample index ``i`` and fraction ``f`` such that ``t`` lies between samples i and i + 1."""
        times = self.time_s
        if len(times) == 1 or t <= times[0]:
            return 0, 0.0
        if t >= times[-1]:
            return len(times) - 1, 0.0
        i = int(np.searchsorted(times, t, side="right")) - 1
        span = times[i + 1] - times[i]
        return i, float((t - times[i]) / span) if span > 0 else 0.0

    def pose_at(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
        """Interpolated position, attitude (normalised lerp), rotor speeds and sample index at ``t``."""
        i, f = self.index_at(t)
        if f == 0.0 or i + 1 >= len(self.time_s):
            return self.position_m[i], self.wxyz[i], self.rotor_speeds_rad_s[i], i
        p = (1 - f) * self.position_m[i] + f * self.position_m[i + 1]
        q0, q1 = self.wxyz[i], self.wxyz[i + 1]
        if np.dot(q0, q1) < 0:
            q1 = -q1
        q = (1 - f) * q0 + f * q1
        q = q / np.linalg.norm(q)
        w = (1 - f) * self.rotor_speeds_rad_s[i] + f * self.rotor_speeds_rad_s[i + 1]
        return p, q, w, i


def _arm_length(scenario: Any) -> float:
    try:
        return float(scenario.nominal_vehicle.arm_length_m)
    except Exception:  # a stream without a scenario, or an impossible one: draw a generic frame
        return 0.23


def _finite_rows(*arrays: np.ndarray) -> np.ndarray:
    mask = np.ones(len(arrays[0]), dtype=bool)
    for a in arrays:
        mask &= np.all(np.isfinite(a.reshape(len(a), -1)), axis=1)
    return mask


@dataclasses.dataclass
class _Frame:
    """What the renderer draws this frame (taken under the lock, drawn outside it)."""

    track: _Track | None
    t: float
    position: np.ndarray
    wxyz: np.ndarray
    rotor_angles: np.ndarray
    index: int
    status: str
    options: tuple[str, ...]
    selected_label: str
    geometry_key: tuple
    speed: float = 1.0
    state: str = "none"


class LiveView:
    """viser live view of quadrotor runs (see the module docstring for the scene and the GUI).

    Parameters
    ----------
    host : str
        Interface viser binds (loopback by default).
    port : int
        Requested port; viser moves to the next free one silently when it is busy, so read
        :attr:`port` after :meth:`start`.
    rate_hz : float
        Render rate of the playback thread (frames per second).
    max_runs : int
        Runs kept for replay; the oldest is dropped first.
    autoplay : bool
        Start the playback thread in :meth:`start`. Without it the scene changes only when
        :meth:`advance` is called (deterministic tests, offline rendering).
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 8080, rate_hz: float = 30.0, max_runs: int = 20,
                 autoplay: bool = True) -> None:
        if not rate_hz > 0:
            raise ValueError("rate_hz must be positive")
        self.host = host
        self._requested_port = int(port)
        self.rate_hz = float(rate_hz)
        self.max_runs = int(max_runs)
        self.autoplay = autoplay
        self._lock = threading.RLock()          # playback state and tracks
        self._scene_lock = threading.Lock()     # one writer to the scene at a time
        self._tracks: dict[str, _Track] = {}
        self._selected: str | None = None
        self._playing = False
        self._speed = 1.0
        self._t = 0.0
        self._follow_newest = True
        self._show_satellite = True
        self._rotor_angles = np.zeros(4)
        self._server: Any = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._geometry_key: tuple | None = None
        self._trail_index = -1
        self._last_status = ""
        self._last_state = ""
        self._status_sent_at = 0.0
        self._trail_sent_at = 0.0
        self._last_options: tuple[str, ...] = ()
        self._labels: dict[str, str] = {}       # dropdown label -> run id
        self.frames_rendered = 0
        self._rate_window: list[float] = []
        self._handles: dict[str, Any] = {}
        # Set while the renderer itself writes GUI values, so that its writes (which viser turns
        # into synchronous update callbacks) are not taken for the user's choices.
        self._renderer_writing = threading.local()

    # --- lifecycle ------------------------------------------------------------------------------
    def start(self) -> None:
        """Start viser, build the scene and the GUI, and start the playback thread."""
        if self._server is not None:
            return
        import viser  # imported here: the API and the CLI start without it

        self._server = viser.ViserServer(host=self.host, port=self._requested_port, verbose=False)
        self._server.scene.set_up_direction("+z")
        self._build_scene()
        self._build_gui()
        self.advance(0.0)
        if self.autoplay:
            self._stop.clear()
            self._thread = threading.Thread(target=self._loop, name="quadsat-live-view", daemon=True)
            self._thread.start()

    def stop(self) -> None:
        """Stop the playback thread and viser (idempotent)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        if self._server is not None:
            server, self._server = self._server, None
            server.stop()

    def __enter__(self) -> LiveView:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def port(self) -> int:
        """The port viser actually listens on (the requested one before :meth:`start`)."""
        return int(self._server.get_port()) if self._server is not None else self._requested_port

    @property
    def url(self) -> str:
        """Address of the viewer page (loopback when bound to every interface)."""
        host = "127.0.0.1" if self.host in ("0.0.0.0", "", "::") else self.host
        return f"http://{host}:{self.port}/"

    # --- feeding runs -----------------------------------------------------------------------------
    def publish(self, run_id: str, result: Any, label: str | None = None) -> None:
        """Add a finished run (a :class:`~sim_core.simulate.RunResult`) and, when "show newest run"
        is on, select it and replay it from the start. Replaces a streamed run of the same id."""
        time_s = np.asarray(result.time_s, dtype=float)
        states = np.asarray(result.states, dtype=float)
        reference = np.asarray(result.reference, dtype=float)[:, 0:3] if result.reference is not None else None
        n = min(len(time_s), len(states))
        stride = 1
        if n > 1:
            dt = float(np.median(np.diff(time_s[: min(n, 1000)])))
            if dt > 0:
                stride = max(1, int(1.0 / (MAX_SAMPLE_RATE_HZ * dt)))
        stride = max(stride, math.ceil(n / MAX_SAMPLES_PER_RUN))
        idx = np.arange(0, n, stride)
        if n and idx[-1] != n - 1:
            idx = np.append(idx, n - 1)
        scenario = getattr(result, "scenario", None)
        name = label or (f"{run_id} · {scenario.name}" if getattr(scenario, "name", None) else run_id)
        track = self._make_track(run_id, name, time_s[idx], states[idx], None if reference is None else reference[idx],
                                 _arm_length(scenario), result)
        track.satellite = satellite_track(_RowsOf(result, track.time_s))
        track.scenario = scenario
        with self._lock:
            self._add_track(track)
            if self._follow_newest or self._selected is None:
                self._select_locked(run_id)
                self._playing = True

    def stream(self, run_id: str, times: Sequence[float] | np.ndarray, states: np.ndarray,
               reference: np.ndarray | None = None, scenario: Any = None, label: str | None = None) -> None:
        """Append rows of a run that is still computing.

        Parameters
        ----------
        run_id : str
        times : array (K,)
            Times of the rows (s), increasing, after any rows streamed before.
        states : array (K, 17) or (K, 13)
            ``[p, v, q, ω(, Ω)]`` rows; without rotor speeds the rotors are drawn at hover speed.
        reference : array (K, 15) or (K, 3), optional
            Reference rows (position in the first three columns).
        scenario : Scenario, optional
            Used on the first chunk for the frame size and the flight volume.

        While a run streams and is selected, the view shows its newest row; :meth:`finish` ends
        the stream and leaves it ready to replay.
        """
        times = np.atleast_1d(np.asarray(times, dtype=float))
        states = np.atleast_2d(np.asarray(states, dtype=float))
        if states.shape[0] != times.shape[0] or states.shape[1] < 13:
            raise ValueError("states must have one row per time and at least 13 columns")
        if states.shape[1] < 17:
            hover = 0.0
            if scenario is not None:
                try:
                    hover = scenario.nominal_vehicle.hover_rotor_speed_rad_s
                except Exception:
                    hover = 0.0
            states = np.column_stack([states[:, :13], np.full((len(states), 4), hover)])
        ref = None if reference is None else np.atleast_2d(np.asarray(reference, dtype=float))[:, 0:3]
        with self._lock:
            track = self._tracks.get(run_id)
            if track is None or track.complete:
                holder = _RowsOf(None, times, scenario)
                track = self._make_track(run_id, label or run_id, times, states, ref, _arm_length(scenario), holder)
                track.scenario = scenario
                track.satellite = satellite_track(_RowsOf(None, track.time_s, scenario))
                track.complete = False
                self._add_track(track)
                if self._follow_newest or self._selected is None:
                    self._select_locked(run_id)
                return
            if len(track.time_s) and times[0] <= track.time_s[-1]:
                keep = times > track.time_s[-1]
                times, states = times[keep], states[keep]
                ref = None if ref is None else ref[keep]
                if not len(times):
                    return
            mask = _finite_rows(states[:, :17])
            track.time_s = np.concatenate([track.time_s, times[mask]])
            track.position_m = np.concatenate([track.position_m, states[mask, 0:3]])
            track.wxyz = np.concatenate([track.wxyz, states[mask, 6:10]
                                         / np.linalg.norm(states[mask, 6:10], axis=1, keepdims=True)])
            track.velocity_m_s = np.concatenate([track.velocity_m_s, states[mask, 3:6]])
            track.rotor_speeds_rad_s = np.concatenate([track.rotor_speeds_rad_s, states[mask, 13:17]])
            if track.reference_m is not None and ref is not None:
                track.reference_m = np.concatenate([track.reference_m, ref[mask]])
            if len(track.time_s) > MAX_SAMPLES_PER_RUN:
                for name in ("time_s", "position_m", "wxyz", "velocity_m_s", "rotor_speeds_rad_s"):
                    setattr(track, name, getattr(track, name)[::2])
                if track.reference_m is not None:
                    track.reference_m = track.reference_m[::2]
            if track.scenario is not None and track.satellite is not None:
                track.satellite = satellite_track(_RowsOf(None, track.time_s, track.scenario))
            elif mask.any():  # no lab volume given: the box grows with the flight
                lo, hi = track.volume
                added = states[mask, 0:3]
                track.volume = (np.minimum(lo, added.min(axis=0) - 0.5), np.maximum(hi, added.max(axis=0) + 0.5))
            track.version += 1

    def finish(self, run_id: str) -> None:
        """Mark a streamed run complete: it stays at its last row, ready to replay."""
        with self._lock:
            track = self._tracks.get(run_id)
            if track is None:
                raise KeyError(run_id)
            track.complete = True
            track.version += 1
            if self._selected == run_id:
                self._t = float(track.time_s[-1])
                self._playing = False

    def _make_track(self, run_id: str, label: str, time_s: np.ndarray, states: np.ndarray,
                    reference: np.ndarray | None, arm_length: float, result: Any) -> _Track:
        mask = _finite_rows(states[:, :7], states[:, 13:17])  # rows after a divergence are NaN
        if not mask.any():
            raise ValueError(f"run {run_id!r} has no finite state to show")
        wxyz = states[mask, 6:10]
        wxyz = wxyz / np.linalg.norm(wxyz, axis=1, keepdims=True)
        position = states[mask, 0:3]
        ref = None if reference is None else reference[mask]
        return _Track(run_id=run_id, label=label, time_s=time_s[mask], position_m=position, wxyz=wxyz,
                      velocity_m_s=states[mask, 3:6], rotor_speeds_rad_s=states[mask, 13:17], reference_m=ref, arm_length_m=arm_length,
                      volume=flight_volume(result, position, ref))

    def _add_track(self, track: _Track) -> None:
        self._tracks.pop(track.run_id, None)
        self._tracks[track.run_id] = track
        while len(self._tracks) > self.max_runs:
            oldest = next(iter(self._tracks))
            if oldest == self._selected and len(self._tracks) > 1:
                oldest = list(self._tracks)[1]
            self._tracks.pop(oldest)
        if self._selected is not None and self._selected not in self._tracks:
            self._selected = None

    # --- playback controls (thread-safe; the GUI calls these) ------------------------------------
    def run_ids(self) -> list[str]:
        """Ids of the runs kept, oldest first."""
        with self._lock:
            return list(self._tracks)

    def select(self, run_id: str) -> None:
        """Show ``run_id`` from its start, paused (raises KeyError for an unknown id)."""
        with self._lock:
            if run_id not in self._tracks:
                raise KeyError(run_id)
            self._select_locked(run_id)
            self._playing = False

    def _select_locked(self, run_id: str) -> None:
        self._selected = run_id
        self._t = float(self._tracks[run_id].time_s[0])

    def play(self) -> None:
        """Play the selected run (from the start when it had reached its end)."""
        with self._lock:
            track = self._tracks.get(self._selected) if self._selected else None
            if track is not None and self._t >= track.time_s[-1] and track.complete:
                self._t = float(track.time_s[0])
            self._playing = True

    def pause(self) -> None:
        """Hold the current time."""
        with self._lock:
            self._playing = False

    def restart(self) -> None:
        """Go back to the start of the selected run and play."""
        with self._lock:
            track = self._tracks.get(self._selected) if self._selected else None
            if track is not None:
                self._t = float(track.time_s[0])
            self._playing = True

    def set_speed(self, speed: float) -> None:
        """Playback speed in multiples of real time, clipped to [0.25, 10]."""
        if not math.isfinite(speed):
            raise ValueError("speed must be finite")
        with self._lock:
            self._speed = float(min(max(speed, SPEED_MIN), SPEED_MAX))

    def seek(self, t: float) -> None:
        """Show run time ``t`` (s) of the selected run."""
        with self._lock:
            track = self._tracks.get(self._selected) if self._selected else None
            if track is not None:
                self._t = float(min(max(t, track.time_s[0]), track.time_s[-1]))

    @property
    def selected_run_id(self) -> str | None:
        with self._lock:
            return self._selected

    @property
    def playing(self) -> bool:
        with self._lock:
            return self._playing

    @property
    def speed(self) -> float:
        with self._lock:
            return self._speed

    @property
    def playback_time_s(self) -> float:
        """Run time (s) of the pose shown."""
        with self._lock:
            return self._t

    @property
    def frame_rate_hz(self) -> float:
        """Frames rendered per second over the last two seconds of the playback thread."""
        window = list(self._rate_window)
        if len(window) < 2 or window[-1] <= window[0]:
            return 0.0
        return (len(window) - 1) / (window[-1] - window[0])

    @property
    def quad_handle(self) -> Any:
        """The scene handle of the quadrotor body frame (``/lab/quad``)."""
        return self._handles.get("quad")

    @property
    def satellite_handle(self) -> Any:
        """The scene handle of the satellite body (``/satellite/lvlh/body``)."""
        return self._handles.get("sat_body")

    # --- rendering ------------------------------------------------------------------------------
    def _loop(self) -> None:
        period = 1.0 / self.rate_hz
        last = time.perf_counter()
        next_frame = last
        while not self._stop.is_set():
            now = time.perf_counter()
            self.advance(now - last)
            last = now
            next_frame += period
            delay = next_frame - time.perf_counter()
            if delay < -period:  # fell behind (e.g. a long GC pause): do not try to catch up
                next_frame = time.perf_counter()
                delay = 0.0
            if delay > 0:
                self._stop.wait(delay)

    def advance(self, wall_dt_s: float) -> None:
        """Advance playback by ``wall_dt_s`` seconds of wall time and draw the frame.

        The playback thread calls this every frame; with ``autoplay=False`` the caller drives it.
        """
        frame = self._next_frame(max(0.0, float(wall_dt_s)))
        if self._server is None:
            return
        with self._scene_lock:
            self._render(frame)
        self.frames_rendered += 1
        now = time.perf_counter()
        self._rate_window.append(now)
        while self._rate_window and now - self._rate_window[0] > 2.0:
            self._rate_window.pop(0)

    def _next_frame(self, wall_dt: float) -> _Frame:
        with self._lock:
            labels = {f"{t.label}" if t.label.startswith(t.run_id) else f"{t.run_id} · {t.label}": t.run_id
                      for t in self._tracks.values()}
            self._labels = labels
            options = tuple(labels) or (NO_RUN,)
            track = self._tracks.get(self._selected) if self._selected else None
            if track is None:
                return _Frame(None, 0.0, np.zeros(3), np.array([1.0, 0, 0, 0]), self._rotor_angles.copy(), 0,
                              "**No run yet.** Run an emulation from the page (or `POST /api/runs`); it plays here.",
                              options, NO_RUN, ("none",), self._speed)
            t_old = self._t
            if not track.complete:
                self._t = float(track.time_s[-1])  # live: show the newest row
                sim_dt = wall_dt
            else:
                if self._playing:
                    self._t = min(self._t + wall_dt * self._speed, float(track.time_s[-1]))
                    if self._t >= track.time_s[-1]:
                        self._playing = False
                sim_dt = max(0.0, self._t - t_old)
            p, q, w, i = track.pose_at(self._t)
            self._rotor_angles = (self._rotor_angles + ROTOR_DIRECTIONS * w * ROTOR_VISUAL_FRACTION * sim_dt) % (2 * np.pi)
            state = "live (computing)" if not track.complete else ("playing" if self._playing else "paused")
            v = track.velocity_m_s[i]
            status = (f"**{track.title}** · t = {self._t:.2f} / {track.duration_s:.2f} s · {state} · "
                      f"{self._speed:g}× real time  \n"
                      f"p = ({p[0]:+.2f}, {p[1]:+.2f}, {p[2]:+.2f}) m · |v| = {np.linalg.norm(v):.2f} m/s · "
                      f"mean Ω = {w.mean():.0f} rad/s")
            selected_label = next((k for k, v in labels.items() if v == track.run_id), NO_RUN)
            return _Frame(track, self._t, p.copy(), q.copy(), self._rotor_angles.copy(), i, status, options,
                          selected_label, (track.run_id, track.version, self._show_satellite), self._speed, state)

    def _build_scene(self) -> None:
        scene = self._server.scene
        h = self._handles
        h["grid"] = scene.add_grid("/lab/floor", width=4.0, height=4.0, cell_size=0.5, plane="xy")
        h["volume"] = scene.add_line_segments("/lab/volume", _box_edges(np.array([-2.0, -2.0, 0.0]),
                                                                        np.array([2.0, 2.0, 3.0])),
                                              (120, 120, 120), thickness=1.5, thickness_units="screen")
        h["world_axes"] = scene.add_frame("/lab/world_axes", axes_length=0.4, axes_radius=0.01)
        h["reference"] = scene.add_line_segments("/lab/reference", _polyline_segments(np.zeros((1, 3))),
                                                 REFERENCE_COLOR, thickness=2.5, thickness_units="screen")
        h["trail"] = scene.add_line_segments("/lab/trail", _polyline_segments(np.zeros((1, 3))), TRAIL_COLOR,
                                             thickness=3.0, thickness_units="screen")
        self._build_quad(0.23)
        # Satellite group: LVLH frame of the target, drawn beside the lab (placed per run).
        h["sat_root"] = scene.add_frame("/satellite", show_axes=False, position=(0.0, 6.0, 1.5), visible=False)
        h["sat_lvlh"] = scene.add_frame("/satellite/lvlh", axes_length=0.6, axes_radius=0.015,
                                        wxyz=_quaternion_from_matrix(LAB_FROM_LVLH))
        h["sat_target"] = scene.add_icosphere("/satellite/lvlh/target", radius=0.06, color=(60, 60, 60))
        h["sat_track"] = scene.add_line_segments("/satellite/lvlh/track", _polyline_segments(np.zeros((1, 3))),
                                                 SATELLITE_TRACK_COLOR, thickness=2.5, thickness_units="screen")
        h["sat_mapped"] = scene.add_line_segments("/satellite/lvlh/mapped_back", _polyline_segments(np.zeros((1, 3))),
                                                  MAPPED_BACK_COLOR, thickness=2.0, thickness_units="screen")
        h["sat_quad"] = scene.add_icosphere("/satellite/lvlh/quadrotor_mapped_back", radius=0.05, color=MAPPED_BACK_COLOR)
        h["sat_body"] = scene.add_frame("/satellite/lvlh/body", axes_length=0.3, axes_radius=0.012)
        h["sat_box"] = scene.add_box("/satellite/lvlh/body/bus", color=(200, 170, 60), dimensions=(0.2, 0.2, 0.3))
        for side in (-1, 1):
            scene.add_box(f"/satellite/lvlh/body/panel{'+' if side > 0 else '-'}", color=(40, 60, 140),
                          dimensions=(0.02, 0.45, 0.2), position=(0.0, side * 0.33, 0.0))
        h["sat_label"] = scene.add_label("/satellite/label", "satellite in LVLH around the target (× λ_L)",
                                         position=(0.0, 0.0, 1.2), anchor="bottom-center")
        h["lab_label"] = scene.add_label("/lab/label", "lab flight volume", position=(0.0, 0.0, 3.1),
                                         anchor="bottom-center")

    def _build_quad(self, arm: float) -> None:
        scene = self._server.scene
        h = self._handles
        quad = scene.add_frame("/lab/quad", axes_length=1.3 * arm, axes_radius=0.012 * arm / 0.23)
        h["quad"] = quad
        thickness = 0.06 * arm
        scene.add_box("/lab/quad/arm13", color=(70, 70, 70), dimensions=(2 * arm, thickness, 0.5 * thickness))
        scene.add_box("/lab/quad/arm24", color=(70, 70, 70), dimensions=(thickness, 2 * arm, 0.5 * thickness))
        scene.add_box("/lab/quad/hub", color=(30, 30, 30), dimensions=(0.35 * arm, 0.35 * arm, 0.15 * arm))
        vertices, faces = _disc_mesh(0.45 * arm)
        rotor_colors = [(220, 60, 60), (230, 230, 230), (230, 230, 230), (230, 230, 230)]  # rotor 1 (front) red
        h["rotors"] = []
        for k in range(4):
            hub = ROTOR_LAYOUT[k] * arm + np.array([0.0, 0.0, 0.12 * arm])
            rotor = scene.add_frame(f"/lab/quad/rotor{k + 1}", show_axes=False, position=hub)
            scene.add_mesh_simple(f"/lab/quad/rotor{k + 1}/disc", vertices, faces, color=rotor_colors[k],
                                  opacity=0.35, side="double", cast_shadow=False)
            scene.add_box(f"/lab/quad/rotor{k + 1}/blade", color=(20, 20, 20),
                          dimensions=(0.9 * arm, 0.08 * arm, 0.02 * arm))
            h["rotors"].append(rotor)
        h["arm_length"] = arm

    def _build_gui(self) -> None:
        gui = self._server.gui
        h = self._handles
        with gui.add_folder("Playback"):
            h["status"] = gui.add_markdown("**No run yet.**")
            h["run"] = gui.add_dropdown("Run", (NO_RUN,), hint="Which run to show")
            h["play"] = gui.add_button("Play", icon=None, hint="Play the selected run")
            h["pause"] = gui.add_button("Pause", hint="Hold the current time")
            h["restart"] = gui.add_button("Restart", hint="Back to t = 0 and play")
            h["speed"] = gui.add_slider("Speed (× real time)", min=SPEED_MIN, max=SPEED_MAX, step=0.25,
                                        initial_value=1.0, marks=((0.25, "¼"), (1.0, "1"), (5.0, "5"), (10.0, "10")))
            h["follow"] = gui.add_checkbox("Show newest run", True, hint="Select each new run as it arrives")
            h["show_satellite"] = gui.add_checkbox("Satellite group", True,
                                                   hint="Show the satellite in its LVLH frame (emulation runs)")
        with gui.add_folder("Legend", expand_by_default=False):
            gui.add_markdown("Blue: reference · orange: flown trail · grey box: flight volume · "
                             "red rotor: rotor 1 (+x, front) · axes: red x, green y, blue z (body).  \n"
                             "Satellite group: purple = satellite's own LVLH track, orange = quadrotor "
                             "track mapped back (both × λ_L). Rotors are drawn at 1/25 of their speed.")

        h["play"].on_click(lambda _event: self.play())
        h["pause"].on_click(lambda _event: self.pause())
        h["restart"].on_click(lambda _event: self.restart())
        h["speed"].on_update(lambda event: self.set_speed(float(event.target.value)))

        def on_run(event: Any) -> None:
            if getattr(self._renderer_writing, "active", False):
                return
            run_id = self._labels.get(event.target.value)
            if run_id is not None and run_id != self.selected_run_id:
                self.select(run_id)
                self.play()

        h["run"].on_update(on_run)

        def on_follow(event: Any) -> None:
            with self._lock:
                self._follow_newest = bool(event.target.value)

        def on_satellite(event: Any) -> None:
            with self._lock:
                self._show_satellite = bool(event.target.value)

        h["follow"].on_update(on_follow)
        h["show_satellite"].on_update(on_satellite)

    def _render(self, frame: _Frame) -> None:
        self._renderer_writing.active = True
        try:
            self._render_locked(frame)
        finally:
            self._renderer_writing.active = False

    def _render_locked(self, frame: _Frame) -> None:
        h = self._handles
        with self._server.atomic():
            if frame.options != self._last_options:
                h["run"].options = frame.options
                self._last_options = frame.options
            if h["run"].value != frame.selected_label and frame.selected_label in frame.options:
                h["run"].value = frame.selected_label
            if frame.geometry_key != self._geometry_key:
                self._render_geometry(frame.track)
                self._geometry_key = frame.geometry_key
                self._trail_index = -1
            track = frame.track
            h["quad"].position = frame.position
            h["quad"].wxyz = frame.wxyz
            for rotor, angle in zip(h["rotors"], frame.rotor_angles):
                rotor.wxyz = _yaw_quaternion(float(angle))
            now = time.monotonic()
            settled = frame.state != "playing" and frame.state != "live (computing)"
            if track is not None and frame.index != self._trail_index and (
                    settled or self._trail_index < 0 or now - self._trail_sent_at >= TRAIL_PERIOD_S):
                trail = np.vstack([track.position_m[: frame.index + 1], frame.position[None]])
                h["trail"].points = _polyline_segments(trail)
                self._trail_index = frame.index
                self._trail_sent_at = now
            if track is not None and track.satellite is not None and self._show_satellite:
                self._render_satellite(track, frame)
            if abs(h["speed"].value - frame.speed) > 1e-9:
                h["speed"].value = frame.speed
            if frame.status != self._last_status and (
                    frame.state != self._last_state or now - self._status_sent_at >= STATUS_PERIOD_S):
                h["status"].content = frame.status
                self._last_status = frame.status
                self._last_state = frame.state
                self._status_sent_at = now

    def _render_geometry(self, track: _Track | None) -> None:
        h = self._handles
        if track is None:
            return
        lo, hi = track.volume
        size = hi - lo
        h["volume"].points = _box_edges(lo, hi)
        centre = (lo + hi) / 2
        reach = float(np.linalg.norm(size))
        self._server.initial_camera.look_at = centre
        self._server.initial_camera.position = centre + reach * np.array([-0.9, -1.1, 0.7])
        h["grid"].position = ((lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2])
        h["grid"].width, h["grid"].height = float(size[0]), float(size[1])
        h["lab_label"].position = ((lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, hi[2] + 0.1)
        if abs(track.arm_length_m - h["arm_length"]) > 1e-9:
            for name in ("quad",):
                h[name].remove()
            self._build_quad(track.arm_length_m)
        if track.reference_m is not None:
            h["reference"].points = _polyline_segments(track.reference_m)
            h["reference"].visible = True
        else:
            h["reference"].visible = False
        sat = track.satellite
        visible = sat is not None and self._show_satellite
        h["sat_root"].visible = visible
        if not visible:
            return
        # Beside the lab on its +x side, at the height of the lab's centre, drawn at the lab's scale
        # (orbit metres × λ_L) in lab-aligned axes, so the two groups can be compared by eye.
        scale = sat.length_scale
        m = sat.lab_from_lvlh
        world = np.vstack([sat.position_m * scale @ m.T, np.zeros((1, 3))])
        box_lo, box_hi = world.min(axis=0), world.max(axis=0)
        half_length = 0.5 * (box_hi[0] - box_lo[0])
        centre = (lo + hi) / 2
        gap = 0.25 * float(size[0]) + 0.5
        target = np.array([hi[0] + gap + half_length, centre[1], centre[2]])
        origin = target - (box_lo + box_hi) / 2
        h["sat_root"].position = origin
        # Frame both groups: look at the middle from the lab's -y side, a little above.
        both_lo = np.minimum(lo, origin + box_lo)
        both_hi = np.maximum(hi, origin + box_hi)
        middle = (both_lo + both_hi) / 2
        reach = float(np.linalg.norm(both_hi - both_lo))
        self._server.initial_camera.look_at = middle
        self._server.initial_camera.position = middle + reach * np.array([0.15, -1.05, 0.45])
        h["sat_track"].points = _polyline_segments(sat.position_m * scale)
        h["sat_mapped"].points = _polyline_segments(sat.lab_to_lvlh(track.position_m) * scale)
        h["sat_lvlh"].wxyz = _quaternion_from_matrix(m)
        h["sat_body"].wxyz = sat.attitude_wxyz
        icon = 0.1 * float(np.max(size))
        h["sat_body"].scale = icon / 0.3 * 1.0
        h["sat_label"].position = ((box_lo + box_hi) / 2 * np.array([1.0, 1.0, 0.0])) + np.array([0.0, 0.0, box_hi[2] + 0.3])

    def _render_satellite(self, track: _Track, frame: _Frame) -> None:
        sat = track.satellite
        i, f = track.index_at(frame.t)
        j = min(i + 1, len(sat.position_m) - 1)
        lvlh = (1 - f) * sat.position_m[i] + f * sat.position_m[j]
        self._handles["sat_body"].position = lvlh * sat.length_scale
        self._handles["sat_quad"].position = sat.lab_to_lvlh(frame.position[None])[0] * sat.length_scale
