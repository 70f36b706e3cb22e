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
from sim_core.integrate import ACCUMULATOR_SIZE, DIVERGED_NOT_FINITE, run_batch
from sim_core.metrics import compute_metrics
from sim_core.satellite.in_the_loop import EMULATION_MEMORY_SIZE, EMULATION_SIZE
from sim_core.scenario import Scenario
from sim_core.trajectories.base import REF_POSITION, REF_YAW, REFERENCE_SIZE

SERIES_COLUMNS = (
    "t", "x", "y", "z", "vx", "vy", "vz", "q0", "q1", "q2", "q3", "wx", "wy", "wz",
    "u1", "u2", "u3", "u4", "omega1", "omega2", "omega3", "omega4", "x_ref", "y_ref", "z_ref", "yaw_ref",
)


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
        """(R, 15) reference of member ``index``."""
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
        return self.batch.scenarios[self.index]

    @property
    def controller(self) -> Controller:
        return self.batch.controllers[self.index]

    @property
    def metrics(self) -> dict[str, Any]:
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
        return self.batch.time_s[: self.valid_rows]

    @property
    def states(self) -> np.ndarray:
        return self.batch.states[self.index, : self.valid_rows]

    @property
    def inputs(self) -> np.ndarray:
        return self.batch.inputs[self.index, : self.valid_rows]

    @property
    def reference(self) -> np.ndarray:
        return self.batch.reference_of(self.index)[: self.valid_rows]

    def series(self) -> np.ndarray:
        """Table (rows, len(SERIES_COLUMNS)) in the column order of :data:`SERIES_COLUMNS`."""
        s = self.states
        ref = self.reference
        return np.column_stack([self.time_s, s[:, :13], self.inputs, s[:, 13:17], ref[:, REF_POSITION], ref[:, REF_YAW]])

    @property
    def satellite_thrust(self) -> np.ndarray:
        """(rows, 3) commanded satellite thrust in LVLH (N) of a satellite-in-the-loop run (zeros otherwise)."""
        thrust = self.batch.satellite_thrust
        if thrust is None:
            return np.zeros((self.valid_rows, 3))
        return thrust[self.index, : self.valid_rows]

    def extended_series(self) -> tuple[tuple[str, ...], np.ndarray]:
        """Column names and table: :meth:`series` plus the reference's own columns (a satellite
        reference adds the flown track mapped back to LVLH and the satellite's thrust)."""
        extra = getattr(self.scenario.reference, "extra_series", None)
        columns, table = SERIES_COLUMNS, self.series()
        if extra is not None:
            names, values = extra(self)
            columns, table = columns + tuple(names), np.column_stack([table, values])
        return columns, table

    def series_dict(self) -> dict[str, list[float]]:
        """Series as ``{column: values}`` (the columns of :meth:`extended_series`)."""
        columns, table = self.extended_series()
        return {name: table[:, j].tolist() for j, name in enumerate(columns)}

    def write_csv(self, path: str | Path) -> None:
        """Write :meth:`extended_series` as CSV with a header row of its column names."""
        columns, table = self.extended_series()
        np.savetxt(path, table, delimiter=",", header=",".join(columns), comments="", fmt="%.10g")

    def to_dict(self, include_series: bool = False) -> dict[str, Any]:
        """JSON-ready result: scenario, controller design facts, metrics (and optionally the series)."""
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
    for i, s in enumerate(scenarios[1:], start=1):
        if (s.steps, s.substeps, s.physics_rate_hz) != (first.steps, first.substeps, first.physics_rate_hz):
            raise ParameterError(
                f"scenarios[{i}]", "a batch needs one time grid: duration_s, physics_rate_hz and control_rate_hz "
                                   "must equal those of scenarios[0]")


def build_controller(scenario: Scenario) -> Controller:
    """Build the scenario's controller from its nominal vehicle.

    Raises
    ------
    ParameterError
        Every error, at its place in the scenario: a controller setting under ``controller``,
        anything else (``vehicle``, ``reference``, ...) where it is.
    """
    try:
        return scenario.controller.build(scenario.nominal_vehicle, scenario)
    except ValidationError as exc:
        raise from_validation_error(exc, ("controller",)) from None
    except ParameterError as exc:
        items = exc.items if isinstance(exc, ParameterErrors) else [exc]
        located = [e if e.location[:1] and e.location[0] in Scenario.model_fields else e.within("controller")
                   for e in items]
        raise (located[0] if len(located) == 1 else ParameterErrors(located)) from None
    except ValueError as exc:
        raise ParameterError("controller", str(exc)) from None


def simulate_batch(scenarios: Sequence[Scenario], record_every: int = 1,
                   controllers: Sequence[Controller] | None = None, chunk_s: float | None = None,
                   on_chunk: Callable[[np.ndarray, np.ndarray], None] | None = None) -> BatchResult:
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
        scenario's controller is built from its nominal vehicle.
    chunk_s : float, optional
        Compute in chunks of about this much simulated time (s) instead of in one call; the result
        is identical. With ``on_chunk`` this streams a run while it computes.
    on_chunk : callable, optional
        ``on_chunk(time_s (r,), records (N, r, 21))`` after each chunk with its rows (the first
        row repeats the previous chunk's last one, with the command from then on).

    Returns
    -------
    BatchResult

    Raises
    ------
    ParameterError
        Empty batch, mixed time grids, impossible plant, or a controller that cannot be built.
    """
    scenarios = list(scenarios)
    if not scenarios:
        raise ParameterError("scenarios", "a batch needs at least one scenario")
    if int(record_every) < 1:
        raise ParameterError("record_every", "must be a positive integer")
    record_every = int(record_every)
    _check_same_grid(scenarios)
    first = scenarios[0]
    n = len(scenarios)
    if controllers is None:
        controllers = [build_controller(s) for s in scenarios]
    controllers = list(controllers)

    t_phys = first.time_grid()
    references = [s.reference.model_dump_json() for s in scenarios]
    if all(r == references[0] for r in references):
        ref = first.reference.sample(t_phys)[None]
    else:
        ref = np.stack([s.reference.sample(t_phys) for s in scenarios])
    ref = np.ascontiguousarray(ref)
    if ref.shape[-1] != REFERENCE_SIZE or not np.all(np.isfinite(ref)):
        raise ParameterError("reference", "reference trajectory is not finite")

    x0 = np.stack([s.initial_vector() for s in scenarios])
    plant = np.stack([s.plant_vehicle.to_vector() for s in scenarios])
    nominal = np.stack([c.nominal.to_vector() for c in controllers])
    dist = np.stack([s.disturbances.to_vector() for s in scenarios])
    seeds = np.array([s.seed for s in scenarios], dtype=np.int64)
    kinds = np.array([c.kind for c in controllers], dtype=np.int64)
    p_size = max(c.parameters.size for c in controllers)
    params = np.zeros((n, max(p_size, 1)))
    m_size = max(c.memory_size for c in controllers)
    memory = np.zeros((n, m_size))
    for i, c in enumerate(controllers):
        params[i, : c.parameters.size] = c.parameters
        memory[i, : c.memory_size] = c.initial_memory()
    emulation = np.zeros((n, EMULATION_SIZE))
    for i, s in enumerate(scenarios):
        vector = getattr(s.reference, "emulation_vector", None)
        if vector is not None:
            emulation[i] = vector()
    emulation_memory = np.zeros((n, EMULATION_MEMORY_SIZE))
    limits = np.array([[s.divergence.max_distance_m, s.divergence.max_body_rate_rad_s] for s in scenarios])
    if np.ptp(limits, axis=0).any():
        # The loop takes one set of limits; members with different limits run in their own batches.
        raise ParameterError("divergence", "members of one batch must share divergence limits")

    rows = first.steps // record_every + 1
    rec = np.empty((n, rows, FULL_STATE_SIZE + 4))
    sat_rec = np.zeros((n, rows, 3))
    acc = np.zeros((n, ACCUMULATOR_SIZE))
    status = np.zeros((n, 2))
    state = np.ascontiguousarray(x0)
    gust = np.zeros((n, 3))
    idx = np.arange(rows) * record_every
    total = first.control_steps
    chunk = total
    if chunk_s is not None:
        # Whole control periods, and a whole number of recorded rows per chunk.
        align = record_every // math.gcd(record_every, first.substeps)
        chunk = max(1, math.ceil(chunk_s * first.control_rate_hz / align)) * align
    start = time.perf_counter()
    for k0 in range(0, total, chunk):
        kc = min(chunk, total - k0)
        s0, s1 = k0 * first.substeps, (k0 + kc) * first.substeps
        r0, r1 = s0 // record_every, s1 // record_every
        single = kc == total
        buf = rec if single else np.ascontiguousarray(rec[:, r0:r1 + 1])
        sat_buf = sat_rec if single else np.ascontiguousarray(sat_rec[:, r0:r1 + 1])
        ref_part = ref if single else np.ascontiguousarray(ref[:, s0:s1 + 1])
        run_batch(state, plant, nominal, dist, seeds, kinds, params, memory, gust, ref_part, first.physics_dt_s,
                  first.substeps, k0, kc, record_every, limits[0].copy(), buf, acc, status, emulation, emulation_memory,
                  sat_buf)
        if not single:
            rec[:, r0:r1 + 1] = buf
            sat_rec[:, r0:r1 + 1] = sat_buf
        if on_chunk is not None:
            on_chunk(t_phys[idx[r0:r1 + 1]], rec[:, r0:r1 + 1])
    wall = time.perf_counter() - start
    return BatchResult(
        scenarios=scenarios,
        controllers=controllers,
        time_s=t_phys[idx],
        records=rec,
        satellite_thrust=sat_rec,
        reference=ref[:, idx],
        accumulators=acc,
        status=status,
        record_every=record_every,
        wall_time_s=wall,
    )


def simulate(scenario: Scenario, record_every: int = 1, chunk_s: float | None = None,
             on_chunk: Callable[[np.ndarray, np.ndarray], None] | None = None) -> RunResult:
    """Run one scenario (a batch of one); see :func:`simulate_batch` for the arguments."""
    return simulate_batch([scenario], record_every=record_every, chunk_s=chunk_s, on_chunk=on_chunk)[0]
