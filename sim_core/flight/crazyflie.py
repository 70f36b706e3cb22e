"""Crazyflie high-level commander: the polynomial table (CSV) and its upload, built with cflib.

The table is the one used across the Crazyflie ecosystem (``uav_trajectory``, Crazyswarm,
``cflib`` examples): header ``Duration,x^0,…,x^7,y^0,…,y^7,z^0,…,z^7,yaw^0,…,yaw^7``, one row per
piece, seconds, metres, radians, ascending powers of the piece's local time. A Crazyflie stores
each piece as cflib's :class:`~cflib.crazyflie.mem.Poly4D` packs it: 32 float32 coefficients and a
float32 duration, 132 bytes, so 31 pieces (4092 bytes) fill its 4 KB trajectory memory. Longer
trajectories are split into several uploads flown one after the other.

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


def write_trajectory_csv(polynomial: PiecewisePolynomial, path: str | Path, warnings: Sequence[str] = ()) -> int:
    """Write the polynomial table; return the file's size in bytes.

    Warnings go on ``#`` lines right below the column header, where readers that skip one header
    row and ``#`` comments (``numpy.loadtxt``, ``uav_trajectory``) pass over them.
    """
    lines = [CSV_HEADER]
    lines += [f"# WARNING: {w}" for w in warnings]
    lines += [",".join(f"{v:.17g}" for v in row) for row in polynomial.rows()]
    text = "\n".join(lines) + "\n"
    Path(path).write_text(text)
    return len(text.encode())


def read_trajectory_csv(path: str | Path) -> tuple[PiecewisePolynomial, list[str]]:
    """A polynomial table written by :func:`write_trajectory_csv` (or any Crazyflie trajectory CSV) and its warnings."""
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

    @property
    def pieces(self) -> int:
        return len(self.trajectory)

    @property
    def trajectory_id(self) -> int:
        """High-level commander id it is defined as: 1 and 2 in turn (the firmware holds only a few definitions)."""
        return 1 + self.index % 2


def build_uploads(polynomial: PiecewisePolynomial, pieces_per_upload: int = PIECES_PER_UPLOAD) -> list[Upload]:
    """The trajectory as cflib :class:`Poly4D` pieces, split into uploads of at most ``pieces_per_upload``."""
    if not 1 <= pieces_per_upload <= PIECES_PER_UPLOAD:
        raise ValueError(f"pieces_per_upload must be 1 to {PIECES_PER_UPLOAD}, got {pieces_per_upload}")
    uploads = []
    for index, part in enumerate(polynomial.split(pieces_per_upload)):
        trajectory = [Poly4D(float(duration), *(Poly([float(v) for v in c[axis]]) for axis in range(len(AXES))))
                      for duration, c in zip(part.durations_s, part.coefficients)]
        data = b"".join(bytes(piece.pack()) for piece in trajectory)
        uploads.append(Upload(index, part.start_s, part.duration_s, trajectory, data))
    return uploads


@dataclasses.dataclass(frozen=True)
class FlightPlan:
    """How ``quadsat fly crazyflie`` flies the uploads with the high-level commander."""

    takeoff_s: float = 3.0
    approach_s: float = 4.0
    land_s: float = 3.0
    settle_s: float = 1.0


def plan_commands(polynomial: PiecewisePolynomial, uploads: Sequence[Upload], plan: FlightPlan) -> list[str]:
    """The high-level commander calls of the flight, in order, as text."""
    start = polynomial.evaluate(np.array([polynomial.start_s]))[0]
    x, y, z, yaw = (float(v) for v in start)
    commands = []
    for up in uploads:
        commands.append(f"trajectory memory write: {up.pieces} pieces, {len(up.data)} bytes at offset 0"
                        + (" (before take-off)" if up.index == 0 else " (hovering at the end of the previous upload)"))
        if up.index == 0:
            commands += [f"takeoff(absolute_height_m={z:.3f}, duration_s={plan.takeoff_s:g}, yaw={yaw:.4f})",
                         f"go_to(x={x:.3f}, y={y:.3f}, z={z:.3f}, yaw={yaw:.4f}, duration_s={plan.approach_s:g})"]
        commands += [f"define_trajectory(trajectory_id={up.trajectory_id}, offset=0, n_pieces={up.pieces})",
                     f"start_trajectory(trajectory_id={up.trajectory_id}, time_scale=1.0, relative_position=False)"
                     f"  # flies {up.duration_s:.3f} s"]
    commands += [f"land(absolute_height_m=0.0, duration_s={plan.land_s:g})", "stop()"]
    return commands


def flight_of(polynomial: PiecewisePolynomial, transitions: bool = True) -> tuple[PiecewisePolynomial, dict[str, float]]:
    """What is flown: the trajectory with its transitions from and to rest (see :func:`with_transitions`), or alone."""
    if transitions:
        return with_transitions(polynomial)
    return polynomial, {"lead_in_s": 0.0, "lead_out_s": 0.0}


def dry_run(polynomial: PiecewisePolynomial, pieces_per_upload: int = PIECES_PER_UPLOAD,
            plan: FlightPlan | None = None, transitions: bool = True) -> dict[str, Any]:
    """What ``fly crazyflie`` would send, without a radio: uploads (pieces, bytes, first bytes) and commands."""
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
                     "fits_memory": len(up.data) <= TRAJECTORY_MEMORY_BYTES} for up in uploads],
        "bytes": sum(len(up.data) for up in uploads),
        "trajectory_memory_bytes": TRAJECTORY_MEMORY_BYTES,
        "commands": plan_commands(flight, uploads, plan),
        "note": ("the vehicle stops at the end of each upload while the next one is written"
                 if len(uploads) > 1 else "one upload"),
    }


def fly(uri: str, polynomial: PiecewisePolynomial, pieces_per_upload: int = PIECES_PER_UPLOAD,
        plan: FlightPlan | None = None, transitions: bool = True, log: Callable[[str], None] = print) -> None:
    """Connect to a Crazyflie, upload, take off, fly the trajectory and land (high-level commander).

    The first upload is written before take-off; each further one while hovering at the end of the
    previous. Any error or Ctrl-C after take-off lands the vehicle. Needs a firmware with the
    push-based high-level commander (2022.01 and later: no ``commander.enHighLevel`` to set) and a
    position estimate (Lighthouse, Loco, Flow or motion capture); the Kalman estimator is reset first.

    Parameters
    ----------
    uri : str
        Radio address, e.g. ``radio://0/80/2M/E7E7E7E7E7``.
    polynomial : PiecewisePolynomial
        The trajectory, lab = the Crazyflie's world frame.
    pieces_per_upload : int
        Pieces per upload (at most 31).
    plan : FlightPlan, optional
        Take-off, approach and landing durations.
    transitions : bool
        Fly a piece from rest before a trajectory that starts moving and one to rest after one that
        ends moving (:func:`~sim_core.flight.piecewise.with_transitions`).
    log : callable
        Progress messages.
    """
    import cflib.crtp
    from cflib.crazyflie import Crazyflie
    from cflib.crazyflie.mem import MemoryElement
    from cflib.crazyflie.syncCrazyflie import SyncCrazyflie

    plan = plan or FlightPlan()
    flight, _ = flight_of(polynomial, transitions)
    uploads = build_uploads(flight, pieces_per_upload)
    x, y, z, yaw = (float(v) for v in flight.evaluate(np.array([flight.start_s]))[0])
    cflib.crtp.init_drivers()
    with SyncCrazyflie(uri, cf=Crazyflie(rw_cache="./cache")) as scf:
        cf = scf.cf
        memories = cf.mem.get_mems(MemoryElement.TYPE_TRAJ)
        if not memories:
            raise RuntimeError("this Crazyflie reports no trajectory memory (firmware too old?)")
        memory = memories[0]
        for up in uploads:
            if len(up.data) > memory.size:
                raise RuntimeError(f"upload {up.index} needs {len(up.data)} bytes, the trajectory memory has {memory.size}")
        cf.param.set_value("kalman.resetEstimation", "1")
        time.sleep(0.1)
        cf.param.set_value("kalman.resetEstimation", "0")
        time.sleep(2.0)
        commander = cf.high_level_commander

        def upload(up: Upload) -> None:
            memory.trajectory = up.trajectory
            if not memory.write_data_sync():
                raise RuntimeError(f"upload {up.index} failed")
            commander.define_trajectory(up.trajectory_id, 0, up.pieces)
            log(f"uploaded {up.pieces} pieces ({len(up.data)} bytes) as trajectory {up.trajectory_id}")

        upload(uploads[0])
        try:
            commander.takeoff(z, plan.takeoff_s, yaw=yaw)
            time.sleep(plan.takeoff_s + plan.settle_s)
            commander.go_to(x, y, z, yaw, plan.approach_s)
            time.sleep(plan.approach_s + plan.settle_s)
            for up in uploads:
                if up.index > 0:
                    upload(up)
                commander.start_trajectory(up.trajectory_id, 1.0, relative_position=False)
                log(f"flying trajectory {up.trajectory_id} for {up.duration_s:.2f} s")
                time.sleep(up.duration_s)
        finally:
            commander.land(0.0, plan.land_s)
            time.sleep(plan.land_s + plan.settle_s)
            commander.stop()
