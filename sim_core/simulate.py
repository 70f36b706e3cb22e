"""Scenario -> result, batched. A single run is a batch of one; there is no other code path."""
from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Sequence
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import ValidationError

from sim_core.controllers.base import Controller
from sim_core.dynamics import FULL_STATE_SIZE
from sim_core.errors import ParameterError, ParameterErrors, from_validation_error
from sim_core.integrate import ACCUMULATOR_SIZE, DIVERGED_NOT_FINITE, BatchArrays, ChunkArrays, run_batch
from sim_core.integrate_vectorised import run_batch_vectorised
from sim_core.metrics import compute_metrics
from sim_core.mixer import rotor_speeds_to_inputs
from sim_core.satellite.in_the_loop import EMULATION_MEMORY_SIZE, EMULATION_SIZE
from sim_core.scenario import Scenario, plant_vectors
from sim_core.trajectories.base import REF_POSITION, REF_YAW, REFERENCE_SIZE

RECORD_SIZE = FULL_STATE_SIZE + 4  # a recorded row: [p, v, q, ω, Ω, U]
SATELLITE_THRUST_SIZE = 3
REFERENCE_CHUNK_BYTES = 16 * 2**20  # most reference samples held at once (bytes); longer runs sample per chunk

SERIES_COLUMNS = (
    "t", "x", "y", "z", "vx", "vy", "vz", "q0", "q1", "q2", "q3", "wx", "wy", "wz",
    "u1", "u2", "u3", "u4", "omega1", "omega2", "omega3", "omega4", "x_ref", "y_ref", "z_ref", "yaw_ref",
)
# The compiled loops simulate_batch can run (same results bit for bit): the vectorised one by default,
# the reference loop it is tested against (sim_core.integrate.run_batch) on request.
KERNELS = {"vectorised": run_batch_vectorised, "reference": run_batch}
# U the plant's rotors deliver (from their speeds), next to the commanded u1..u4 (extended series).
DELIVERED_COLUMNS = ("u1_delivered", "u2_delivered", "u3_delivered", "u4_delivered")


@dataclasses.dataclass
class BatchResult:
    """Results of a batch of runs on one time grid.

    Attributes
    ----------
    scenarios : list of Scenario
    controllers : list of Controller
    time_s : ndarray, shape (R,)
        Times of the recorded rows.
    records : ndarray, shape (N, R, 21)
        ``[p, v, q, ω, Ω, U]`` per row; NaN after a member diverged.
    satellite_thrust : ndarray, shape (N, R, 3)
        Satellite-in-the-loop members: the satellite's commanded thrust in LVLH after saturation (N),
        zero-order hold like ``U``; zeros for other members.
    reference : ndarray, shape (N or 1, R, 15)
        Reference at the recorded rows.
    accumulators : ndarray, shape (N, ACCUMULATOR_SIZE)
        Integrals and extremes over every physics step (see :mod:`sim_core.integrate`).
    status : ndarray, shape (N, 2)
        Divergence code and time (s, NaN when none).
    record_every : int
        Physics steps between recorded rows.
    wall_time_s : float
        Time the compiled loop took.
    emulation_memory : ndarray, shape (N, EMULATION_MEMORY_SIZE)
        Satellite-in-the-loop members: the law's memory at the end (where the satellite started,
        the identified thrust scale, whether and when it left the flight volume).
    """

    scenarios: list[Scenario]
    controllers: list[Controller]
    time_s: np.ndarray
    records: np.ndarray
    reference: np.ndarray
    accumulators: np.ndarray
    status: np.ndarray
    record_every: int
    wall_time_s: float
    satellite_thrust: np.ndarray | None = None
    emulation_memory: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.scenarios)

    def __getitem__(self, index: int) -> RunResult:
        if not -len(self) <= index < len(self):
            raise IndexError(index)
        return RunResult(self, index % len(self))

    def __iter__(self):
        return (self[i] for i in range(len(self)))

    @property
    def states(self) -> np.ndarray:
        """(N, R, 17) states ``[p, v, q, ω, Ω]``."""
        return self.records[..., :FULL_STATE_SIZE]

    @property
    def inputs(self) -> np.ndarray:
        """(N, R, 4) commanded ``U`` (after the controller's clipping)."""
        return self.records[..., FULL_STATE_SIZE:]

    def reference_of(self, index: int) -> np.ndarray:
        """(R, 15) reference of member ``index``.

        Parameters
        ----------
        index : int
            Member.

        Returns
        -------
        ndarray, shape (R, 15)
            The member's reference samples.
        """
        return self.reference[0 if self.reference.shape[0] == 1 else index]

    @cached_property
    def metrics(self) -> list[dict[str, Any]]:
        """Metrics of every member (see :mod:`sim_core.metrics`)."""
        return compute_metrics(self)


@dataclasses.dataclass
class RunResult:
    """One member of a :class:`BatchResult` (a view, no copy)."""

    batch: BatchResult
    index: int

    @property
    def scenario(self) -> Scenario:
        """The scenario flown."""
        return self.batch.scenarios[self.index]

    @property
    def controller(self) -> Controller:
        """The controller that flew it."""
        return self.batch.controllers[self.index]

    @property
    def metrics(self) -> dict[str, Any]:
        """The run's metrics (:func:`sim_core.metrics.compute_metrics`)."""
        return self.batch.metrics[self.index]

    @property
    def valid_rows(self) -> int:
        """Recorded rows up to the divergence, if any (including its row unless the state was non-finite)."""
        code, t_div = self.batch.status[self.index]
        if np.isnan(t_div):
            return len(self.batch.time_s)
        # A non-finite state is not shown; a fly-away or over-spin row is the last valid one.
        side = "left" if code == DIVERGED_NOT_FINITE else "right"
        return int(np.searchsorted(self.batch.time_s, t_div, side=side))

    @property
    def time_s(self) -> np.ndarray:
        """(R,) times of the recorded rows (s), up to a divergence."""
        return self.batch.time_s[: self.valid_rows]

    @property
    def states(self) -> np.ndarray:
        """(R, 17) states ``[p, v, q, ω, Ω]``."""
        return self.batch.states[self.index, : self.valid_rows]

    @property
    def inputs(self) -> np.ndarray:
        """(R, 4) commanded ``U``."""
        return self.batch.inputs[self.index, : self.valid_rows]

    @property
    def reference(self) -> np.ndarray:
        """(R, 15) reference samples."""
        return self.batch.reference_of(self.index)[: self.valid_rows]

    def series(self) -> np.ndarray:
        """Table (rows, len(SERIES_COLUMNS)) in the column order of :data:`SERIES_COLUMNS`."""
        return self._table(0)

    def _table(self, extra_columns: int) -> np.ndarray:
        """:meth:`series` in the first columns of a (rows, len(SERIES_COLUMNS) + ``extra_columns``) table
        written once (the stored table of every API run: no intermediate copies)."""
        s = self.states
        ref = self.reference
        table = np.empty((s.shape[0], len(SERIES_COLUMNS) + extra_columns))
        parts = (self.time_s[:, None], s[:, :13], self.inputs, s[:, 13:17], ref[:, REF_POSITION],
                 ref[:, REF_YAW][:, None])
        j = 0
        for part in parts:
            table[:, j:j + part.shape[1]] = part
            j += part.shape[1]
        return table

    @property
    def satellite_thrust(self) -> np.ndarray:
        """(rows, 3) commanded satellite thrust in LVLH (N) of a satellite-in-the-loop run (zeros otherwise)."""
        thrust = self.batch.satellite_thrust
        if thrust is None:
            return np.zeros((self.valid_rows, 3))
        return thrust[self.index, : self.valid_rows]

    @property
    def delivered_inputs(self) -> np.ndarray:
        """(rows, 4) ``U`` the plant's rotors deliver at their recorded speeds (N, N·m)."""
        return rotor_speeds_to_inputs(self.states[:, FULL_STATE_SIZE - 4:FULL_STATE_SIZE], self.scenario.plant_vehicle)

    def extended_series(self) -> tuple[tuple[str, ...], np.ndarray]:
        """Column names and table: :meth:`series`, the delivered ``U`` (:data:`DELIVERED_COLUMNS`), and
        the reference's own columns (a satellite reference adds the flown track mapped back to LVLH
        and the satellite's thrust)."""
        extra = getattr(self.scenario.reference, "extra_series", None)
        names, values = extra(self) if extra is not None else ((), np.empty((self.valid_rows, 0)))
        table = self._table(len(DELIVERED_COLUMNS) + len(names))
        j = len(SERIES_COLUMNS)
        table[:, j:j + len(DELIVERED_COLUMNS)] = self.delivered_inputs
        table[:, j + len(DELIVERED_COLUMNS):] = values
        return SERIES_COLUMNS + DELIVERED_COLUMNS + tuple(names), table

    def series_dict(self) -> dict[str, list[float]]:
        """Series as ``{column: values}`` (the columns of :meth:`extended_series`)."""
        columns, table = self.extended_series()
        return {name: table[:, j].tolist() for j, name in enumerate(columns)}

    def write_csv(self, path: str | Path) -> None:
        """Write :meth:`extended_series` as CSV with a header row of its column names.

        Parameters
        ----------
        path : str or Path
            The file written.
        """
        columns, table = self.extended_series()
        np.savetxt(path, table, delimiter=",", header=",".join(columns), comments="", fmt="%.10g")

    def to_dict(self, include_series: bool = False) -> dict[str, Any]:
        """JSON-ready result: scenario, controller design facts, metrics (and optionally the series).

        Parameters
        ----------
        include_series : bool
            Add the series (:meth:`series_dict`).

        Returns
        -------
        dict
        """
        out: dict[str, Any] = {
            "metrics": self.metrics,
            "controller": self.controller.describe(),
            "scenario": self.scenario.model_dump(mode="json", exclude_none=True),
        }
        if include_series:
            out["series"] = self.series_dict()
        return out


def _check_same_grid(scenarios: Sequence[Scenario]) -> None:
    first = scenarios[0]
    fields = (first.duration_s, first.physics_rate_hz, first.control_rate_hz)
    grid = (first.steps, first.substeps, first.physics_rate_hz)
    for i, s in enumerate(scenarios[1:], start=1):
        if (s.duration_s, s.physics_rate_hz, s.control_rate_hz) != fields and (s.steps, s.substeps, s.physics_rate_hz) != grid:
            raise ParameterError(
                f"scenarios[{i}]", "a batch needs one time grid: duration_s, physics_rate_hz and control_rate_hz "
                                   "must equal those of scenarios[0]")


def build_controller(scenario: Scenario) -> Controller:
    """Build the scenario's controller from its nominal vehicle.

    Parameters
    ----------
    scenario : Scenario
        Its controller settings, nominal vehicle and design context.

    Returns
    -------
    Controller

    Raises
    ------
    ParameterError
        Every error, at its place in the scenario: a controller setting under ``controller``,
        anything else (``vehicle``, ``reference``, ...) where it is.
    """
    try:
        return scenario.controller.build(scenario.nominal_vehicle, scenario.design_context)
    except ValidationError as exc:
        raise from_validation_error(exc, ("controller",)) from None
    except ParameterError as exc:
        items = exc.items if isinstance(exc, ParameterErrors) else [exc]
        located = [e if e.location[:1] and e.location[0] in Scenario.model_fields else e.within("controller")
                   for e in items]
        raise (located[0] if len(located) == 1 else ParameterErrors(located)) from None
    except ValueError as exc:
        raise ParameterError("controller", str(exc)) from None


def build_controllers(scenarios: Sequence[Scenario]) -> list[Controller]:
    """Each scenario's controller, designed once per distinct nominal vehicle, settings and design context.

    A batch given as a list of scenarios (a sweep of plants, seeds or initial states) shares one
    design instead of solving it per member: the members' vehicle specifications, controller
    settings and :attr:`~sim_core.scenario.Scenario.design_context` say whether two designs would
    be the same (the plant never enters a design).

    Parameters
    ----------
    scenarios : sequence of Scenario

    Returns
    -------
    list of Controller
        One per scenario; members with equal design inputs share one object.

    Raises
    ------
    ParameterError
        As :func:`build_controller`, for the first member whose controller cannot be built.
    """
    designs: dict[tuple[str, str, Any], Controller] = {}
    keys: dict[tuple[int, int, int], tuple[str, str, Any]] = {}  # by the members' sub-model objects
    out = []
    for s in scenarios:
        ids = (id(s.vehicle), id(s.controller), id(s.reference))
        key = keys.get(ids)
        if key is None:
            try:
                context = s.design_context
            except ParameterError:
                context = None  # build_controller reports it where it belongs
            key = keys[ids] = (s.vehicle.model_dump_json(), s.controller.model_dump_json(), context)
        controller = designs.get(key) if key[2] is not None else None
        if controller is None:
            controller = designs[key] = build_controller(s)
        out.append(controller)
    return out


class SimulationStopped(RuntimeError):
    """``simulate_batch(..., should_stop=)`` said stop between two chunks; nothing is returned."""


@dataclasses.dataclass
class PackedBatch:
    """What the compiled loop reads and carries from chunk to chunk, one row per member.

    Built by :func:`pack_batch`; :func:`simulate_batch` advances it chunk by chunk. The reference
    is not stored here at every physics step: :meth:`sample_reference` samples it per chunk.
    """

    state: np.ndarray  # (N, 17) state [p, v, q, ω, Ω]
    plant: np.ndarray  # (N, V) plant vehicle vectors
    nominal: np.ndarray  # (N, V) nominal vehicle vectors (the controllers' design model)
    disturbances: np.ndarray  # (N, D)
    seeds: np.ndarray  # (N,) int64
    kinds: np.ndarray  # (N,) int64 controller kinds
    parameters: np.ndarray  # (C, P) the distinct controller parameter vectors
    parameter_index: np.ndarray  # (N,) int64: member i's row of ``parameters``
    memory: np.ndarray  # (N, M) controller internal states
    gust: np.ndarray  # (N, 3) gust filter states
    emulation: np.ndarray  # (N, EMULATION_SIZE) satellite-in-the-loop parameters
    emulation_memory: np.ndarray  # (N, EMULATION_MEMORY_SIZE)
    limits: np.ndarray  # (2,) fly-away distance (m), over-spin body rate (rad/s)
    references: list[Any]  # one reference model shared by every member, or one per member

    def sample_reference(self, t: np.ndarray) -> np.ndarray:
        """(1 or N, len(t), 15) contiguous reference samples at times ``t`` (s).

        Parameters
        ----------
        t : ndarray, shape (S,)
            Times (s).

        Returns
        -------
        ndarray, shape (1 or N, S, 15)

        Raises
        ------
        ParameterError
            A reference that is not finite at one of these times.
        """
        if len(self.references) == 1:
            ref = self.references[0].sample(t)[None]
        else:
            ref = np.stack([r.sample(t) for r in self.references])
        if ref.shape[-1] != REFERENCE_SIZE or not np.all(np.isfinite(ref)):
            raise ParameterError("reference", "reference trajectory is not finite")
        return np.ascontiguousarray(ref)


def _distinct_parameters(controllers: Sequence[Controller]) -> tuple[np.ndarray, np.ndarray]:
    """The distinct parameter vectors of ``controllers`` (C, P), zero-padded, and each member's row (N,).

    A Monte Carlo batch shares one design, so it packs one row however many members it has (a
    fuzzy controller's row holds its 76 KB lookup surface: one per member would be 760 MB at
    N = 10,000, read from memory at every control step).
    """
    rows: dict[bytes, int] = {}
    by_object: dict[int, int] = {}
    vectors = []
    index = np.empty(len(controllers), dtype=np.int64)
    for i, c in enumerate(controllers):
        row = by_object.get(id(c))
        if row is None:
            vector = np.asarray(c.parameters, dtype=float)
            row = rows.setdefault(vector.tobytes(), len(rows))
            if row == len(vectors):
                vectors.append(vector)
            by_object[id(c)] = row
        index[i] = row
    params = np.zeros((len(vectors), max(1, max(v.size for v in vectors))))
    for row, vector in enumerate(vectors):
        params[row, : vector.size] = vector
    return params, index


def _nominal_vectors(controllers: Sequence[Controller]) -> np.ndarray:
    """(N, V) design-model vehicle vectors; members sharing a controller object share its one packing."""
    packed: dict[int, np.ndarray] = {}
    for c in controllers:
        if id(c) not in packed:
            packed[id(c)] = c.nominal.to_vector()
    return np.stack([packed[id(c)] for c in controllers])


def _rows_by_identity(items: Sequence[Any], to_row: Callable[[Any], Any], key: Callable[[Any], Any] = id) -> np.ndarray:
    """``np.array([to_row(item) for item in items], dtype=float)``, converting once per distinct
    ``key(item)`` (by default the object itself: the members a batch expands from one scenario
    share its unchanged parts)."""
    rows: dict[Any, Any] = {}
    out = []
    for item in items:
        k = key(item)
        row = rows.get(k)
        if row is None:
            row = rows[k] = to_row(item)
        out.append(row)
    return np.array(out, dtype=float)


def _padded(values: np.ndarray, size: int) -> np.ndarray:
    row = np.zeros(size)  # np.pad costs ~10 us a call, more than a single run's whole packing of this
    row[: len(values)] = values
    return row


def _emulation_row(scenario: Scenario) -> np.ndarray:
    vector = getattr(scenario.reference, "emulation_vector", None)
    return np.zeros(EMULATION_SIZE) if vector is None else vector(scenario.nominal_vehicle)


def pack_batch(scenarios: Sequence[Scenario], controllers: Sequence[Controller]) -> PackedBatch:
    """Pack members and their controllers into the arrays of the compiled loop.

    Parameters
    ----------
    scenarios : sequence of Scenario
    controllers : sequence of Controller
        One per scenario.

    Returns
    -------
    PackedBatch

    Raises
    ------
    ParameterError
        An impossible plant, or members with different divergence limits.
    """
    n = len(scenarios)
    reference_objects = [s.reference for s in scenarios]
    distinct_references: dict[int, str] = {}
    for r in reference_objects:
        if id(r) not in distinct_references:
            distinct_references[id(r)] = r.model_dump_json()
    shared = len(set(distinct_references.values())) == 1
    params, parameter_index = _distinct_parameters(controllers)
    m_size = max(c.memory_size for c in controllers)
    memory = _rows_by_identity(controllers, lambda c: _padded(c.initial_memory(), m_size))
    # The satellite's law needs the quadrotor's model (its disturbance observer).
    emulation = _rows_by_identity(scenarios, _emulation_row, key=lambda s: (id(s.reference), id(s.nominal_vehicle)))
    limits = _rows_by_identity([s.divergence for s in scenarios], lambda d: (d.max_distance_m, d.max_body_rate_rad_s))
    if np.ptp(limits, axis=0).any():
        # The loop takes one set of limits; members with different limits run in their own batches.
        raise ParameterError("divergence", "members of one batch must share divergence limits")
    return PackedBatch(
        # The start depends on the initial state and the nominal hover speed.
        state=_rows_by_identity(scenarios, Scenario.initial_vector, key=lambda s: (id(s.initial_state), id(s.nominal_vehicle))),
        plant=plant_vectors(scenarios),
        nominal=_nominal_vectors(controllers),
        disturbances=_rows_by_identity([s.disturbances for s in scenarios], lambda d: d.to_vector()),
        seeds=np.array([s.seed for s in scenarios], dtype=np.int64),
        kinds=np.array([c.kind for c in controllers], dtype=np.int64),
        parameters=params,
        parameter_index=parameter_index,
        memory=memory,
        gust=np.zeros((n, 3)),
        emulation=emulation,
        emulation_memory=np.zeros((n, EMULATION_MEMORY_SIZE)),
        limits=limits[0].copy(),
        references=[scenarios[0].reference] if shared else [s.reference for s in scenarios],
    )


def chunk_control_steps(scenario: Scenario, record_every: int, references: int, chunk_s: float | None) -> int:
    """Control steps per call of the compiled loop.

    Whole control periods and a whole number of recorded rows per chunk; about ``chunk_s`` of
    simulated time when given; and never more than :data:`REFERENCE_CHUNK_BYTES` of reference
    samples for ``references`` distinct references (however long the run), so memory does not
    grow with the duration.

    Parameters
    ----------
    scenario : Scenario
        Gives the time grid.
    record_every : int
        Recorded physics steps.
    references : int
        Distinct references of the batch.
    chunk_s : float or None
        Simulated time per chunk asked for (s).

    Returns
    -------
    int
        Control steps per chunk.
    """
    total = scenario.control_steps
    align = record_every // math.gcd(record_every, scenario.substeps)
    chunk = total
    if chunk_s is not None:
        chunk = max(1, math.ceil(chunk_s * scenario.control_rate_hz / align)) * align
    per_step = references * scenario.substeps * REFERENCE_SIZE * 8
    if per_step * (total + 1) > REFERENCE_CHUNK_BYTES:
        chunk = min(chunk, max(1, REFERENCE_CHUNK_BYTES // (per_step * align)) * align)
    return max(1, min(chunk, total))


def estimate_memory_bytes(scenario: Scenario, members: int = 1, record_every: int = 1,
                          references: int = 1) -> int:
    """Peak memory a batch of ``members`` scenarios shaped like ``scenario`` needs (bytes, estimate).

    Counts what grows with the run: the recorded rows (states, commands, satellite thrust and the
    reference at the recorded rows), the chunk copy of them, the reference samples of one chunk,
    and the metrics' work on the recorded rows (about twice the records). Interpreter, compiled
    code and libraries come on top (see ``bench``/``tests/test_memory.py`` for measurements).

    Parameters
    ----------
    scenario : Scenario
        Gives the time grid.
    members : int
        Members computed together (a chunk of a batch, 1 for a single run).
    record_every : int
        Physics steps per recorded row.
    references : int
        Distinct references among the members (1 when they share one).

    Returns
    -------
    int
        Bytes.
    """
    rows = scenario.steps // record_every + 1
    chunk = chunk_control_steps(scenario, record_every, references, None)
    chunk_steps = chunk * scenario.substeps + 1
    chunk_rows = min(rows, chunk * scenario.substeps // record_every + 1)
    recorded = members * rows * (RECORD_SIZE + SATELLITE_THRUST_SIZE) + references * rows * REFERENCE_SIZE
    chunk_copies = members * chunk_rows * (RECORD_SIZE + SATELLITE_THRUST_SIZE)
    reference_chunk = 2 * references * chunk_steps * REFERENCE_SIZE  # samples, then the stacked copy
    analysis = 2 * members * rows * (RECORD_SIZE + REFERENCE_SIZE)
    return 8 * (recorded + chunk_copies + reference_chunk + analysis)


def simulate_batch(scenarios: Sequence[Scenario], record_every: int = 1,
                   controllers: Sequence[Controller] | None = None, chunk_s: float | None = None,
                   on_chunk: Callable[[np.ndarray, np.ndarray], None] | None = None,
                   should_stop: Callable[[], bool] | None = None, kernel: str = "vectorised") -> BatchResult:
    """Run many scenarios on one time grid as one compiled, parallel batch.

    Parameters
    ----------
    scenarios : sequence of Scenario
        Members may differ in everything but ``duration_s``, ``physics_rate_hz`` and
        ``control_rate_hz``.
    record_every : int
        Keep every ``record_every``-th physics step in ``records`` (metrics that accumulate in the
        loop use every step regardless).
    controllers : sequence of Controller, optional
        Already-built controllers (e.g. one design shared by a Monte Carlo batch); by default each
        scenario's controller is built from its nominal vehicle, once per distinct design
        (:func:`build_controllers`).
    chunk_s : float, optional
        Compute in chunks of about this much simulated time (s); the result is identical. With
        ``on_chunk`` this streams a run while it computes. Long runs are chunked regardless (see
        :func:`chunk_control_steps`), so the reference is never held at every physics step.
    on_chunk : callable, optional
        ``on_chunk(time_s (r,), records (N, r, 21))`` after each chunk with its rows (the first
        row repeats the previous chunk's last one, with the command from then on).
    should_stop : callable, optional
        Asked after each chunk; when it answers True the run stops with :class:`SimulationStopped`.
    kernel : {"vectorised", "reference"}
        The compiled loop (:data:`KERNELS`): the vectorised one, or the reference loop it equals.

    Returns
    -------
    BatchResult

    Raises
    ------
    ParameterError
        Empty batch, mixed time grids, impossible plant, or a controller that cannot be built.
    SimulationStopped
        ``should_stop`` asked to stop.
    """
    scenarios = list(scenarios)
    if not scenarios:
        raise ParameterError("scenarios", "a batch needs at least one scenario")
    if kernel not in KERNELS:
        raise ParameterError("kernel", f"must be one of {', '.join(KERNELS)}")
    loop = KERNELS[kernel]
    if int(record_every) < 1:
        raise ParameterError("record_every", "must be a positive integer")
    record_every = int(record_every)
    _check_same_grid(scenarios)
    first = scenarios[0]
    n = len(scenarios)
    if controllers is None:
        controllers = build_controllers(scenarios)
    controllers = list(controllers)
    packed = pack_batch(scenarios, controllers)

    dt = first.physics_dt_s
    rows = first.steps // record_every + 1
    row_times = (np.arange(rows) * record_every) * dt  # = time_grid()[::record_every], bit for bit
    rec = np.empty((n, rows, RECORD_SIZE))
    sat_rec = np.zeros((n, rows, SATELLITE_THRUST_SIZE))
    acc = np.zeros((n, ACCUMULATOR_SIZE))
    status = np.zeros((n, 2))
    arrays = BatchArrays(packed.state, packed.plant, packed.nominal, packed.disturbances, packed.seeds, packed.kinds,
                         packed.parameters, packed.parameter_index, packed.memory, packed.gust, packed.emulation,
                         packed.emulation_memory, acc, status)
    total = first.control_steps
    chunk = chunk_control_steps(first, record_every, len(packed.references), chunk_s)
    start = time.perf_counter()
    for k0 in range(0, total, chunk):
        kc = min(chunk, total - k0)
        s0, s1 = k0 * first.substeps, (k0 + kc) * first.substeps
        r0, r1 = s0 // record_every, s1 // record_every
        single = kc == total
        if single:
            buf, sat_buf = rec, sat_rec
        else:  # the loop writes every row of a chunk but the first, which holds the previous chunk's last state
            buf = np.empty((n, r1 + 1 - r0, RECORD_SIZE))
            buf[:, 0] = rec[:, r0]
            sat_buf = np.ascontiguousarray(sat_rec[:, r0:r1 + 1])
        ref_part = packed.sample_reference(np.arange(s0, s1 + 1) * dt)
        loop(arrays, ChunkArrays(ref_part, buf, sat_buf, dt, first.substeps, k0, kc, record_every,
                                 packed.limits.copy()))
        del ref_part
        if not single:
            rec[:, r0:r1 + 1] = buf
            sat_rec[:, r0:r1 + 1] = sat_buf
        if on_chunk is not None:
            on_chunk(row_times[r0:r1 + 1], rec[:, r0:r1 + 1])
        if should_stop is not None and k0 + kc < total and should_stop():
            raise SimulationStopped(f"stopped at t = {s1 * dt:g} s of {first.steps * dt:g} s")
    wall = time.perf_counter() - start
    return BatchResult(
        scenarios=scenarios,
        controllers=controllers,
        time_s=row_times,
        records=rec,
        satellite_thrust=sat_rec,
        emulation_memory=packed.emulation_memory,
        reference=packed.sample_reference(row_times),
        accumulators=acc,
        status=status,
        record_every=record_every,
        wall_time_s=wall,
    )


def simulate(scenario: Scenario, record_every: int = 1, chunk_s: float | None = None,
             on_chunk: Callable[[np.ndarray, np.ndarray], None] | None = None,
             should_stop: Callable[[], bool] | None = None, kernel: str = "vectorised") -> RunResult:
    """Run one scenario (a batch of one); see :func:`simulate_batch` for the arguments.

    Parameters
    ----------
    scenario : Scenario
    record_every, chunk_s, on_chunk, should_stop, kernel
        As :func:`simulate_batch`.

    Returns
    -------
    RunResult
    """
    return simulate_batch([scenario], record_every=record_every, chunk_s=chunk_s, on_chunk=on_chunk,
                          should_stop=should_stop, kernel=kernel)[0]
