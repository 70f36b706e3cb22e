"""Request and response models of the REST API (request bodies are the sim_core schemas themselves)."""
from __future__ import annotations

import math
from datetime import datetime
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field


def json_safe(value: Any) -> Any:
    """A copy of ``value`` that strict JSON can encode.

    Non-finite floats become None, numpy arrays and scalars become lists and numbers, complex
    numbers become ``[re, im]``, tuples and sets become lists.
    """
    kind = type(value)  # the exact built-in types first: they are nearly every value of a run's answer
    if kind is float:
        return value if math.isfinite(value) else None
    if kind is str or kind is int or kind is bool or value is None:
        return value
    if kind is dict or isinstance(value, dict):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, set, frozenset)):
        return [json_safe(v) for v in value]
    if isinstance(value, np.ndarray):
        return json_safe(value.tolist())
    if isinstance(value, np.generic):
        return json_safe(value.item())
    if isinstance(value, bool) or value is None or isinstance(value, (int, str)):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, complex):
        return [json_safe(value.real), json_safe(value.imag)]
    if isinstance(value, BaseModel):
        return json_safe(value.model_dump(mode="json"))
    return str(value)


class ErrorItem(BaseModel):
    field: str = Field(..., description="Dotted path of the offending field ('(body)' for the whole body).")
    message: str = Field(..., description="What is wrong, in words a user can act on.")


class ErrorResponse(BaseModel):
    """Body of every 4xx/5xx answer."""

    detail: str
    errors: list[ErrorItem] = Field(default_factory=list)


class Health(BaseModel):
    status: Literal["ok"] = "ok"
    version: str
    executor: Literal["local", "dask"]
    database: str = Field(..., description="Database kind (sqlite, postgresql, …).")
    live_view: bool
    auth_required: bool


class LiveViewInfo(BaseModel):
    enabled: bool
    url: str | None = Field(None, description="Address of the viser live 3D view, when enabled.")


class RunSummary(BaseModel):
    id: str
    name: str
    status: Literal["completed", "diverged"]
    created_at: datetime
    wall_time_s: float = Field(..., description="Time the compiled simulation loop took (s).")
    metrics: dict[str, Any]
    formation_id: str | None = Field(None, description="The formation this run is a member of (its id reads the "
                                                        "formation, GET /api/runs/{formation_id}, and deletes it "
                                                        "with its members); null for a run of its own.")
    member: int | None = Field(None, ge=0, description="The run's member index in that formation (0-based, the order "
                                                       "of the formation's satellites); null for a run of its own.")


class RunOut(RunSummary):
    scenario: dict[str, Any]
    controller: dict[str, Any] = Field(..., description="The controller's design facts (gains, eigenvalues, …).")
    record_every: int = Field(..., description="Physics steps between stored series rows.")
    series_rows: int
    series_url: str
    series_stored: bool = Field(..., description="Whether the series is in the database yet (it is written just "
                                                 "after the run is answered; reading it before waits for it).")


class RunPage(BaseModel):
    items: list[RunSummary]
    total: int
    offset: int
    limit: int


class SeriesOut(BaseModel):
    run_id: str
    columns: list[str]
    rows: int
    series: dict[str, list[float | None]] = Field(..., description="One list per column.")


BatchStatus = Literal["queued", "running", "done", "failed", "cancelled"]


class BatchOut(BaseModel):
    id: str
    status: BatchStatus
    kind: Literal["monte_carlo", "sweep", "formation_monte_carlo"] = Field(..., description="formation_monte_carlo: members are the draws of a formation Monte Carlo.")
    done: int = Field(..., description="Members finished and stored.")
    total: int
    progress: float = Field(..., ge=0, le=1, description="Share of the batch done, counting the simulated time of running chunks (local pool) as well as finished members.")
    members_in_progress: float = Field(0.0, ge=0, description="Members' worth of simulated time the running chunks have done (local pool; 0 on Dask).")
    executor: Literal["local", "dask"]
    chunk_size: int
    attempts: int = Field(..., description="Times execution (re)started: >1 after a resume.")
    created_at: datetime
    started_at: datetime | None
    finished_at: datetime | None
    summary: dict[str, dict[str, float | int | dict[str, int] | None]] | None = Field(
        None, description="Statistics of every metric over the members (when done): mean, std, min, max, "
                          "percentiles and count of each number; for each label metric (the emulation's "
                          "verdict, fidelity and maneuver) `counts` {label: members} and `count`.")
    error: str | None = None
    runs_url: str


class BatchMember(BaseModel):
    index: int
    metrics: dict[str, Any]


class BatchMemberPage(BaseModel):
    batch_id: str
    items: list[BatchMember]
    total: int = Field(..., description="Members stored so far.")
    offset: int
    limit: int


class ModelPreset(BaseModel):
    """A controller or trajectory type: its tag, what it is, its defaults and JSON schema."""

    type: str
    title: str
    defaults: dict[str, Any] | None
    json_schema: dict[str, Any]


class ControllerPreset(ModelPreset):
    """A controller of the registry (``sim_core.controllers.registry.describe()``) with its JSON schema."""

    label: str
    kind: int = Field(..., description="Kernel id of the compiled law.")
    capabilities: dict[str, bool] = Field(..., description="satellite_emulation, acceleration_command, "
                                          "firmware_export, integral_action, reference_feedforward.")
    default_settings: dict[str, Any]
    feedforward_fields: list[str] = Field(..., description="Boolean settings that switch reference feed-forward on.")
    shared_fields: list[str] = Field(..., description="Outer-loop settings a comparison shares between controllers.")
    compared_by_default: bool
    search_space: list[dict[str, Any]] = Field(default_factory=list, description="What quadsat tune / POST /api/tuning "
                                               "may vary (sim_core.tuning.space); empty: not tunable.")


class PresetsOut(BaseModel):
    vehicles: dict[str, dict[str, Any]]
    controllers: list[ControllerPreset]
    trajectories: list[ModelPreset]
    satellites: dict[str, Any]
    maneuvers: dict[str, Any]


class ControllerDesign(BaseModel):
    """``build_controller(scenario).describe()``: type plus its design facts."""

    model_config = ConfigDict(extra="allow")
    type: str
