"""MAVLink offboard setpoints for PX4 / ArduPilot: ``SET_POSITION_TARGET_LOCAL_NED`` from the lab flight.

Frame convention (lab → local NED)
----------------------------------
The lab frame is right-handed with z up. By default lab x points east and lab y north (lab = ENU),
so ``north = y``, ``east = x``, ``down = −z``. ``heading_offset_deg`` turns the lab about the
vertical: it is the compass heading (clockwise from north) of the lab's +y axis, so with heading ψ0

    north = −sin ψ0 · x + cos ψ0 · y,   east = cos ψ0 · x + sin ψ0 · y,   down = −z,

plus ``origin_ned_m``, the NED position of the lab origin in the vehicle's local frame. Velocities
and accelerations turn the same way (without the origin). Yaw: the lab's yaw is counter-clockwise
from lab x about z up; NED yaw is clockwise from north about down, ``yaw_ned = π/2 + ψ0 − yaw_lab``,
wrapped to (−π, π].

Each message carries position, velocity and acceleration (as feed-forward) and yaw; the type mask
ignores only the yaw rate (``POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE``). The telemetry log is
the usual ``.tlog``: each message prefixed by its time as a big-endian uint64 of microseconds
since the Unix epoch. Warnings of a forced export are ``STATUSTEXT`` messages at its start.
"""
from __future__ import annotations

import dataclasses
import json
import math
import struct
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pymavlink.dialects.v20 import common as mavlink2

from sim_core import quaternion
from sim_core.flight.piecewise import AT_REST_M_S, PiecewisePolynomial, transition_duration, transition_piece

Array = NDArray[np.float64]
TYPE_MASK = mavlink2.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
"""Use position, velocity, acceleration and yaw; ignore yaw rate."""
FRAME = mavlink2.MAV_FRAME_LOCAL_NED
SOURCE_SYSTEM = 255   # a ground station
SOURCE_COMPONENT = 190  # MAV_COMP_ID_MISSIONPLANNER
CSV_COLUMNS = ("t_s", "time_boot_ms", "north_m", "east_m", "down_m", "vn_m_s", "ve_m_s", "vd_m_s",
               "an_m_s2", "ae_m_s2", "ad_m_s2", "yaw_ned_rad", "x_m", "y_m", "z_m", "yaw_lab_rad")
STATUSTEXT_CHARS = 50
FRAME_PREFIX = "frame: "
ARM_TIMEOUT_S = 10.0
_FLU_FRD = np.diag([1.0, -1.0, -1.0])  # body FLU (lab) ↔ body FRD (MAVLink): the same matrix both ways


def use_mavlink2() -> None:
    """Make pymavlink's connections speak MAVLink 2 from their first message (as PX4 and ArduPilot do).

    A pymavlink connection starts in MAVLink 1 and switches on the first MAVLink 2 message it
    receives, replacing its encoder, whose sequence numbers restart at 0: the peer then counts a gap
    of lost messages that were never lost. pymavlink's own switch sets ``MAVLINK20`` and reloads the
    dialect; this does it up front.
    """
    import os

    from pymavlink import mavutil

    if os.environ.get("MAVLINK20") != "1" or not mavutil.mavlink.__name__.startswith("pymavlink.dialects.v20"):
        os.environ["MAVLINK20"] = "1"
        mavutil.set_dialect(mavutil.current_dialect)


def ascii_text(text: str) -> str:
    """``text`` with the unit signs MAVLink's ASCII ``STATUSTEXT`` cannot carry spelled out (``m/s²`` → ``m/s^2``).

    Parameters
    ----------
    text : str
        A warning or message, possibly with ², ³, °, µ, −, ×, λ.

    Returns
    -------
    str
        ASCII only: the listed signs spelled out, any other non-ASCII character replaced by ``?``.
    """
    for sign, spelled in (("²", "^2"), ("³", "^3"), ("°", " deg"), ("µ", "u"), ("−", "-"), ("×", "x"), ("λ", "lambda")):
        text = text.replace(sign, spelled)
    return text.encode("ascii", "replace").decode("ascii")


@dataclasses.dataclass(frozen=True)
class NedConvention:
    """Lab → local NED: heading of the lab's +y axis (deg, clockwise from north) and the lab origin in NED."""

    heading_offset_deg: float = 0.0
    origin_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @property
    def rotation(self) -> Array:
        """Matrix (3, 3): ``ned vector = R @ lab vector``."""
        h = math.radians(self.heading_offset_deg)
        s, c = math.sin(h), math.cos(h)
        return np.array([[-s, c, 0.0], [c, s, 0.0], [0.0, 0.0, -1.0]])

    def position(self, p_lab: Array) -> Array:
        """Lab position(s) (m) → local NED position(s) (m): ``R p + origin``.

        Parameters
        ----------
        p_lab : ndarray, shape (..., 3)
            Positions in the lab frame (inertial, z up), m.

        Returns
        -------
        ndarray, shape (..., 3)
            North, east, down in the vehicle's local NED frame (m), :attr:`origin_ned_m` added.
        """
        return np.asarray(p_lab, dtype=float) @ self.rotation.T + np.asarray(self.origin_ned_m, dtype=float)

    def vector(self, v_lab: Array) -> Array:
        """Lab vector(s) → NED vector(s): ``R v`` (velocity, acceleration; no origin).

        Parameters
        ----------
        v_lab : ndarray, shape (..., 3)
            Vectors in lab axes (inertial, z up), e.g. m/s or m/s².

        Returns
        -------
        ndarray, shape (..., 3)
            The same vectors in NED axes (north, east, down), same units.
        """
        return np.asarray(v_lab, dtype=float) @ self.rotation.T

    def yaw(self, yaw_lab: Array) -> Array:
        """Lab yaw (rad, counter-clockwise from lab x about z up) → NED yaw (rad, clockwise from north), wrapped to (−π, π].

        ``yaw_ned = π/2 + ψ0 − yaw_lab`` with ψ0 = :attr:`heading_offset_deg` in radians.

        Parameters
        ----------
        yaw_lab : ndarray or float
            Lab yaw angles (rad), any shape.

        Returns
        -------
        ndarray
            NED yaw angles (rad), shaped like ``yaw_lab``.
        """
        y = 0.5 * math.pi + math.radians(self.heading_offset_deg) - np.asarray(yaw_lab, dtype=float)
        return np.pi - np.mod(np.pi - y, 2.0 * np.pi)  # wrap to (−π, π]

    def yaw_to_lab(self, yaw_ned: Array) -> Array:
        """NED yaw (rad, clockwise from north) → lab yaw (rad, counter-clockwise from lab x), wrapped to (−π, π].

        Parameters
        ----------
        yaw_ned : ndarray or float
            NED yaw angles (rad), any shape.

        Returns
        -------
        ndarray
            Lab yaw angles (rad), ``π/2 + ψ0 − yaw_ned`` wrapped; the map is its own inverse.
        """
        y = 0.5 * math.pi + math.radians(self.heading_offset_deg) - np.asarray(yaw_ned, dtype=float)
        return np.pi - np.mod(np.pi - y, 2.0 * np.pi)

    def position_to_lab(self, p_ned: Array) -> Array:
        """Local NED position(s) (m) → lab position(s) (m): ``Rᵀ (p − origin)``.

        Parameters
        ----------
        p_ned : ndarray, shape (..., 3)
            North, east, down in the vehicle's local frame (m).

        Returns
        -------
        ndarray, shape (..., 3)
            Positions in the lab frame (inertial, z up), m.
        """
        return (np.asarray(p_ned, dtype=float) - np.asarray(self.origin_ned_m, dtype=float)) @ self.rotation

    def vector_to_lab(self, v_ned: Array) -> Array:
        """NED vector(s) → lab vector(s) (velocity, acceleration): ``Rᵀ v``.

        Parameters
        ----------
        v_ned : ndarray, shape (..., 3)
            Vectors in NED axes, e.g. m/s or m/s².

        Returns
        -------
        ndarray, shape (..., 3)
            The same vectors in lab axes (z up), same units.
        """
        return np.asarray(v_ned, dtype=float) @ self.rotation

    def attitude(self, q_lab: Array) -> Array:
        """Lab attitude (scalar-first, body FLU → lab) → MAVLink attitude (scalar-first, body FRD → NED).

        ``R_ned,frd = R · R_lab,flu · diag(1, −1, −1)`` with ``R`` the lab → NED rotation of the convention.

        Parameters
        ----------
        q_lab : ndarray, shape (4,)
            Unit quaternion ``[w, x, y, z]`` rotating body FLU (front, left, up) axes into the lab frame.

        Returns
        -------
        ndarray, shape (4,)
            Unit quaternion rotating body FRD (front, right, down) axes into NED, in canonical sign.
        """
        r = self.rotation @ quaternion.to_rotation_matrix(np.asarray(q_lab, dtype=float)) @ _FLU_FRD
        return quaternion.canonical(quaternion.from_rotation_matrix(r))

    def attitude_to_lab(self, q_ned: Array) -> Array:
        """MAVLink attitude (scalar-first, body FRD → NED) → lab attitude (scalar-first, body FLU → lab).

        The inverse of :meth:`attitude`: ``R_lab,flu = Rᵀ · R_ned,frd · diag(1, −1, −1)``.

        Parameters
        ----------
        q_ned : ndarray, shape (4,)
            Unit quaternion ``[w, x, y, z]`` rotating body FRD axes into NED (as MAVLink ``ATTITUDE_QUATERNION``).

        Returns
        -------
        ndarray, shape (4,)
            Unit quaternion rotating body FLU axes into the lab frame, in canonical sign.
        """
        r = self.rotation.T @ quaternion.to_rotation_matrix(np.asarray(q_ned, dtype=float)) @ _FLU_FRD
        return quaternion.canonical(quaternion.from_rotation_matrix(r))

    def describe(self) -> dict[str, Any]:
        """The convention in words and numbers, for export headers and dry runs.

        Returns
        -------
        dict of str to Any
            ``lab`` and ``ned`` (axis names), ``heading_offset_deg``, ``origin_ned_m`` (list, m),
            ``rotation_ned_from_lab`` (3×3 nested list, :attr:`rotation`) and ``yaw`` (the yaw formula).
        """
        return {"lab": "x, y, z (z up)", "ned": "north, east, down",
                "heading_offset_deg": self.heading_offset_deg, "origin_ned_m": list(self.origin_ned_m),
                "rotation_ned_from_lab": self.rotation.tolist(),
                "yaw": "yaw_ned = pi/2 + heading_offset - yaw_lab"}


@dataclasses.dataclass(frozen=True)
class Setpoints:
    """Setpoints at a fixed rate: lab samples and their NED conversion."""

    time_s: Array        # (K,) from 0
    position_lab_m: Array
    yaw_lab_rad: Array
    position_ned_m: Array
    velocity_ned_m_s: Array
    acceleration_ned_m_s2: Array
    yaw_ned_rad: Array
    rate_hz: float
    convention: NedConvention

    @property
    def count(self) -> int:
        """Number of setpoints K."""
        return int(self.time_s.size)

    @property
    def time_boot_ms(self) -> NDArray[np.int64]:
        """Setpoint times as MAVLink ``time_boot_ms`` (K,): :attr:`time_s` in ms, rounded to integers."""
        return np.round(self.time_s * 1000.0).astype(np.int64)


def setpoints(polynomial: PiecewisePolynomial, rate_hz: float = 50.0,
              convention: NedConvention | None = None) -> Setpoints:
    """Sample the flight at ``rate_hz`` from its start to its end (both included) and convert to NED.

    Parameters
    ----------
    polynomial : PiecewisePolynomial
        The lab flight: x, y, z (lab m, inertial z up) and yaw (rad) against time (s).
    rate_hz : float, optional
        Setpoint rate (Hz), in (0, 1000]. The samples are ``t = k / rate_hz`` from the polynomial's
        start, ``k = 0 … floor(duration · rate)``: the last falls on the end only when the duration is
        a whole number of periods.
    convention : NedConvention, optional
        Lab → local NED convention; the default has lab = ENU and the lab origin at the NED origin.

    Returns
    -------
    Setpoints
        Times from 0 (s), the lab positions and yaws, and the NED position, velocity, acceleration and
        yaw of each sample.

    Raises
    ------
    ValueError
        If ``rate_hz`` is not finite or outside (0, 1000].
    """
    if not (math.isfinite(rate_hz) and 0 < rate_hz <= 1000):
        raise ValueError(f"rate_hz must be in (0, 1000], got {rate_hz}")
    convention = convention or NedConvention()
    count = int(math.floor(polynomial.duration_s * rate_hz + 1e-9)) + 1
    t = np.arange(count) / rate_hz
    at = polynomial.start_s + t
    p, v, a = (polynomial.evaluate(at, d) for d in range(3))
    return Setpoints(t, p[:, :3], p[:, 3], convention.position(p[:, :3]), convention.vector(v[:, :3]),
                     convention.vector(a[:, :3]), convention.yaw(p[:, 3]), float(rate_hz), convention)


def with_transitions(sp: Setpoints) -> tuple[Setpoints, dict[str, Any]]:
    """The setpoints with a lead-in from rest and a lead-out to rest where they start or end moving.

    The same construction as :func:`sim_core.flight.piecewise.with_transitions`, in NED, from the
    first and last setpoints (jerk from the neighbouring accelerations); yaw is held. Times start at
    0 with the lead-in.

    Parameters
    ----------
    sp : Setpoints
        The exported setpoints. An end counts as moving when its speed or acceleration norm exceeds
        :data:`sim_core.flight.piecewise.AT_REST_M_S`.

    Returns
    -------
    Setpoints
        Lead-in, the setpoints unchanged, lead-out, at the same rate and convention (lab positions and
        yaws recomputed from NED).
    dict of str to Any
        ``lead_in_s``, ``lead_out_s`` (s, each a whole number of setpoint periods; 0 where that end is
        at rest) and ``lead_in_setpoints``, ``lead_out_setpoints`` (setpoints added at each end).
    """
    dt = 1.0 / sp.rate_hz
    n = sp.count
    j_first = (sp.acceleration_ned_m_s2[1] - sp.acceleration_ned_m_s2[0]) / dt if n > 1 else np.zeros(3)
    j_last = (sp.acceleration_ned_m_s2[-1] - sp.acceleration_ned_m_s2[-2]) / dt if n > 1 else np.zeros(3)
    parts_p, parts_v, parts_a, parts_yaw = [], [], [], []
    info: dict[str, Any] = {"lead_in_s": 0.0, "lead_out_s": 0.0, "lead_in_setpoints": 0, "lead_out_setpoints": 0}

    def state(k: int, jerk: Array) -> Array:
        out = np.zeros((4, 4))
        out[:3, 0], out[:3, 1], out[:3, 2], out[:3, 3] = (sp.position_ned_m[k], sp.velocity_ned_m_s[k],
                                                          sp.acceleration_ned_m_s2[k], jerk)
        out[3, 0] = sp.yaw_ned_rad[k]
        return out

    def moving(k: int) -> bool:
        return bool(np.linalg.norm(sp.velocity_ned_m_s[k]) > AT_REST_M_S or np.linalg.norm(sp.acceleration_ned_m_s2[k]) > AT_REST_M_S)

    def sample(start: Array, end: Array, duration: float, keep: slice) -> None:
        # a whole number of setpoint periods, so that the samples end exactly on the state it joins
        piece = PiecewisePolynomial(np.array([duration]), transition_piece(start, end, duration)[None])
        t = np.arange(int(math.floor(duration * sp.rate_hz + 1e-9)) + 1) * dt
        t = t[keep]
        values = [piece.evaluate(t, d) for d in range(3)]
        parts_p.append(values[0][:, :3]), parts_v.append(values[1][:, :3]), parts_a.append(values[2][:, :3])
        parts_yaw.append(values[0][:, 3])

    if moving(0):
        duration = math.ceil(transition_duration(float(np.linalg.norm(sp.velocity_ned_m_s[0]))) * sp.rate_hz) * dt
        end = state(0, j_first)
        rest = np.zeros((4, 4))
        rest[:, 0] = end[:, 0]
        rest[:3, 0] -= 0.5 * duration * end[:3, 1]
        sample(rest, end, duration, slice(None, -1))  # the last sample is the first setpoint
        info["lead_in_s"], info["lead_in_setpoints"] = duration, int(parts_p[-1].shape[0])
    parts_p.append(sp.position_ned_m), parts_v.append(sp.velocity_ned_m_s), parts_a.append(sp.acceleration_ned_m_s2)
    parts_yaw.append(sp.yaw_ned_rad)
    if moving(n - 1):
        duration = math.ceil(transition_duration(float(np.linalg.norm(sp.velocity_ned_m_s[-1]))) * sp.rate_hz) * dt
        begin = state(n - 1, j_last)
        rest = np.zeros((4, 4))
        rest[:, 0] = begin[:, 0]
        rest[:3, 0] += 0.5 * duration * begin[:3, 1]
        sample(begin, rest, duration, slice(1, None))  # the first sample is the last setpoint
        info["lead_out_s"], info["lead_out_setpoints"] = duration, int(parts_p[-1].shape[0])
    position = np.concatenate(parts_p)
    yaw = np.concatenate(parts_yaw)
    rotation = sp.convention.rotation
    lab = (position - np.asarray(sp.convention.origin_ned_m, dtype=float)) @ rotation  # R orthogonal: R^T (p - o)
    yaw_lab = np.pi - np.mod(np.pi - (0.5 * math.pi + math.radians(sp.convention.heading_offset_deg) - yaw), 2.0 * np.pi)
    out = Setpoints(np.arange(position.shape[0]) * dt, lab, yaw_lab, position, np.concatenate(parts_v),
                    np.concatenate(parts_a), yaw, sp.rate_hz, sp.convention)
    return out, info


def _messages(sp: Setpoints, target_system: int, target_component: int) -> list[mavlink2.MAVLink_message]:
    boot = sp.time_boot_ms
    return [mavlink2.MAVLink_set_position_target_local_ned_message(
        int(boot[k]), target_system, target_component, FRAME, TYPE_MASK,
        *(float(x) for x in sp.position_ned_m[k]), *(float(x) for x in sp.velocity_ned_m_s[k]),
        *(float(x) for x in sp.acceleration_ned_m_s2[k]), float(sp.yaw_ned_rad[k]), 0.0)
        for k in range(sp.count)]


def _warning_messages(warnings: Sequence[str], notes: Sequence[str] = ()) -> list[mavlink2.MAVLink_message]:
    out = []
    texts = [(mavlink2.MAV_SEVERITY_INFO, note) for note in notes]
    texts += [(mavlink2.MAV_SEVERITY_WARNING, f"WARNING: {w}") for w in warnings]
    for n, (severity, text) in enumerate(texts):
        data = ascii_text(text).encode("ascii")[:STATUSTEXT_CHARS * 255]
        for seq in range(0, max(1, math.ceil(len(data) / STATUSTEXT_CHARS))):
            out.append(mavlink2.MAVLink_statustext_message(
                severity, data[seq * STATUSTEXT_CHARS:(seq + 1) * STATUSTEXT_CHARS], id=n + 1, chunk_seq=seq))
    return out


def write_tlog(sp: Setpoints, path: str | Path, warnings: Sequence[str] = (), target_system: int = 1,
               target_component: int = 1, start_unix_s: float | None = None,
               notes: Sequence[str] = ()) -> dict[str, int]:
    """Write the setpoints as a telemetry log; returns ``{"file_bytes", "message_bytes", "messages"}``.

    ``start_unix_s`` is the log time of the first setpoint (default: now).

    Parameters
    ----------
    sp : Setpoints
        The setpoints, written as ``SET_POSITION_TARGET_LOCAL_NED`` messages (MAVLink 2) in order.
    path : str or Path
        File to write (overwritten).
    warnings : sequence of str, optional
        Warnings of a forced export, written first as ``STATUSTEXT`` messages (severity WARNING, split
        into 50-character chunks, ASCII; see :func:`ascii_text`) stamped at the start time.
    target_system, target_component : int, optional
        MAVLink system and component the setpoints address.
    start_unix_s : float, optional
        Log time of the first setpoint (s since the Unix epoch); now when None.
    notes : sequence of str, optional
        Written first, as ``STATUSTEXT`` messages of severity INFO (e.g. which vehicle of a
        formation the stream is for).

    Returns
    -------
    dict of str to int
        ``file_bytes`` (file size), ``message_bytes`` (MAVLink bytes, without the 8-byte time
        prefixes) and ``messages`` (warning chunks plus setpoints).
    """
    mav = mavlink2.MAVLink(None, srcSystem=SOURCE_SYSTEM, srcComponent=SOURCE_COMPONENT)
    start_us = int(round((time.time() if start_unix_s is None else start_unix_s) * 1e6))
    chunks, message_bytes = [], 0
    for msg in _warning_messages(warnings, notes):
        buf = bytes(msg.pack(mav))
        message_bytes += len(buf)
        chunks.append(struct.pack(">Q", start_us) + buf)
    for t, msg in zip(sp.time_s, _messages(sp, target_system, target_component)):
        buf = bytes(msg.pack(mav))
        message_bytes += len(buf)
        chunks.append(struct.pack(">Q", start_us + int(round(t * 1e6))) + buf)
    data = b"".join(chunks)
    Path(path).write_bytes(data)
    return {"file_bytes": len(data), "message_bytes": message_bytes, "messages": len(chunks)}


def write_csv(sp: Setpoints, path: str | Path, warnings: Sequence[str] = (), notes: Sequence[str] = ()) -> int:
    """Write the setpoints as CSV (columns :data:`CSV_COLUMNS`, warnings on ``#`` lines first); returns bytes.

    Parameters
    ----------
    sp : Setpoints
        The setpoints: NED and lab columns, one row per setpoint, values to 10 significant digits.
    path : str or Path
        File to write (overwritten).
    warnings : sequence of str, optional
        Warnings of a forced export, one ``# WARNING: …`` line each, before the ``# frame: {json}``
        line (convention and rate) and the column header.
    notes : sequence of str, optional
        One ``# …`` line each, first (e.g. ``vehicle: member 0 (os4) …``).

    Returns
    -------
    int
        Bytes written (UTF-8).
    """
    table = np.column_stack([sp.time_s, sp.time_boot_ms, sp.position_ned_m, sp.velocity_ned_m_s,
                             sp.acceleration_ned_m_s2, sp.yaw_ned_rad, sp.position_lab_m, sp.yaw_lab_rad])
    lines = [f"# {n}" for n in notes]
    lines += [f"# WARNING: {w}" for w in warnings]
    frame = {"frame": "local NED", "heading_offset_deg": sp.convention.heading_offset_deg,
             "origin_ned_m": list(sp.convention.origin_ned_m), "rate_hz": sp.rate_hz}
    lines += [f"# {FRAME_PREFIX}{json.dumps(frame)}", ",".join(CSV_COLUMNS)]
    lines += [",".join(f"{v:.10g}" for v in row) for row in table]
    text = "\n".join(lines) + "\n"
    Path(path).write_text(text)
    return len(text.encode())


def read_csv(path: str | Path) -> tuple[Setpoints, list[str]]:
    """The setpoints of a CSV written by :func:`write_csv`, and the warnings in its header.

    Parameters
    ----------
    path : str or Path
        The CSV file.

    Returns
    -------
    Setpoints
        The setpoints, with the convention and rate of its ``# frame:`` line (the ``time_boot_ms``
        column is not read; it follows from ``t_s``).
    list of str
        The warnings of its ``# WARNING:`` lines, in order.

    Raises
    ------
    ValueError
        If the file lacks the ``# frame:`` line or the column header, or holds no setpoints.
    """
    path = Path(path)
    warnings, frame, rows = [], None, []
    for n, line in enumerate(path.read_text().splitlines()):
        if line.startswith("# WARNING: "):
            warnings.append(line[len("# WARNING: "):])
        elif line.startswith("# " + FRAME_PREFIX):
            frame = json.loads(line[len("# " + FRAME_PREFIX):])
        elif line and not line.startswith("#"):
            rows.append(line.split(","))
    if frame is None or not rows or rows[0] != list(CSV_COLUMNS):
        raise ValueError(f"{path}: not a setpoint file (needs the '# {FRAME_PREFIX}' line and the header {','.join(CSV_COLUMNS)})")
    table = np.array(rows[1:], dtype=float).reshape(-1, len(CSV_COLUMNS))
    if table.shape[0] == 0:
        raise ValueError(f"{path}: no setpoints")
    convention = NedConvention(float(frame["heading_offset_deg"]), tuple(float(v) for v in frame["origin_ned_m"]))
    sp = Setpoints(table[:, 0], table[:, 12:15], table[:, 15], table[:, 2:5], table[:, 5:8], table[:, 8:11],
                   table[:, 11], float(frame["rate_hz"]), convention)
    return sp, warnings


def dry_run(sp: Setpoints, count: int = 5, warnings: Sequence[str] = (), target_system: int = 1,
            target_component: int = 1, transitions: bool = True) -> dict[str, Any]:
    """What ``fly mavlink`` would send, without a link: the sequence and the first ``count`` setpoints.

    Parameters
    ----------
    sp : Setpoints
        The exported setpoints.
    count : int, optional
        How many of the first messages to show.
    warnings : sequence of str, optional
        Warnings of a forced export, passed through to the result.
    target_system, target_component : int, optional
        MAVLink system and component the messages address.
    transitions : bool, optional
        Add the lead-in and lead-out of :func:`with_transitions`, as :func:`fly` does.

    Returns
    -------
    dict of str to Any
        ``sequence`` (the steps of :func:`fly` in words), ``transitions`` (lead-in / lead-out info),
        ``exported_setpoints``, ``messages`` (setpoints streamed), ``bytes`` (MAVLink 2 bytes of the
        streamed setpoints), ``first_messages`` (their text), ``warnings`` and ``frame``
        (:meth:`NedConvention.describe`).
    """
    mav = mavlink2.MAVLink(None, srcSystem=SOURCE_SYSTEM, srcComponent=SOURCE_COMPONENT)
    flown, info = with_transitions(sp) if transitions else (sp, {"lead_in_s": 0.0, "lead_out_s": 0.0})
    messages = _messages(flown, target_system, target_component)
    first = [str(m) for m in messages[:count]]
    size = sum(len(m.pack(mav)) for m in messages)
    return {
        "sequence": ["wait for HEARTBEAT", "stream the first setpoint for 1 s (PX4 needs setpoints before OFFBOARD)",
                     "arm (MAV_CMD_COMPONENT_ARM_DISARM)", "switch to the offboard mode (PX4 OFFBOARD / ArduPilot GUIDED)",
                     "climb and approach the first setpoint (at rest)",
                     f"stream {flown.count} setpoints at {sp.rate_hz:g} Hz (lead-in {info['lead_in_s']:.2f} s, "
                     f"the {sp.count} exported, lead-out {info['lead_out_s']:.2f} s)",
                     "land (MAV_CMD_NAV_LAND)"],
        "transitions": info,
        "exported_setpoints": sp.count,
        "messages": flown.count,
        "bytes": size,
        "first_messages": first,
        "warnings": list(warnings),
        "frame": sp.convention.describe(),
    }


def fly(connection: str, sp: Setpoints, mode: str = "OFFBOARD", approach_s: float = 5.0,
        transitions: bool = True, log: Callable[[str], None] = print) -> None:
    """Stream the setpoints to a vehicle: arm, offboard, approach, stream at the rate, land.

    Parameters
    ----------
    connection : str
        pymavlink connection string, e.g. ``udp:127.0.0.1:14540`` (PX4 SITL offboard port).
    sp : Setpoints
    mode : str
        Flight mode that follows the setpoints: ``OFFBOARD`` (PX4) or ``GUIDED`` (ArduPilot).
    approach_s : float
        Time to climb from where the vehicle is to the first setpoint (s).
    transitions : bool
        Stream a lead-in from rest and a lead-out to rest where the setpoints start or end moving.
    log : callable
        Progress messages.
    """
    from pymavlink import mavutil

    if transitions:
        sp, _ = with_transitions(sp)
    master = mavutil.mavlink_connection(connection, source_system=SOURCE_SYSTEM, source_component=SOURCE_COMPONENT)
    if master.wait_heartbeat(timeout=10) is None:
        raise RuntimeError(f"no HEARTBEAT on {connection} within 10 s")
    system, component = master.target_system, master.target_component
    log(f"connected to system {system} component {component}")
    messages = _messages(sp, system, component)
    boot0 = time.monotonic()

    def send(msg: mavlink2.MAVLink_message) -> None:
        msg.time_boot_ms = int((time.monotonic() - boot0) * 1000.0) & 0xFFFFFFFF
        master.mav.send(msg)

    here = master.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=5)
    start = np.array([here.x, here.y, here.z]) if here is not None else sp.position_ned_m[0] * np.array([1, 1, 0])
    hold = messages[0]
    try:
        for _ in range(int(sp.rate_hz)):  # PX4 refuses OFFBOARD unless setpoints are already streaming
            send(_at(hold, start))
            time.sleep(1.0 / sp.rate_hz)
        master.arducopter_arm()  # MAV_CMD_COMPONENT_ARM_DISARM, for PX4 as for ArduPilot
        deadline = time.monotonic() + ARM_TIMEOUT_S
        while not master.motors_armed():  # keep streaming: PX4 drops OFFBOARD readiness without setpoints
            if time.monotonic() > deadline:
                raise RuntimeError(f"the vehicle did not arm within {ARM_TIMEOUT_S:g} s")
            master.recv_match(type="HEARTBEAT", blocking=True, timeout=1.0 / sp.rate_hz)
            send(_at(hold, start))
        master.set_mode(mode)
        log(f"armed, mode {mode}")
        steps = max(1, int(approach_s * sp.rate_hz))
        for k in range(steps + 1):  # minimum-jerk climb and approach to the first setpoint
            s = k / steps
            blend = s**3 * (10.0 - 15.0 * s + 6.0 * s * s)
            send(_at(hold, start + blend * (sp.position_ned_m[0] - start)))
            time.sleep(1.0 / sp.rate_hz)
        t0 = time.monotonic()
        for t, msg in zip(sp.time_s, messages):
            delay = t0 + t - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            send(msg)
        log(f"streamed {sp.count} setpoints")
    finally:
        master.mav.command_long_send(system, component, mavlink2.MAV_CMD_NAV_LAND, 0, 0, 0, 0, 0, 0, 0, 0)
        log("land sent")


def _at(template: mavlink2.MAVLink_message, position_ned: Array) -> mavlink2.MAVLink_message:
    """A hold setpoint at ``position_ned`` with the template's yaw, zero velocity and acceleration."""
    return mavlink2.MAVLink_set_position_target_local_ned_message(
        0, template.target_system, template.target_component, FRAME, TYPE_MASK,
        float(position_ned[0]), float(position_ned[1]), float(position_ned[2]),
        0.0, 0.0, 0.0, 0.0, 0.0, 0.0, float(template.yaw), 0.0)
