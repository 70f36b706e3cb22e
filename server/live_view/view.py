""":class:`LiveView`: the viser server, its playback thread, and the public API the REST routes
use (publish a finished run, stream a computing one) — composed of the scene
(:mod:`server.live_view.scene`), the playback state (:mod:`server.live_view.playback`) and the
control panel (:mod:`server.live_view.gui`).

Threading: one playback thread renders at ``rate_hz`` (30 Hz by default) and is the only writer
to the scene. :meth:`LiveView.publish`, :meth:`LiveView.stream` and the GUI callbacks (which run in
viser's thread pool) only change the playback state under ``self._lock``; the API thread that
publishes a run never waits on rendering.
"""
from __future__ import annotations

import threading
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from server.live_view.gui import Panel
from server.live_view.playback import Frame, Playback, Track, track_of_result
from server.live_view.scene import Scene, polyline_segments
from sim_core import quaternion

TRAIL_PERIOD_S = 0.1               # the trail is re-sent at most this often while playing
FOLLOW_PERIOD_S = 0.1              # the camera follows the quadrotor at most this often


class LiveView:
    """viser live view of quadrotor runs (see :mod:`server.live_view` for the scene and the GUI).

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
        self.autoplay = autoplay
        self._lock = threading.RLock()          # playback state and tracks
        self._scene_lock = threading.Lock()     # one writer to the scene at a time
        self._playback = Playback(max_runs)
        self._follow_vehicle = False
        self._follow_zoom = False  # move in close on the next frame (following was just turned on)
        self._reframe = False
        self._server: Any = None
        self._scene: Scene | None = None
        self._panel: Panel | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._geometry_key: tuple | None = None
        self._trail_index = -1
        self._trail_sent_at = 0.0
        self._followed_at = 0.0
        self.frames_rendered = 0
        self._rate_window: list[float] = []
        self._handles: dict[str, Any] = {}

    @property
    def max_runs(self) -> int:
        return self._playback.max_runs

    # --- lifecycle ------------------------------------------------------------------------------
    def start(self) -> None:
        """Start viser, build the scene and the GUI, and start the playback thread."""
        if self._server is not None:
            return
        import viser  # imported here: the API and the CLI start without it

        self._server = viser.ViserServer(host=self.host, port=self._requested_port, verbose=False)
        self._server.scene.set_up_direction("+z")
        self._scene = Scene(self._server, self._handles)
        self._scene.build()
        self._panel = Panel(self._server, self._handles, self)
        self._panel.build()
        self._server.on_client_connect(self._on_connect)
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

    def _on_connect(self, client: Any) -> None:
        """A new client starts framed on the flight volume and the vehicle."""
        if self._scene is not None:
            position, look_at = self._scene.camera
            Scene.aim(client, position, look_at)

    # --- feeding runs -----------------------------------------------------------------------------
    def publish(self, run_id: str, result: Any, label: str | None = None) -> None:
        """Add a finished run (a :class:`~sim_core.simulate.RunResult`) and, when "show newest run"
        is on, select it and replay it from the start. Replaces a streamed run of the same id.
        The run list shows ``label`` (default: the scenario's name) and when it arrived.

        A label ``"<name>/member i"`` files the run as member ``i`` of the formation ``<name>``:
        members published one after the other play together as one entry (as
        :meth:`publish_formation` shows them)."""
        track = track_of_result(run_id, result, label)
        with self._lock:
            if not self._playback.add_member(track):
                self._playback.add(track, play=True)

    def publish_formation(self, formation_id: str, members: Sequence[tuple[str, Any]], name: str) -> None:
        """Add a flown formation as one entry that plays every member together.

        Parameters
        ----------
        formation_id : str
            Id of the entry (the formation's id).
        members : sequence of (run_id, RunResult)
            Every member's stored run id and result, in member order (member 1 first).
        name : str
            The formation's name in the run list (its arrival time is added).

        Each member gets its own quadrotor, trail and reference in the lab and its satellite in the
        one LVLH frame around the target; members' own entries (streamed ones) are replaced.
        """
        if not members:
            raise ValueError("a formation needs at least one member")
        tracks = [track_of_result(run_id, result, f"{name}/member {i}")
                  for i, (run_id, result) in enumerate(members, start=1)]
        for i, track in enumerate(tracks, start=1):
            track.member_index = i
        with self._lock:
            self._playback.add_formation(formation_id, tracks, name)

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
            Used on the first chunk for the frame size, the flight volume and the run's name.
        label : str, optional
            Name in the run list (default: the scenario's name).

        While a run streams and is selected, the view shows its newest row; :meth:`finish` ends
        the stream and leaves it ready to replay.
        """
        with self._lock:
            self._playback.stream(run_id, times, states, reference, scenario, label)

    def finish(self, run_id: str) -> None:
        """Mark a streamed run complete: it stays at its last row, ready to replay."""
        with self._lock:
            self._playback.finish(run_id)

    # --- playback controls (thread-safe; the GUI calls these) ------------------------------------
    def run_ids(self) -> list[str]:
        """Ids of the runs kept, oldest first."""
        with self._lock:
            return list(self._playback.tracks)

    def run_labels(self) -> dict[str, str]:
        """Run-list label (name · arrival time) -> run id, oldest first."""
        with self._lock:
            return self._playback.run_labels()

    def run_for_label(self, label: str) -> str | None:
        with self._lock:
            return self._playback.labels.get(label) or self._playback.run_labels().get(label)

    def select(self, run_id: str) -> None:
        """Show ``run_id`` from its start, paused (raises KeyError for an unknown id)."""
        with self._lock:
            self._playback.select(run_id)
            self._playback.playing = False

    def play(self) -> None:
        """Play the selected run (from the start when it had reached its end)."""
        with self._lock:
            self._playback.play()

    def pause(self) -> None:
        """Hold the current time."""
        with self._lock:
            self._playback.playing = False

    def restart(self) -> None:
        """Go back to the start of the selected run and play."""
        with self._lock:
            self._playback.restart()

    def set_speed(self, speed: float) -> None:
        """Playback speed in multiples of real time, clipped to [0.25, 10]."""
        with self._lock:
            self._playback.set_speed(speed)

    def seek(self, t: float) -> None:
        """Show run time ``t`` (s) of the selected run."""
        with self._lock:
            self._playback.seek(t)

    def set_follow_newest(self, on: bool) -> None:
        with self._lock:
            self._playback.follow_newest = bool(on)

    def set_show_satellite(self, on: bool) -> None:
        with self._lock:
            self._playback.show_satellite = bool(on)

    def set_follow_vehicle(self, on: bool) -> None:
        """Keep every client's camera aimed at the quadrotor while on: turned on, the camera first
        moves in to ``FOLLOW_DISTANCE_ARMS`` arm lengths from it; then the distance is the user's."""
        with self._lock:
            self._follow_vehicle = bool(on)
            self._follow_zoom = bool(on)

    def frame_flight(self) -> None:
        """Point every client's camera at the flight volume and the quadrotor again."""
        with self._lock:
            self._reframe = True

    @property
    def selected_run_id(self) -> str | None:
        with self._lock:
            return self._playback.selected

    @property
    def playing(self) -> bool:
        with self._lock:
            return self._playback.playing

    @property
    def speed(self) -> float:
        with self._lock:
            return self._playback.speed

    @property
    def playback_time_s(self) -> float:
        """Run time (s) of the pose shown."""
        with self._lock:
            return self._playback.t

    @property
    def frame_rate_hz(self) -> float:
        """Frames rendered per second over the last two seconds of the playback thread."""
        window = list(self._rate_window)
        if len(window) < 2 or window[-1] <= window[0]:
            return 0.0
        return (len(window) - 1) / (window[-1] - window[0])

    @property
    def camera_pose(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(position, look-at) a client gets on connect: framing the flight volume and the vehicle."""
        return None if self._scene is None else self._scene.camera

    @property
    def quad_handle(self) -> Any:
        """The scene handle of the quadrotor body frame (``/lab/quad``)."""
        return self._handles.get("quad")

    @property
    def member_quad_handles(self) -> list[Any]:
        """The body frames of every quadrotor of the run shown: one for a single run, one per
        member (in member order) for a formation."""
        with self._lock:
            track = self._playback.current()
        n = len(track.members) if track is not None and track.members else 1
        return [self._handles["quad"]] + [m["quad"] for m in self._handles.get("members", [])[: n - 1]]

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
        with self._lock:
            frame = self._playback.next_frame(max(0.0, float(wall_dt_s)))
            show_satellite = self._playback.show_satellite
            follow, reframe = self._follow_vehicle, self._reframe
            zoom = follow and self._follow_zoom
            self._reframe = False
            self._follow_zoom = False
        if self._server is None:
            return
        with self._scene_lock:
            self._render(frame, show_satellite, follow, reframe, zoom)
        self.frames_rendered += 1
        now = time.perf_counter()
        self._rate_window.append(now)
        while self._rate_window and now - self._rate_window[0] > 2.0:
            self._rate_window.pop(0)

    def _render(self, frame: Frame, show_satellite: bool, follow: bool, reframe: bool, zoom: bool = False) -> None:
        h = self._handles
        scene = self._scene
        with self._server.atomic():
            self._panel.update(frame)
            if frame.geometry_key != self._geometry_key:
                scene.draw_run(frame.track, show_satellite)
                self._geometry_key = frame.geometry_key
                self._trail_index = -1
            track: Track | None = frame.track
            h["quad"].position = frame.position
            h["quad"].wxyz = frame.wxyz
            for rotor, angle in zip(h["rotors"], frame.rotor_angles):
                rotor.wxyz = quaternion.from_yaw(float(angle))
            members = [(pose, scene.member_handles(k, pose.track.arm_length_m)) for k, pose in enumerate(frame.members)]
            if members:
                h["quad_label"].position = frame.position + np.array([0.0, 0.0, 2.0 * h["arm_length"]])
            for pose, mh in members:
                mh["quad"].position = pose.position
                mh["quad"].wxyz = pose.wxyz
                for rotor, angle in zip(mh["rotors"], pose.rotor_angles):
                    rotor.wxyz = quaternion.from_yaw(float(angle))
                mh["label"].position = pose.position + np.array([0.0, 0.0, 2.0 * mh["arm_length"]])
            now = time.monotonic()
            settled = frame.state not in ("playing", "live (computing)")
            if track is not None and frame.index != self._trail_index and (
                    settled or self._trail_index < 0 or now - self._trail_sent_at >= TRAIL_PERIOD_S):
                trail = np.vstack([track.position_m[: frame.index + 1], frame.position[None]])
                h["trail"].points = polyline_segments(trail)
                for pose, mh in members:  # every member's trail up to the same time
                    mh["trail"].points = polyline_segments(
                        np.vstack([pose.track.position_m[: pose.index + 1], pose.position[None]]))
                self._trail_index = frame.index
                self._trail_sent_at = now
            if track is not None and track.satellite is not None and show_satellite:
                scene.draw_satellite(track, frame.t, frame.position)
                for pose, mh in members:
                    if pose.track.satellite is not None:
                        scene.draw_satellite(pose.track, frame.t, pose.position, mh)
            if track is not None and reframe:
                lo, hi = track.volume
                scene.frame_camera(lo, hi, frame.position)
            if track is not None and follow and (zoom or now - self._followed_at >= FOLLOW_PERIOD_S):
                self._followed_at = now
                if zoom:  # the pose a client connecting now gets, and the one the tests read
                    scene.camera = scene.follow_pose(frame.position, scene.camera[0] - scene.camera[1])
                for client in self._server.get_clients().values():
                    offset = np.asarray(client.camera.position) - np.asarray(client.camera.look_at)
                    if zoom:
                        position, look_at = scene.follow_pose(frame.position, offset)
                    else:
                        position, look_at = frame.position + offset, frame.position
                    Scene.aim(client, position, look_at)
