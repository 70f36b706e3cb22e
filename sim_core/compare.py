"""Side-by-side comparison of controllers on one scenario (same plant, reference, start, grid).

:func:`compare_controllers` flies every controller as one batch (:func:`sim_core.simulate.simulate_batch`):
the members differ only in the controller, so the plant (including its parametric uncertainty),
the reference, the initial state, the disturbances and the time grid are shared. The result is
JSON-ready (``model_dump()``): one row of figures per controller for the table, and one run per
controller (metrics and a thinned time series) for overlay plots. The CLI (``quadsat compare``),
the REST API (``POST /api/compare``) and the browser's compare panel all use it.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, PrivateAttr

from sim_core.controllers import registry
from sim_core.errors import ParameterError, ParameterErrors
from sim_core.scenario import Scenario
from sim_core.simulate import DELIVERED_COLUMNS, SERIES_COLUMNS, BatchResult, build_controller, simulate_batch

DEFAULT_CONTROLLERS = registry.DEFAULT_COMPARISON
DEFAULT_MAX_POINTS = 1000
MAX_RECORDED_ROWS = 50_000   # rows kept per member for the metrics that use recorded rows

KNOWN_TYPES = registry.KNOWN_TYPES


class AxisValues(BaseModel):
    """One value per inertial axis (None where the figure does not apply)."""

    model_config = ConfigDict(extra="forbid")
    x: float | None = None
    y: float | None = None
    z: float | None = None


class ComparisonRow(BaseModel):
    """The table row of one controller."""

    model_config = ConfigDict(extra="forbid")
    label: str = Field(description="Column label (the controller type, numbered if repeated).")
    type: str = Field(description="Controller type.")
    settings: dict[str, Any] = Field(description="The settings this controller actually flew with.")
    rms_error_m: AxisValues
    max_error_m: AxisValues
    phase_lag_deg: AxisValues = Field(description="Lag behind a periodic reference (None otherwise).")
    phase_lag_s: AxisValues
    amplitude_ratio: AxisValues
    steady_state_error_m: AxisValues = Field(description="Mean error over the last 10 % of the run.")
    energy_j: float | None = Field(description="Shaft energy ∫ Σ d Ω³ dt (J).")
    peak_rotor_speed_rad_s: float | None
    saturation_time_s: float | None = Field(description="Time with any command clipped (controller or mixer).")
    input_saturation_time_s: dict[str, float] | None = Field(None, description="Time at the limit per input U1..U4.")
    rms_attitude_error_deg: float | None
    max_attitude_error_deg: float | None
    diverged: bool
    diverged_at_s: float | None = None
    divergence_reason: str | None = None


class ComparisonRun(BaseModel):
    """One controller's run for overlay plots."""

    model_config = ConfigDict(extra="forbid")
    label: str
    controller: dict[str, Any] = Field(description="The controller's settings and design facts.")
    metrics: dict[str, Any] = Field(description="All run metrics (sim_core.metrics).")
    series: dict[str, list[float | None]] = Field(
        description=f"Thinned time series, columns {list(SERIES_COLUMNS + DELIVERED_COLUMNS)} and the reference's own.")


class ComparisonResult(BaseModel):
    """Controllers flown on one scenario; ``rows`` for the table, ``runs`` for the plots."""

    model_config = ConfigDict(extra="forbid")
    scenario: dict[str, Any] = Field(description="The scenario flown (its controller only gave the shared settings).")
    controllers: list[str] = Field(description="Labels, in the order given.")
    title: str = Field(description="What the controllers share, in words.")
    shared_settings: dict[str, Any] = Field(
        description="Outer-loop settings (limits, feed-forward switches) every controller that has them flew with, "
                    "unless its own settings named them explicitly.")
    rows: list[ComparisonRow]
    runs: list[ComparisonRun]
    wall_time_s: float
    _batch: BatchResult | None = PrivateAttr(None)

    @property
    def batch(self) -> BatchResult | None:
        """The full-resolution batch (not serialised; only on results made in this process)."""
        return self._batch

    def row(self, label: str) -> ComparisonRow:
        """The row of controller ``label``.

        Parameters
        ----------
        label : str
            A controller's label.

        Returns
        -------
        ComparisonRow
        """
        for r in self.rows:
            if r.label == label:
                return r
        raise KeyError(label)


def _finite(value: Any) -> float | None:
    if value is None:
        return None
    v = float(value)
    return v if math.isfinite(v) else None


def _axes(values: dict[str, Any] | None) -> AxisValues:
    values = values or {}
    return AxisValues(**{a: _finite(values.get(a)) for a in ("x", "y", "z")})


def _json_safe(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_safe(v) for v in obj]
    if isinstance(obj, (float, np.floating)):
        return _finite(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.ndarray):
        return _json_safe(obj.tolist())
    return obj


def shared_settings(controller: BaseModel) -> tuple[dict[str, Any], str]:
    """The outer-loop settings a comparison shares, and where they come from.

    The fields are the registry's ``shared_fields`` of all controllers (tilt and body-rate limits,
    velocity and acceleration feed-forward). Their values are the scenario controller's where it
    has them, the paper's LQR defaults otherwise.

    Parameters
    ----------
    controller : BaseModel
        The scenario's controller settings.

    Returns
    -------
    values : dict
        Field -> value shared by the comparison.
    source : str
        Where the values come from (the scenario's controller or the LQR defaults).
    """
    names = list(dict.fromkeys(f for e in registry.REGISTRY.values() for f in e.shared_fields))
    paper = registry.REGISTRY["lqr"].default_settings()
    own = registry.REGISTRY[controller.type].shared_fields
    values = {f: getattr(controller if f in own else paper, f) for f in names if f in own or hasattr(paper, f)}
    if own:
        source = f"the scenario's {controller.type} controller" + (
            "" if set(own) >= set(values) else ", the rest the paper's LQR defaults")
    else:
        source = f"the paper's LQR defaults (the scenario's {controller.type} controller has no outer loop)"
    return values, source


def _shared_title(values: dict[str, Any], source: str) -> str:
    def show(name: str, value: Any) -> str:
        if isinstance(value, bool):
            return f"{name.replace('_', ' ')} {'on' if value else 'off'}"
        return f"{name} {value:g}"

    return "shared by every controller that has it: " + ", ".join(show(k, v) for k, v in values.items()) + \
        f" (from {source}; a controller's own explicit settings win)"


def resolve_controllers(controllers: Sequence[str | dict[str, Any] | BaseModel],
                        shared: dict[str, Any] | None = None) -> tuple[list[str], list[BaseModel]]:
    """Labels and validated settings of a list of controller names, settings dicts or settings models.

    A dict may carry a ``label`` key (not part of the settings). Repeated labels are numbered
    (``fuzzy``, ``fuzzy#2``). ``shared`` values are given to every controller that has the
    field (its registry ``shared_fields``) and does not set it explicitly (a name sets nothing, a
    dict the keys it has, a settings model its ``model_fields_set``).

    Parameters
    ----------
    controllers : sequence of str, dict or settings model
        What to compare.
    shared : dict, optional
        Outer-loop values given to every controller that has the field.

    Returns
    -------
    labels, settings : list of str, list of BaseModel

    Raises
    ------
    ParameterError
        Naming ``controllers[i]`` (and the field) for an unknown type or bad settings.
    """
    if isinstance(controllers, (str, bytes)) or not isinstance(controllers, Sequence):
        raise ParameterError("controllers", "must be a list of controller names or settings")
    if not controllers:
        raise ParameterError("controllers", "name at least one controller")
    labels: list[str] = []
    settings: list[BaseModel] = []
    for i, item in enumerate(controllers):
        label = None
        if isinstance(item, dict):
            item = dict(item)
            label = item.pop("label", None)
        elif not isinstance(item, (str, BaseModel)):
            raise ParameterError(f"controllers[{i}]", f"must be a name or a settings object, got {type(item).__name__}")
        model = registry.resolve(item, f"controllers[{i}]")
        if shared:
            explicit = set(item) if isinstance(item, dict) else (
                set(item.model_fields_set) if isinstance(item, BaseModel) else set())
            update = {f: shared[f] for f in registry.REGISTRY[model.type].shared_fields
                      if f in shared and f not in explicit}
            if update:
                model = registry.resolve({**model.model_dump(), **update}, f"controllers[{i}]")
        base = str(label) if label else model.type
        name = base
        k = 2
        while name in labels:
            name = f"{base}#{k}"
            k += 1
        labels.append(name)
        settings.append(model)
    return labels, settings


def _controller_error(error: ParameterError, scenarios: Sequence[Scenario]) -> ParameterError:
    """``error`` of a comparison's batch located at the controller that caused it: a member's
    ``controller.zeta_max.P`` is ``controllers[i].zeta_max.P`` of the comparison request."""
    items = error.items if isinstance(error, ParameterErrors) else [error]
    if not any(e.location[:1] == ("controller",) for e in items):
        return error
    for i, member in enumerate(scenarios):
        try:
            build_controller(member)
        except ParameterError as exc:
            found = exc.items if isinstance(exc, ParameterErrors) else [exc]
            located = [ParameterError(("controllers", i) + e.location[1:], e.message)
                       if e.location[:1] == ("controller",) else e for e in found]
            return located[0] if len(located) == 1 else ParameterErrors(located)
    return error


def _thin(table: np.ndarray, max_points: int) -> np.ndarray:
    if len(table) <= max_points:
        return table
    idx = np.unique(np.linspace(0, len(table) - 1, max_points).round().astype(int))
    return table[idx]


def compare_controllers(scenario: Scenario, controllers: Sequence[str | dict[str, Any] | BaseModel] = DEFAULT_CONTROLLERS,
                        max_points: int = DEFAULT_MAX_POINTS) -> ComparisonResult:
    """Fly ``scenario`` once per controller, all in one batch, and compare.

    Parameters
    ----------
    scenario : Scenario
        Plant, reference, start, duration, rates and disturbances; its ``controller`` gives the
        outer-loop settings every compared controller shares (:func:`shared_settings`): the
        comparison is fair by construction.
    controllers : list of str, dict or settings model
        Controller type names (default settings), settings dicts (``{"type": "fuzzy", ...}``,
        optionally with a ``label``), or validated settings.
    max_points : int
        Most rows kept per run's series (evenly thinned; the metrics use full resolution).

    Returns
    -------
    ComparisonResult

    Raises
    ------
    ParameterError
        Unknown controller, bad settings, or a controller that cannot be built for this vehicle.
    """
    if max_points < 2:
        raise ParameterError("max_points", "must be at least 2")
    shared, source = shared_settings(scenario.controller)
    labels, settings = resolve_controllers(controllers, shared)
    base = scenario.model_dump(mode="json", exclude={"controller"})
    scenarios = [Scenario.model_validate({**base, "controller": s.model_dump(mode="json")}) for s in settings]
    record_every = max(1, int(math.ceil(scenario.steps / MAX_RECORDED_ROWS)))
    try:
        batch = simulate_batch(scenarios, record_every=record_every)
    except ParameterError as exc:
        raise _controller_error(exc, scenarios) from None
    rows: list[ComparisonRow] = []
    runs: list[ComparisonRun] = []
    for label, model, run in zip(labels, settings, batch):
        m = run.metrics
        rows.append(ComparisonRow(
            label=label,
            type=model.type,
            settings=_json_safe(model.model_dump(mode="json")),
            rms_error_m=_axes(m.get("rms_error_m")),
            max_error_m=_axes(m.get("max_error_m")),
            phase_lag_deg=_axes(m.get("phase_lag_deg")),
            phase_lag_s=_axes(m.get("phase_lag_s")),
            amplitude_ratio=_axes(m.get("amplitude_ratio")),
            steady_state_error_m=_axes(m.get("steady_state_error_m")),
            energy_j=_finite(m.get("energy_j")),
            peak_rotor_speed_rad_s=_finite(m.get("max_rotor_speed_rad_s")),
            saturation_time_s=_finite(m.get("saturation_time_s")),
            input_saturation_time_s=_json_safe(m.get("input_saturation_time_s")),
            rms_attitude_error_deg=_finite(m.get("rms_attitude_error_deg")),
            max_attitude_error_deg=_finite(m.get("max_attitude_error_deg")),
            diverged=bool(m.get("diverged")),
            diverged_at_s=_finite(m.get("diverged_at_s")),
            divergence_reason=m.get("divergence_reason"),
        ))
        columns, full = run.extended_series()
        table = _thin(full, max_points)
        series = {name: _json_safe(table[:, j]) for j, name in enumerate(columns)}
        runs.append(ComparisonRun(label=label, controller=_json_safe(run.controller.describe()),
                                  metrics=_json_safe(m), series=series))
    result = ComparisonResult(scenario=scenario.model_dump(mode="json", exclude={"controller"}), controllers=labels,
                              title=_shared_title(shared, source), shared_settings=_json_safe(shared),
                              rows=rows, runs=runs, wall_time_s=batch.wall_time_s)
    result._batch = batch
    return result


# --- presentation: table and overlay plots -------------------------------------------------------------
def _fmt(value: float | None, digits: int = 3) -> str:
    if value is None:
        return "-"
    if value == 0:
        return "0"
    if abs(value) < 10 ** (-digits):
        return f"{value:.2e}"
    return f"{value:.{digits}f}"


def format_table(result: ComparisonResult) -> str:
    """Plain-text table: one column per controller, one line per figure.

    Parameters
    ----------
    result : ComparisonResult

    Returns
    -------
    str
    """
    lines: list[tuple[str, list[str]]] = []

    def add(name: str, values: list[str]) -> None:
        lines.append((name, values))

    rows = result.rows

    def setting(value: Any) -> str:
        if value is None:
            return "-"
        if isinstance(value, bool):
            return "on" if value else "off"
        return _fmt(float(value), 3) if isinstance(value, (int, float)) else str(value)

    # What each controller flew with (the shared outer-loop settings; "-" where it has no such setting).
    for name in result.shared_settings:
        add(f"setting {name}", [setting(r.settings.get(name)) for r in rows])
    for key, unit in (("rms_error_m", "m"), ("max_error_m", "m"), ("steady_state_error_m", "m")):
        for axis in ("x", "y", "z"):
            add(f"{key.removesuffix('_m').replace('_', ' ')} {axis} ({unit})",
                [_fmt(getattr(getattr(r, key), axis), 4) for r in rows])
    for axis in ("x", "y", "z"):
        if any(getattr(r.phase_lag_deg, axis) is not None for r in rows):
            add(f"phase lag {axis} (deg)", [_fmt(getattr(r.phase_lag_deg, axis), 2) for r in rows])
            add(f"amplitude ratio {axis}", [_fmt(getattr(r.amplitude_ratio, axis), 3) for r in rows])
    add("energy (J)", [_fmt(r.energy_j, 2) for r in rows])
    add("peak rotor speed (rad/s)", [_fmt(r.peak_rotor_speed_rad_s, 1) for r in rows])
    add("time at saturation (s)", [_fmt(r.saturation_time_s, 3) for r in rows])
    add("rms attitude error (deg)", [_fmt(r.rms_attitude_error_deg, 3) for r in rows])
    add("diverged", [("at %.3f s" % r.diverged_at_s) if r.diverged and r.diverged_at_s is not None else
                     ("yes" if r.diverged else "no") for r in rows])
    head = ["metric"] + [r.label for r in rows]
    width0 = max(len(head[0]), *(len(n) for n, _ in lines))
    widths = [max(len(head[j + 1]), *(len(v[j]) for _, v in lines)) for j in range(len(rows))]
    out = ["  ".join([head[0].ljust(width0)] + [h.rjust(w) for h, w in zip(head[1:], widths)])]
    out.append("  ".join(["-" * width0] + ["-" * w for w in widths]))
    for name, values in lines:
        out.append("  ".join([name.ljust(width0)] + [v.rjust(w) for v, w in zip(values, widths)]))
    return "\n".join(out)
