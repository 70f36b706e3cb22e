"""What the CLI and the API share about a formation (several satellites, one quadrotor each, one lab).

The emulation itself is :mod:`sim_core.satellite.formation` (the shared similarity map, the members'
scenarios, one ``simulate_batch`` for all of them, the formation metrics); this module only turns
its results into the documents the server answers and writes:

- :func:`mapping_document`: ``map_formation(...)`` as JSON, with the sampled trajectories left out
  when brief;
- :func:`member_series`: one table of every member's flown series with a leading ``member`` column
  (``quadsat map --series`` and ``GET /api/runs/{formation id}/series``);
- :func:`pair_series`: the range of every pair (flown, twins', planned), ready for JSON.
"""
from __future__ import annotations

from collections.abc import Sequence
from datetime import datetime
from itertools import combinations
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from server.schemas import json_safe
from sim_core.satellite.formation_batch import EmulationController, name_or_settings_schema
from sim_core.satellite.request import MappingRequest
from sim_core.scenario import MAX_PHYSICS_RATE_HZ
from sim_core.vehicle import VehicleSpec

PAIR_SERIES_POINTS = 501
"""Most samples of each pair's range series in an API answer and its stored row (evenly thinned, the last
kept; the member runs keep every row): ten series of 501 numbers are about 100 kB of JSON a pair."""


class FormationRunRequest(BaseModel):
    """``POST /api/runs`` of a formation: several satellites, one quadrotor each, flown as one batch."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    formation: MappingRequest = Field(..., description="A mapping request with `satellites` (two or more; "
                                      "optionally `vehicles` and `plants`, one per satellite).")
    controller: EmulationController = Field(
        "integral_lqr", description="The controller every member's quadrotor flies: a type name or its settings.",
        json_schema_extra=name_or_settings_schema, validate_default=True)
    name: str | None = Field(None, min_length=1, max_length=200, description="The formation's name (default: its "
                             "satellites' names).")
    physics_rate_hz: float | None = Field(None, gt=0, le=MAX_PHYSICS_RATE_HZ,
                                          description="RK4 rate of every member (Hz; default the emulation's).")


class FormationMemberOut(BaseModel):
    """One member of a stored formation: an ordinary stored run."""

    index: int = Field(..., description="The member's index (its satellite in `satellites`).")
    run_id: str = Field(..., description="The member's run: GET /api/runs/{run_id} and its /series.")
    name: str
    vehicle: str = Field(..., description="The member's quadrotor: its preset name (`custom` after overrides).")
    status: Literal["completed", "diverged"]
    series_url: str


class FormationRunOut(BaseModel):
    """A formation flown and stored (``POST /api/runs`` with a formation; ``GET /api/runs/{id}``)."""

    id: str
    kind: Literal["formation"] = "formation"
    name: str
    status: Literal["completed", "diverged"] = Field(..., description="diverged when a member diverged.")
    created_at: datetime
    wall_time_s: float = Field(..., description="Time the one compiled batch of every member took (s).")
    controller: Any = Field(..., description="The controller every member flew, as the request named it.")
    request: dict[str, Any] = Field(..., description="The formation's mapping request as flown.")
    mapping: dict[str, Any] = Field(..., description="The shared map: feasible, length_scale, time_scale, "
                                    "min_separation_m, downwash_ratio, placement, reasons.")
    formation: dict[str, Any] = Field(..., description="The formation metrics: each member's emulation block, each "
                                      "pair's range error and closest approach, formation_verdict, reasons.")
    pairs: list[dict[str, Any]] = Field(..., description="Each pair's range series: members [i, j] and the "
                                        "flown, twins' and planned range against orbit time (at most "
                                        f"{PAIR_SERIES_POINTS} samples).")
    members: list[FormationMemberOut]
    member_run_ids: list[str]
    series_url: str = Field(..., description="Every member's series in one table with a leading `member` column.")

MEMBER_COLUMN = "member"
"""Name of the leading column of a formation's series table: the member's index (0, 1, …)."""

TRAJECTORY_KEYS = frozenset({"time_s", "position_m", "velocity_m_s", "acceleration_m_s2", "thrust_lvlh_n",
                             "thrust_body_n"})
"""Sampled arrays of a satellite's mapping that ``--brief`` leaves out (as for a single satellite)."""


def brief_mapping(member: dict[str, Any]) -> dict[str, Any]:
    """A single satellite's mapping document without its sampled trajectories (``quadsat map --brief``).

    Parameters
    ----------
    member : dict
        ``MappingResult.model_dump(mode="json")``.

    Returns
    -------
    dict
        A copy without ``trajectory`` and without the sampled arrays of ``satellite``.
    """
    out = {k: v for k, v in member.items() if k != "trajectory"}
    if isinstance(out.get("satellite"), dict):
        out["satellite"] = {k: v for k, v in out["satellite"].items() if k not in TRAJECTORY_KEYS}
    return out


def mapping_document(result: Any, brief: bool = False) -> dict[str, Any]:
    """The JSON document of a formation's mapping.

    Parameters
    ----------
    result : sim_core.satellite.formation.FormationMappingResult
        What :func:`~sim_core.satellite.formation.map_formation` answered.
    brief : bool
        Leave out every member's sampled trajectories and the pairs' sampled series (``time_s``,
        ranges), keeping the scalars (closest approach, minimum separation and when).

    Returns
    -------
    dict
        ``result.model_dump(mode="json")`` (strict JSON: non-finite numbers are null).
    """
    out = json_safe(result.model_dump(mode="json"))
    if brief:
        out["members"] = [brief_mapping(m) for m in out.get("members") or []]
        out["pairs"] = [{k: v for k, v in pair.items() if not isinstance(v, list) or k == "members"}
                        for pair in out.get("pairs") or []]
    return out


def member_series(runs: Sequence[Any]) -> tuple[tuple[str, ...], np.ndarray]:
    """Every member's flown series in one table, member after member, with a leading ``member`` column.

    Parameters
    ----------
    runs : sequence of RunResult
        The members' runs in member order (``FormationRun.runs``); they share their columns
        (:meth:`~sim_core.simulate.RunResult.extended_series`: a satellite emulation's).

    Returns
    -------
    columns : tuple of str
        ``("member", *the runs' columns)``.
    table : ndarray, shape (sum of the members' rows, 1 + columns)
        Member ``i``'s rows hold ``i`` in the first column.

    Raises
    ------
    ValueError
        If the members' series do not have the same columns.
    """
    columns: tuple[str, ...] | None = None
    parts = []
    for index, run in enumerate(runs):
        names, table = run.extended_series()
        if columns is None:
            columns = tuple(names)
        elif tuple(names) != columns:
            raise ValueError(f"member {index}'s series has other columns than member 0's")
        parts.append(np.column_stack([np.full(table.shape[0], float(index)), table]))
    if columns is None:
        raise ValueError("a formation has members; got none")
    return (MEMBER_COLUMN, *columns), np.concatenate(parts, axis=0)


def write_member_csv(path: str, runs: Sequence[Any]) -> int:
    """Write :func:`member_series` as CSV (a header row of the column names); returns its rows.

    Parameters
    ----------
    path : str
        The file written (overwritten).
    runs : sequence of RunResult
        The members' runs in member order.

    Returns
    -------
    int
        Data rows written (all members together).
    """
    columns, table = member_series(runs)
    fmt = ["%d"] + ["%.10g"] * (len(columns) - 1)
    np.savetxt(path, table, delimiter=",", header=",".join(columns), comments="", fmt=fmt)
    return int(table.shape[0])


def vehicle_name(vehicle: VehicleSpec) -> str:
    """A member's quadrotor in a word: its preset name, ``custom`` when the preset is overridden.

    Parameters
    ----------
    vehicle : VehicleSpec
        The member's quadrotor model (``MappingRequest.member_vehicles()[i]``).

    Returns
    -------
    str
    """
    overridden = vehicle.model_dump(exclude_none=True, exclude={"preset"})
    return f"{vehicle.preset}-custom" if overridden else vehicle.preset


def thinned(values: Any, points: int = PAIR_SERIES_POINTS) -> Any:
    """Every ``k``-th item of a list (the last one kept) so that at most ``points`` remain; other values as they are.

    Parameters
    ----------
    values : list or any
    points : int

    Returns
    -------
    list or any
    """
    if not isinstance(values, list) or len(values) <= points:
        return values
    step = -(-(len(values) - 1) // (points - 1))
    picked = values[::step]
    return picked if picked[-1] is values[-1] else [*picked, values[-1]]


def pair_series(request: Any, runs: Sequence[Any], points: int | None = None) -> list[dict[str, Any]]:
    """The relative range of every pair of members, as plain JSON lists.

    Parameters
    ----------
    request : MappingRequest
        The formation request that was flown.
    runs : sequence of RunResult
        The members' runs in member order.
    points : int, optional
        Most samples per series.

    Returns
    -------
    list of dict
        One ``{"members": [i, j], **pair_range_series(request, runs, i, j)}`` per pair ``i < j``
        (keys as :func:`sim_core.satellite.formation.pair_range_series` documents them: orbit
        time, flown range, the twins' range and the planned range), arrays as lists; with
        ``points``, each list thinned to at most that many samples (:func:`thinned`).
    """
    from sim_core.satellite.formation import pair_range_series

    out = []
    for i, j in combinations(range(len(runs)), 2):
        series = json_safe(dict(pair_range_series(request, runs, i, j)))
        if points is not None:
            series = {k: thinned(v, points) for k, v in series.items()}
        out.append({**series, "members": [i, j]})
    return out
