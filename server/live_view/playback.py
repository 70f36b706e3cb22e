"""Playback state of the live view: the runs it keeps (finished or still streaming), which one is
shown, play / pause / speed / time, and the frame to draw next. Pure data and numpy: no viser here,
so every rule can be tested without a browser.

Thread-safety is the caller's (:class:`~server.live_view.view.LiveView` holds one lock around
every call).
"""
from __future__ import annotations

import dataclasses
import math
import re
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from server.live_view.scene import DEFAULT_ARM_LENGTH_M, ROTOR_DIRECTIONS, SatelliteTrack, flight_volume, satellite_track

# Drawn rotor spin rate / true rotor speed. A real rotor (~225 rad/s) would alias at 30 frames/s;
# at 1/25 of its speed a hovering rotor turns about 1.4 times a second and a faster rotor visibly
# faster.
ROTOR_VISUAL_FRACTION = 0.04
SPEED_MIN, SPEED_MAX = 0.25, 10.0
MAX_SAMPLES_PER_RUN = 20_000       # playback samples kept per run (finished runs are thinned)
MAX_SAMPLE_RATE_HZ = 120.0         # finer recorded rows than this are thinned on publish
NO_RUN = "(no run yet)"


@dataclasses.dataclass
class RowsOf:
    """A result's (or a stream's) scenario with the times of the rows the view kept."""

    result: Any
    time_s: np.ndarray
    given_scenario: Any = None

    @property
    def scenario(self) -> Any:
        return self.given_scenario if self.given_scenario is not None else getattr(self.result, "scenario", None)


@dataclasses.dataclass
class Track:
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
    added_at: float = dataclasses.field(default_factory=time.time)  # wall clock, for the run list
    members: list[Track] | None = None  # a formation: every member's track, this one first
    formation_key: str | None = None    # the "<name>" of members published as "<name>/member i"
    member_index: int | None = None     # the "i" of a member published as "<name>/member i"

    @property
    def end_s(self) -> float:
        """The last time of the run (s): of its longest member for a formation."""
        ends = [float(m.time_s[-1]) for m in (self.members or [self]) if len(m.time_s)]
        return max(ends) if ends else 0.0

    @property
    def duration_s(self) -> float:
        return self.end_s - float(self.time_s[0]) if len(self.time_s) else 0.0

    @property
    def name(self) -> str:
        """The run's name (its label, else the scenario's name, else its id)."""
        if self.label and self.label != self.run_id:
            return self.label
        return getattr(self.scenario, "name", None) or self.run_id

    @property
    def title(self) -> str:
        """The run's name and when it arrived, for the status line and the run list (a name that
        already ends with a time of day, as the page's automatic names do, is not given a second)."""
        if re.search(r"\b\d{2}:\d{2}:\d{2}$", self.name):
            return self.name
        return f"{self.name} · {time.strftime('%H:%M:%S', time.localtime(self.added_at))}"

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


@dataclasses.dataclass
class MemberPose:
    """Where one formation member is drawn this frame (members after the first; the first is the
    frame's own position, attitude and rotor angles)."""

    track: Track
    position: np.ndarray
    wxyz: np.ndarray
    rotor_angles: np.ndarray
    index: int


@dataclasses.dataclass
class Frame:
    """What the renderer draws this frame (taken under the lock, drawn outside it)."""

    track: Track | None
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
    members: list[MemberPose] = dataclasses.field(default_factory=list)


def arm_length(scenario: Any) -> float:
    """The scenario's nominal arm length (m), or a generic frame's without a usable scenario."""
    try:
        return float(scenario.nominal_vehicle.arm_length_m)
    except Exception:  # a stream without a scenario, or an impossible one: draw a generic frame
        return DEFAULT_ARM_LENGTH_M


def finite_rows(*arrays: np.ndarray) -> np.ndarray:
    """Mask of the rows finite in every array."""
    mask = np.ones(len(arrays[0]), dtype=bool)
    for a in arrays:
        mask &= np.all(np.isfinite(a.reshape(len(a), -1)), axis=1)
    return mask


def make_track(run_id: str, label: str, time_s: np.ndarray, states: np.ndarray, reference: np.ndarray | None,
               arm: float, result: Any) -> Track:
    """A track of the finite rows of ``states`` (rows after a divergence are NaN)."""
    mask = finite_rows(states[:, :7], states[:, 13:17])
    if not mask.any():
        raise ValueError(f"run {run_id!r} has no finite state to show")
    wxyz = states[mask, 6:10]
    wxyz = wxyz / np.linalg.norm(wxyz, axis=1, keepdims=True)
    position = states[mask, 0:3]
    ref = None if reference is None else reference[mask]
    return Track(run_id=run_id, label=label, time_s=time_s[mask], position_m=position, wxyz=wxyz,
                 velocity_m_s=states[mask, 3:6], rotor_speeds_rad_s=states[mask, 13:17], reference_m=ref,
                 arm_length_m=arm, volume=flight_volume(result, position, ref))


def track_of_result(run_id: str, result: Any, label: str | None = None) -> Track:
    """A finished :class:`~sim_core.simulate.RunResult` thinned to at most MAX_SAMPLE_RATE_HZ and
    MAX_SAMPLES_PER_RUN samples (the last row always kept)."""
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
    track = make_track(run_id, label or getattr(scenario, "name", None) or run_id, time_s[idx], states[idx],
                       None if reference is None else reference[idx], arm_length(scenario), result)
    track.satellite = satellite_track(RowsOf(result, track.time_s))
    track.scenario = scenario
    return track


MEMBER_LABEL = re.compile(r"^(?P<name>.+)/member (?P<index>\d+)$")


def formation_track(formation_id: str, members: Sequence[Track], name: str,
                    formation_key: str | None = None) -> Track:
    """One run-list entry that plays every member of a formation together.

    Parameters
    ----------
    formation_id : str
        Id of the entry (the formation's id; the members keep their own run ids).
    members : sequence of Track
        The members' tracks in member order (two or more for a formation; one is allowed while a
        formation published member by member is still arriving).
    name : str
        The formation's name in the run list.
    formation_key : str, optional
        The ``<name>`` of members published one by one as ``"<name>/member i"``.

    Returns
    -------
    Track
        A copy of the first member's track (its pose is the frame's own) with ``members`` set to
        every member's track and the lab volume holding every member's flight.
    """
    if not members:
        raise ValueError("a formation needs at least one member")
    head = dataclasses.replace(members[0], run_id=formation_id, label=name, members=list(members),
                               formation_key=formation_key, added_at=time.time())
    lows = [m.volume[0] for m in members]
    highs = [m.volume[1] for m in members]
    head.volume = (np.min(lows, axis=0), np.max(highs, axis=0))
    return head


class Playback:
    """The runs kept and the playback state (not thread-safe: the view locks around it)."""

    def __init__(self, max_runs: int = 20) -> None:
        self.max_runs = int(max_runs)
        self.tracks: dict[str, Track] = {}
        self.selected: str | None = None
        self.playing = False
        self.speed = 1.0
        self.t = 0.0
        self.follow_newest = True
        self.show_satellite = True
        self.rotor_angles = np.zeros(4)
        self.member_rotor_angles: list[np.ndarray] = []  # formation members after the first
        self.labels: dict[str, str] = {}  # run-list label -> run id

    # --- runs -----------------------------------------------------------------------------------
    def add(self, track: Track, play: bool = True) -> None:
        """Keep ``track`` (replacing one of the same id; dropping the oldest past ``max_runs``) and
        show it when "show newest run" is on or nothing is shown."""
        self.tracks.pop(track.run_id, None)
        self.tracks[track.run_id] = track
        while len(self.tracks) > self.max_runs:
            oldest = next(iter(self.tracks))
            if oldest == self.selected and len(self.tracks) > 1:
                oldest = list(self.tracks)[1]
            self.tracks.pop(oldest)
        if self.selected is not None and self.selected not in self.tracks:
            self.selected = None
        if self.follow_newest or self.selected is None:
            self.select(track.run_id)
            if play:
                self.playing = True

    def add_formation(self, formation_id: str, members: Sequence[Track], name: str) -> None:
        """Keep a formation as one entry (its members' own entries, e.g. streamed ones, dropped)."""
        for member in members:
            if member.run_id != formation_id:
                self.tracks.pop(member.run_id, None)
        self.add(formation_track(formation_id, members, name), play=True)

    def add_member(self, track: Track) -> bool:
        """File a run labelled ``"<name>/member i"`` under the formation entry of that name.

        The newest entry whose ``formation_key`` is ``<name>`` and that has no member ``i`` yet
        takes it; otherwise a new formation entry (id ``"<name>/formation"`` made unique) starts
        with it. Answers False when the label names no member (the run is a single run).
        """
        match = MEMBER_LABEL.match(track.label or "")
        if match is None:
            return False
        key, index = match["name"], int(match["index"])
        track.member_index = index
        group = None
        for entry in reversed(self.tracks.values()):
            if entry.formation_key == key:
                if all(m.member_index != index for m in entry.members or []):
                    group = entry
                break
        if group is None:
            formation_id, k = f"{key}/formation", 2
            while formation_id in self.tracks:
                formation_id, k = f"{key}/formation ({k})", k + 1
            members = [track]
        else:
            formation_id = group.run_id
            members = sorted([*group.members, track], key=lambda m: m.member_index or 0)
        self.tracks.pop(track.run_id, None)
        entry = formation_track(formation_id, members, key, formation_key=key)
        if group is not None:
            entry.added_at = group.added_at
            entry.version = group.version + 1
        self.add(entry, play=True)
        return True

    def stream(self, run_id: str, times: Sequence[float] | np.ndarray, states: np.ndarray,
               reference: np.ndarray | None, scenario: Any, label: str | None) -> None:
        """Append rows of a run still computing (see :meth:`LiveView.stream`)."""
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
        track = self.tracks.get(run_id)
        if track is None or track.complete:
            holder = RowsOf(None, times, scenario)
            name = label or getattr(scenario, "name", None) or run_id
            track = make_track(run_id, name, times, states, ref, arm_length(scenario), holder)
            track.scenario = scenario
            track.satellite = satellite_track(RowsOf(None, track.time_s, scenario))
            track.complete = False
            self.add(track, play=False)
            return
        if len(track.time_s) and times[0] <= track.time_s[-1]:
            keep = times > track.time_s[-1]
            times, states = times[keep], states[keep]
            ref = None if ref is None else ref[keep]
            if not len(times):
                return
        mask = finite_rows(states[:, :17])
        track.time_s = np.concatenate([track.time_s, times[mask]])
        track.position_m = np.concatenate([track.position_m, states[mask, 0:3]])
        track.wxyz = np.concatenate([track.wxyz, states[mask, 6:10] / np.linalg.norm(states[mask, 6:10], axis=1, keepdims=True)])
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
            track.satellite = satellite_track(RowsOf(None, track.time_s, track.scenario))
        elif mask.any():  # no lab volume given: the box grows with the flight
            lo, hi = track.volume
            added = states[mask, 0:3]
            track.volume = (np.minimum(lo, added.min(axis=0) - 0.5), np.maximum(hi, added.max(axis=0) + 0.5))
        track.version += 1

    def finish(self, run_id: str) -> None:
        """Mark a streamed run complete: it stays at its last row, ready to replay."""
        track = self.tracks.get(run_id)
        if track is None:
            raise KeyError(run_id)
        track.complete = True
        track.version += 1
        if self.selected == run_id:
            self.t = float(track.time_s[-1])
            self.playing = False

    # --- controls -------------------------------------------------------------------------------
    def current(self) -> Track | None:
        return self.tracks.get(self.selected) if self.selected else None

    def select(self, run_id: str) -> None:
        if run_id not in self.tracks:
            raise KeyError(run_id)
        self.selected = run_id
        self.t = float(self.tracks[run_id].time_s[0])

    def play(self) -> None:
        track = self.current()
        if track is not None and self.t >= track.end_s and track.complete:
            self.t = float(track.time_s[0])
        self.playing = True

    def restart(self) -> None:
        track = self.current()
        if track is not None:
            self.t = float(track.time_s[0])
        self.playing = True

    def set_speed(self, speed: float) -> None:
        if not math.isfinite(speed):
            raise ValueError("speed must be finite")
        self.speed = float(min(max(speed, SPEED_MIN), SPEED_MAX))

    def seek(self, t: float) -> None:
        track = self.current()
        if track is not None:
            self.t = float(min(max(t, track.time_s[0]), track.end_s))

    # --- frames ---------------------------------------------------------------------------------
    def run_labels(self) -> dict[str, str]:
        """Run-list label (name and arrival time, made unique) -> run id, oldest first."""
        labels: dict[str, str] = {}
        for track in self.tracks.values():
            label = track.title
            k = 2
            while label in labels:
                label = f"{track.title} ({k})"
                k += 1
            labels[label] = track.run_id
        return labels

    def next_frame(self, wall_dt: float) -> Frame:
        """Advance by ``wall_dt`` seconds of wall time and say what to draw."""
        self.labels = labels = self.run_labels()
        options = tuple(labels) or (NO_RUN,)
        track = self.current()
        if track is None:
            return Frame(None, 0.0, np.zeros(3), np.array([1.0, 0, 0, 0]), self.rotor_angles.copy(), 0,
                         "**No run yet.** Run an emulation from the page (or `POST /api/runs`); it plays here.",
                         options, NO_RUN, ("none",), self.speed)
        t_old = self.t
        if not track.complete:
            self.t = float(track.time_s[-1])  # live: show the newest row
            sim_dt = wall_dt
        else:
            if self.playing:
                self.t = min(self.t + wall_dt * self.speed, track.end_s)
                if self.t >= track.end_s:
                    self.playing = False
            sim_dt = max(0.0, self.t - t_old)
        p, q, w, i = track.pose_at(self.t)
        self.rotor_angles = (self.rotor_angles + ROTOR_DIRECTIONS * w * ROTOR_VISUAL_FRACTION * sim_dt) % (2 * np.pi)
        state = "live (computing)" if not track.complete else ("playing" if self.playing else "paused")
        v = track.velocity_m_s[i]
        members = self.member_poses(track, sim_dt)
        where = (f"p = ({p[0]:+.2f}, {p[1]:+.2f}, {p[2]:+.2f}) m · |v| = {np.linalg.norm(v):.2f} m/s · "
                 f"mean Ω = {w.mean():.0f} rad/s")
        if track.members:  # one line per member: where each quadrotor is now
            lines = [f"member 1: p = ({p[0]:+.3f}, {p[1]:+.3f}, {p[2]:+.3f}) m · |v| = {np.linalg.norm(v):.2f} m/s"]
            for k, pose in enumerate(members, start=2):
                q_ = pose.position
                v_ = pose.track.velocity_m_s[pose.index]
                lines.append(f"member {k}: p = ({q_[0]:+.3f}, {q_[1]:+.3f}, {q_[2]:+.3f}) m · |v| = {np.linalg.norm(v_):.2f} m/s")
            where = f"formation of {len(track.members)} quadrotors (one per satellite)  \n" + "  \n".join(lines)
        status = (f"**{track.name}** · t = {self.t:.2f} / {track.duration_s:.2f} s · {state} · "
                  f"{self.speed:g}× real time  \n" + where)
        selected_label = next((k for k, v in labels.items() if v == track.run_id), NO_RUN)
        return Frame(track, self.t, p.copy(), q.copy(), self.rotor_angles.copy(), i, status, options,
                     selected_label, (track.run_id, track.version, self.show_satellite), self.speed, state,
                     members)

    def member_poses(self, track: Track, sim_dt: float) -> list[MemberPose]:
        """Poses of a formation's members after the first at the current time (none for a single run)."""
        others = (track.members or [])[1:]
        while len(self.member_rotor_angles) < len(others):
            self.member_rotor_angles.append(np.zeros(4))
        poses = []
        for k, member in enumerate(others):
            p, q, w, i = member.pose_at(self.t)
            angles = (self.member_rotor_angles[k] + ROTOR_DIRECTIONS * w * ROTOR_VISUAL_FRACTION * sim_dt) % (2 * np.pi)
            self.member_rotor_angles[k] = angles
            poses.append(MemberPose(member, p.copy(), q.copy(), angles.copy(), i))
        return poses
