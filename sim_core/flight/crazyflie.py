"""Crazyflie high-level commander: the polynomial table (CSV) and its upload, built with cflib.

The table is the one used across the Crazyflie ecosystem (``uav_trajectory``, Crazyswarm,
``cflib`` examples): header ``Duration,x^0,…,x^7,y^0,…,y^7,z^0,…,z^7,yaw^0,…,yaw^7``, one row per
piece, seconds, metres, radians, ascending powers of the piece's local time. A Crazyflie stores
each piece as cflib's :class:`~cflib.crazyflie.mem.Poly4D` packs it: 32 float32 coefficients and a
float32 duration, 132 bytes, so 31 pieces (4092 bytes) fill its 4 KB trajectory memory. Longer
trajectories are split into uploads flown one after the other, double-buffered: the memory is used
as two halves of :data:`HALF_MEMORY_PIECES` pieces, the first two uploads are written before
take-off, and each further one is written into the half the finished upload used while the other
half flies, so no write ever touches the flying piece or the piece the vehicle holds when a
trajectory ends (the firmware keeps evaluating the active trajectory's last piece from memory), and
the next upload starts as the previous ends without stopping.

Frame: the lab frame (x, y, z up) must be the Crazyflie's world frame, i.e. the frame its
positioning system (Lighthouse, Loco, motion capture) reports; yaw is about z, counter-clockwise.
"""
from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from cflib.crazyflie.mem import Poly4D

from sim_core.flight.envelope import EnvelopeCheck
from sim_core.flight.piecewise import AXES, COEFFICIENTS, PiecewisePolynomial, with_transitions

Poly = Poly4D.Poly
"""cflib's one-axis polynomial (``cflib.crazyflie.mem.Poly4D.Poly``; older cflib exports it as ``Poly``)."""
CSV_HEADER = "Duration," + ",".join(f"{axis}^{k}" for axis in AXES for k in range(COEFFICIENTS))
TRAJECTORY_MEMORY_BYTES = 4096
"""Size of the Crazyflie 2.x trajectory memory (the firmware's ``TRAJECTORY_MEMORY_SIZE``)."""
PIECE_BYTES = 4 * (len(AXES) * COEFFICIENTS + 1)
"""Bytes of one packed :class:`Poly4D` piece (132)."""
PIECES_PER_UPLOAD = TRAJECTORY_MEMORY_BYTES // PIECE_BYTES
"""Pieces one upload holds (31)."""
HALF_MEMORY_PIECES = TRAJECTORY_MEMORY_BYTES // 2 // PIECE_BYTES
"""Pieces of one half of the trajectory memory (15): the most an upload of a multi-upload flight holds."""
HALF_MEMORY_BYTES = HALF_MEMORY_PIECES * PIECE_BYTES
"""Byte offset of the second half (1980)."""
UPLOAD_WRITE_S = 1.0
"""Time allowed for writing one half (1980 bytes in 83 acknowledged 24-byte packets) over the radio (s):
an upload that flies shorter than this may end before the next is written, and the vehicle would
stop at that boundary."""


def write_trajectory_csv(polynomial: PiecewisePolynomial, path: str | Path, warnings: Sequence[str] = (),
                         notes: Sequence[str] = ()) -> int:
    """Write the polynomial table; return the file's size in bytes.

    Notes (e.g. which vehicle of a formation flies it) and warnings go on ``#`` lines right below
    the column header, where readers that skip one header row and ``#`` comments
    (``numpy.loadtxt``, ``uav_trajectory``) pass over them.

    Parameters
    ----------
    polynomial : PiecewisePolynomial
        The trajectory in the lab frame (= the Crazyflie's world frame): one row per piece, duration
        (s) and ascending coefficients of x, y, z (m) and yaw (rad) in the piece's local time, written
        to 17 significant digits (float64 round trip). Its ``start_s`` is not stored.
    path : str or Path
        File to write (overwritten).
    warnings : sequence of str, optional
        Warnings of a forced export, one ``# WARNING: …`` line each.
    notes : sequence of str, optional
        One ``# …`` line each, before the warnings (``vehicle: member 0 (os4) …``).

    Returns
    -------
    int
        Bytes written (UTF-8).
    """
    lines = [CSV_HEADER]
    lines += [f"# {n}" for n in notes]
    lines += [f"# WARNING: {w}" for w in warnings]
    lines += [",".join(f"{v:.17g}" for v in row) for row in polynomial.rows()]
    text = "\n".join(lines) + "\n"
    Path(path).write_text(text)
    return len(text.encode())


def read_trajectory_csv(path: str | Path) -> tuple[PiecewisePolynomial, list[str]]:
    """A polynomial table written by :func:`write_trajectory_csv` (or any Crazyflie trajectory CSV) and its warnings.

    Parameters
    ----------
    path : str or Path
        The CSV file: header :data:`CSV_HEADER` first (spaces ignored), then 33 numbers per row;
        ``#`` lines and blank lines are skipped.

    Returns
    -------
    PiecewisePolynomial
        The pieces, starting at ``start_s = 0`` (the table holds no start time).
    list of str
        The texts of its ``# WARNING:`` lines, in order.

    Raises
    ------
    ValueError
        If the header is missing or different, there are no pieces, a row does not have 33 numbers, or
        a duration is not positive.
    """
    path = Path(path)
    lines = path.read_text().splitlines()
    if not lines or lines[0].replace(" ", "") != CSV_HEADER:
        raise ValueError(f"{path}: first line must be the header {CSV_HEADER!r}")
    warnings = [line[len("# WARNING: "):] for line in lines if line.startswith("# WARNING: ")]
    rows = [line.split(",") for line in lines[1:] if line.strip() and not line.startswith("#")]
    if not rows:
        raise ValueError(f"{path}: no pieces")
    return PiecewisePolynomial.from_rows(np.array(rows, dtype=float)), warnings


@dataclasses.dataclass(frozen=True)
class Upload:
    """One write of the trajectory memory: cflib pieces, their bytes and the time they cover."""

    index: int
    start_s: float
    duration_s: float
    trajectory: list[Poly4D]
    data: bytes
    offset: int = 0
    """Byte offset in the trajectory memory (0, or :data:`HALF_MEMORY_BYTES` for every other upload)."""

    @property
    def pieces(self) -> int:
        """Pieces in this upload."""
        return len(self.trajectory)

    @property
    def trajectory_id(self) -> int:
        """High-level commander id it is defined as: 1 and 2 in turn (the firmware holds only a few definitions)."""
        return 1 + self.index % 2


def build_uploads(polynomial: PiecewisePolynomial, pieces_per_upload: int = PIECES_PER_UPLOAD) -> list[Upload]:
    """The trajectory as cflib :class:`Poly4D` pieces, split into uploads of at most ``pieces_per_upload``.

    A trajectory that fits one upload is one upload at offset 0. A longer one is split into uploads
    of at most ``min(pieces_per_upload, HALF_MEMORY_PIECES)`` pieces, at offsets 0 and
    :data:`HALF_MEMORY_BYTES` in turn (double buffering, see the module's description).

    Parameters
    ----------
    polynomial : PiecewisePolynomial
        The whole flight (lab = the Crazyflie's world frame, m, rad, s).
    pieces_per_upload : int, optional
        Most pieces per upload, 1 to :data:`PIECES_PER_UPLOAD`.

    Returns
    -------
    list of Upload
        The uploads in flight order, each with its pieces (packed to float32 by cflib), bytes, start
        time and duration (s, on the polynomial's clock) and memory offset.

    Raises
    ------
    ValueError
        ``pieces_per_upload`` outside 1 to :data:`PIECES_PER_UPLOAD`.
    """
    if not 1 <= pieces_per_upload <= PIECES_PER_UPLOAD:
        raise ValueError(f"pieces_per_upload must be 1 to {PIECES_PER_UPLOAD}, got {pieces_per_upload}")
    per = pieces_per_upload if polynomial.pieces <= pieces_per_upload else min(pieces_per_upload, HALF_MEMORY_PIECES)
    parts = polynomial.split(per)
    uploads = []
    for index, part in enumerate(parts):
        trajectory = [Poly4D(float(duration), *(Poly([float(v) for v in c[axis]]) for axis in range(len(AXES))))
                      for duration, c in zip(part.durations_s, part.coefficients)]
        data = b"".join(bytes(piece.pack()) for piece in trajectory)
        offset = 0 if len(parts) == 1 else (index % 2) * HALF_MEMORY_BYTES
        uploads.append(Upload(index, part.start_s, part.duration_s, trajectory, data, offset))
    return uploads


def upload_boundary_check(uploads: Sequence[Upload], polynomial: PiecewisePolynomial) -> EnvelopeCheck:
    """Envelope check: every upload during which the next one is written flies at least :data:`UPLOAD_WRITE_S`.

    Uploads 0 and 1 are written before take-off; upload k + 1 (k ≥ 1) is written while upload k
    flies. An upload shorter than the write would end before its successor is in memory: the vehicle
    would then hold (safely: the held piece is not written) and stop from the speed it had there.

    Parameters
    ----------
    uploads : sequence of Upload
        The flight's uploads in order (:func:`build_uploads`).
    polynomial : PiecewisePolynomial
        The whole flight (its duration when there is a single upload).

    Returns
    -------
    EnvelopeCheck
        ``upload_boundary``: the shortest such upload's flight time against :data:`UPLOAD_WRITE_S`.
    """
    during = [up for up in uploads[1:-1]]
    if not during:
        return EnvelopeCheck("upload_boundary", float(polynomial.duration_s), UPLOAD_WRITE_S, "s", True,
                             "no upload is written in flight (the value is the whole flight's time)")
    short = min(during, key=lambda up: up.duration_s)
    end = np.array([short.start_s + short.duration_s])
    speed = float(np.linalg.norm(polynomial.evaluate(end, 1)[0, :3]))
    ok = short.duration_s >= UPLOAD_WRITE_S
    reason = (f"upload {short.index} flies {short.duration_s:.3g} s while upload {short.index + 1} is written "
              f"(at least {UPLOAD_WRITE_S:g} s needed; else the vehicle stops from {speed:.3g} m/s at "
              f"t = {end[0]:.3f} s)")
    return EnvelopeCheck("upload_boundary", float(short.duration_s), UPLOAD_WRITE_S, "s", bool(ok), reason)


@dataclasses.dataclass(frozen=True)
class FlightPlan:
    """How ``quadsat fly crazyflie`` flies the uploads with the high-level commander."""

    takeoff_s: float = 3.0
    approach_s: float = 4.0
    land_s: float = 3.0
    settle_s: float = 1.0


def plan_commands(polynomial: PiecewisePolynomial, uploads: Sequence[Upload], plan: FlightPlan) -> list[str]:
    """The high-level commander calls of the flight, in order, as text (the order :func:`fly_uploads` follows).

    Parameters
    ----------
    polynomial : PiecewisePolynomial
        The flight as flown (transitions included); its first point sets the take-off height, the
        approach target and the yaw.
    uploads : sequence of Upload
        Its uploads (:func:`build_uploads`).
    plan : FlightPlan
        Take-off, approach and landing durations (s).

    Returns
    -------
    list of str
        Memory writes, ``define_trajectory``, ``takeoff``, ``go_to``, ``start_trajectory`` per upload
        (with the in-flight writes between them), ``land`` and ``stop``, one line each.
    """
    start = polynomial.evaluate(np.array([polynomial.start_s]))[0]
    x, y, z, yaw = (float(v) for v in start)
    commands: list[str] = []

    def write(up: Upload, when: str) -> None:
        commands.append(f"trajectory memory write: {up.pieces} pieces, {len(up.data)} bytes at offset {up.offset} ({when})")
        commands.append(f"define_trajectory(trajectory_id={up.trajectory_id}, offset={up.offset}, n_pieces={up.pieces})")

    for up in uploads[:2]:
        write(up, "before take-off")
    commands += [f"takeoff(absolute_height_m={z:.3f}, duration_s={plan.takeoff_s:g}, yaw={yaw:.4f})",
                 f"go_to(x={x:.3f}, y={y:.3f}, z={z:.3f}, yaw={yaw:.4f}, duration_s={plan.approach_s:g})"]
    for up in uploads:
        commands.append(f"start_trajectory(trajectory_id={up.trajectory_id}, time_scale=1.0, relative_position=False)"
                        f"  # flies {up.duration_s:.3f} s" + ("" if up.index == 0 else ", as upload "
                                                                f"{up.index - 1} ends"))
        if up.index >= 1 and up.index + 1 < len(uploads):
            write(uploads[up.index + 1], f"while upload {up.index} flies, into the half upload {up.index - 1} used")
    commands += [f"land(absolute_height_m=0.0, duration_s={plan.land_s:g})", "stop()"]
    return commands


def flight_of(polynomial: PiecewisePolynomial, transitions: bool = True) -> tuple[PiecewisePolynomial, dict[str, float]]:
    """What is flown: the trajectory with its transitions from and to rest (see :func:`with_transitions`), or alone.

    Parameters
    ----------
    polynomial : PiecewisePolynomial
        The exported trajectory.
    transitions : bool, optional
        Add a lead-in from rest and a lead-out to rest where the trajectory starts or ends moving.

    Returns
    -------
    PiecewisePolynomial
        The trajectory flown (``start_s`` earlier by the lead-in, if any).
    dict of str to float
        ``lead_in_s`` and ``lead_out_s`` (s, 0 without); with transitions also ``start_speed_m_s`` and
        ``end_speed_m_s``.
    """
    if transitions:
        return with_transitions(polynomial)
    return polynomial, {"lead_in_s": 0.0, "lead_out_s": 0.0}


def dry_run(polynomial: PiecewisePolynomial, pieces_per_upload: int = PIECES_PER_UPLOAD,
            plan: FlightPlan | None = None, transitions: bool = True) -> dict[str, Any]:
    """What ``fly crazyflie`` would send, without a radio: uploads (pieces, bytes, first bytes) and commands.

    Parameters
    ----------
    polynomial : PiecewisePolynomial
        The exported trajectory.
    pieces_per_upload : int, optional
        Most pieces per upload, 1 to :data:`PIECES_PER_UPLOAD`.
    plan : FlightPlan, optional
        Take-off, approach and landing durations; :class:`FlightPlan` defaults when None.
    transitions : bool, optional
        Add the lead-in and lead-out of :func:`flight_of`, as :func:`fly` does.

    Returns
    -------
    dict of str to Any
        ``transitions``, ``flight_pieces``, ``uploads`` (per upload: index, pieces, bytes, start and
        duration in s, float32 piece durations, first piece's bytes in hex, offset, whether it fits the
        memory), ``bytes``, ``trajectory_memory_bytes``, ``commands`` (:func:`plan_commands`),
        ``upload_boundary`` (:func:`upload_boundary_check` as a dict) and ``note``.

    Raises
    ------
    ValueError
        ``pieces_per_upload`` outside 1 to :data:`PIECES_PER_UPLOAD`.
    """
    plan = plan or FlightPlan()
    flight, info = flight_of(polynomial, transitions)
    uploads = build_uploads(flight, pieces_per_upload)
    return {
        "transitions": info,
        "flight_pieces": flight.pieces,
        "uploads": [{"index": up.index, "pieces": up.pieces, "bytes": len(up.data), "start_s": up.start_s,
                     "duration_s": up.duration_s,
                     "piece_durations_s": [float(np.float32(p.duration)) for p in up.trajectory],
                     "first_piece_hex": up.data[:PIECE_BYTES].hex(),
                     "offset": up.offset,
                     "fits_memory": up.offset + len(up.data) <= TRAJECTORY_MEMORY_BYTES} for up in uploads],
        "bytes": sum(len(up.data) for up in uploads),
        "trajectory_memory_bytes": TRAJECTORY_MEMORY_BYTES,
        "commands": plan_commands(flight, uploads, plan),
        "upload_boundary": upload_boundary_check(uploads, flight).to_dict(),
        "note": ("double-buffered: uploads alternate between the memory's halves (offsets 0 and "
                 f"{HALF_MEMORY_BYTES}); each is written while the one before it flies, never over the flying "
                 "or held piece, and starts as the previous one ends" if len(uploads) > 1 else "one upload"),
    }


def fly_uploads(commander: Any, write: Callable[[Upload], None], uploads: Sequence[Upload], start: Sequence[float],
                plan: FlightPlan, clock: Callable[[], float] | None = None,
                sleep: Callable[[float], None] | None = None, log: Callable[[str], None] = print) -> dict[str, float]:
    """Fly the uploads with a high-level commander in the order of :func:`plan_commands`.

    Parameters
    ----------
    commander : cflib.crazyflie.high_level_commander.HighLevelCommander
        (or anything with its ``takeoff``, ``go_to``, ``define_trajectory``, ``start_trajectory``, ``land``, ``stop``).
    write : callable
        Writes one upload's pieces at its offset of the trajectory memory (blocking).
    uploads : sequence of Upload
    start : (x, y, z, yaw)
        The first setpoint (lab m, rad).
    plan : FlightPlan
    clock, sleep : callable, optional
        Monotonic time and waiting (s); ``time.monotonic`` and ``time.sleep`` by default.
    log : callable

    Returns
    -------
    dict
        ``held_s``: total time the vehicle held at upload boundaries because a write was late.
        Any error or Ctrl-C after take-off lands the vehicle.
    """
    clock = clock or time.monotonic
    sleep = sleep or time.sleep  # looked up now, so a patched time.sleep (tests) is the one used
    x, y, z, yaw = (float(v) for v in start)

    def upload(up: Upload) -> None:
        write(up)
        commander.define_trajectory(up.trajectory_id, up.offset, up.pieces)
        log(f"uploaded {up.pieces} pieces ({len(up.data)} bytes) at offset {up.offset} as trajectory {up.trajectory_id}")

    for up in uploads[:2]:
        upload(up)
    held = 0.0
    try:
        commander.takeoff(z, plan.takeoff_s, yaw=yaw)
        sleep(plan.takeoff_s + plan.settle_s)
        commander.go_to(x, y, z, yaw, plan.approach_s)
        sleep(plan.approach_s + plan.settle_s)
        due = clock()
        for up in uploads:
            wait = due - clock()
            if wait > 0:
                sleep(wait)
            elif up.index > 0 and -wait > 0.05:
                held += -wait
                log(f"upload {up.index} starts {-wait:.2f} s late: the vehicle held at the boundary")
            commander.start_trajectory(up.trajectory_id, 1.0, relative_position=False)
            due = max(due, clock()) + up.duration_s
            log(f"flying trajectory {up.trajectory_id} for {up.duration_s:.2f} s")
            if up.index >= 1 and up.index + 1 < len(uploads):
                upload(uploads[up.index + 1])
        wait = due - clock()
        if wait > 0:
            sleep(wait)
    finally:
        commander.land(0.0, plan.land_s)
        sleep(plan.land_s + plan.settle_s)
        commander.stop()
    return {"held_s": held}


def fly(uri: str, polynomial: PiecewisePolynomial, pieces_per_upload: int = PIECES_PER_UPLOAD,
        plan: FlightPlan | None = None, transitions: bool = True, log: Callable[[str], None] = print,
        toc_cache_dir: str | Path | None = None) -> None:
    """Connect to a Crazyflie, upload, take off, fly the trajectory and land (high-level commander).

    The first two uploads are written before take-off, each further one while the one before it
    flies (:func:`fly_uploads`, double-buffered). Any error or Ctrl-C after take-off lands the
    vehicle. Needs a firmware with the push-based high-level commander (2022.01 and later: no
    ``commander.enHighLevel`` to set) and a position estimate (Lighthouse, Loco, Flow or motion
    capture); the Kalman estimator is reset first.

    Parameters
    ----------
    uri : str
        Radio address, e.g. ``radio://0/80/2M/E7E7E7E7E7``.
    polynomial : PiecewisePolynomial
        The trajectory, lab = the Crazyflie's world frame.
    pieces_per_upload : int
        Pieces per upload (at most 31; a flight of several uploads uses at most 15 each).
    plan : FlightPlan, optional
        Take-off, approach and landing durations.
    transitions : bool
        Fly a piece from rest before a trajectory that starts moving and one to rest after one that
        ends moving (:func:`~sim_core.flight.piecewise.with_transitions`).
    log : callable
        Progress messages.
    toc_cache_dir : str or Path, optional
        Folder where cflib caches the vehicle's log and parameter tables of contents (created by
        cflib; ``quadsat fly`` passes one under its data directory). None: no cache, nothing is
        written (the tables are read from the vehicle at every connection).
    """
    import cflib.crtp
    from cflib.crazyflie import Crazyflie
    from cflib.crazyflie.mem import MemoryElement
    from cflib.crazyflie.syncCrazyflie import SyncCrazyflie

    plan = plan or FlightPlan()
    flight, _ = flight_of(polynomial, transitions)
    uploads = build_uploads(flight, pieces_per_upload)
    start = [float(v) for v in flight.evaluate(np.array([flight.start_s]))[0]]
    cflib.crtp.init_drivers()
    with SyncCrazyflie(uri, cf=Crazyflie(rw_cache=None if toc_cache_dir is None else str(toc_cache_dir))) as scf:
        cf = scf.cf
        memories = cf.mem.get_mems(MemoryElement.TYPE_TRAJ)
        if not memories:
            raise RuntimeError("this Crazyflie reports no trajectory memory (firmware too old?)")
        memory = memories[0]
        for up in uploads:
            if up.offset + len(up.data) > memory.size:
                raise RuntimeError(f"upload {up.index} needs bytes {up.offset} to {up.offset + len(up.data)}, "
                                   f"the trajectory memory has {memory.size}")
        cf.param.set_value("kalman.resetEstimation", "1")
        time.sleep(0.1)
        cf.param.set_value("kalman.resetEstimation", "0")
        time.sleep(2.0)
        fly_uploads(cf.high_level_commander, memory_writer(memory), uploads, start, plan, log=log)


def memory_writer(memory: Any) -> Callable[[Upload], None]:
    """Write an upload into a cflib ``TrajectoryMemory`` at its offset (blocking; raises if the write fails).

    Parameters
    ----------
    memory : cflib TrajectoryMemory
        The Crazyflie's trajectory memory element.

    Returns
    -------
    callable
        ``write(upload)``.
    """

    def write(up: Upload) -> None:
        memory.trajectory = list(up.trajectory)
        if not memory.write_data_sync(start_addr=up.offset):
            raise RuntimeError(f"upload {up.index} failed")

    return write
