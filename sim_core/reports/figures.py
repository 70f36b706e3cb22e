"""Every figure the project draws: the paper's Figs. 4–7 for the reproduction and the overlay plots of
a controller comparison (matplotlib's object API on the Agg canvas: no pyplot, no global state).
"""
from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from sim_core import quaternion
from sim_core.simulate import RunResult

if TYPE_CHECKING:
    from sim_core.compare import ComparisonResult, ComparisonRun

AXES = ("x", "y", "z")


def _save(fig: Figure, path: Path) -> Path:
    FigureCanvasAgg(fig)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path


def tracking_figure(run: RunResult, title: str, path: Path) -> Path:
    """Position and velocity against the reference, per axis (paper Figs. 4 and 6).

    Top row x, y, z (m), bottom row their velocities (m/s), inertial frame; reference dashed.

    Parameters
    ----------
    run : RunResult
        One flown run (recorded states, inputs and reference).
    title : str
        The figure's title.
    path : Path
        Where to write the PNG (its folder must exist).

    Returns
    -------
    Path
        ``path``, written.
    """
    t = run.time_s
    s = run.states
    ref = run.reference
    fig = Figure(figsize=(11, 6))
    for j, axis in enumerate(AXES):
        ax = fig.add_subplot(2, 3, 1 + j)
        ax.plot(t, ref[:, j], "k--", lw=1, label="reference")
        ax.plot(t, s[:, j], lw=1.3, label="flown")
        ax.set_ylabel(f"{axis} (m)")
        ax.grid(alpha=0.3)
        if j == 0:
            ax.legend(loc="best", fontsize=8)
        ax = fig.add_subplot(2, 3, 4 + j)
        ax.plot(t, ref[:, 3 + j], "k--", lw=1, label="reference")
        ax.plot(t, s[:, 3 + j], lw=1.3)
        ax.set_ylabel(f"v{axis} (m/s)")
        ax.set_xlabel("t (s)")
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    return _save(fig, path)


def response_figure(run: RunResult, title: str, path: Path) -> Path:
    """Quaternion, body rates, inputs U with their limits and rotor speeds (paper Figs. 5 and 7).

    Panels: ``q0..q3`` with the reference attitude dashed; body rates P, Q, R (rad/s) with the
    controller's body-rate limit if it has one; U1 (N) with its limit and U2..U4 (N·m) on a second
    axis; rotor speeds Ω1..Ω4 (rad/s) with the plant's maximum.

    Parameters
    ----------
    run : RunResult
        One flown run (recorded states, inputs and reference).
    title : str
        The figure's title.
    path : Path
        Where to write the PNG (its folder must exist).

    Returns
    -------
    Path
        ``path``, written.
    """
    t = run.time_s
    s = run.states
    u = run.inputs
    ref = run.reference
    info = run.controller.info
    fig = Figure(figsize=(11, 7))
    ax = fig.add_subplot(2, 2, 1)
    for j in range(4):
        line, = ax.plot(t, s[:, 6 + j], lw=1.2, label=f"q{j}")
        ax.plot(t, ref[:, 11 + j], "--", lw=0.8, color=line.get_color())
    ax.set_ylabel("q (dashed: reference)")
    ax.legend(loc="best", fontsize=8, ncol=2)
    ax.grid(alpha=0.3)
    ax = fig.add_subplot(2, 2, 2)
    for j, name in enumerate(("P", "Q", "R")):
        ax.plot(t, s[:, 10 + j], lw=1.2, label=name)
    rate_max = info.get("settings", {}).get("body_rate_max_rad_s")
    if rate_max:
        for sign in (1, -1):
            ax.axhline(sign * rate_max, color="k", ls=":", lw=0.8)
    ax.set_ylabel("ω (rad/s)")
    ax.legend(loc="best", fontsize=8)
    ax.grid(alpha=0.3)
    ax = fig.add_subplot(2, 2, 3)
    limits = info.get("input_limits", {})
    ax.plot(t, u[:, 0], lw=1.2, label="U1 (N)")
    if limits:
        ax.axhline(limits["U1_max"], color="C0", ls=":", lw=0.8)
    ax2 = ax.twinx()
    for j in range(1, 4):
        ax2.plot(t, u[:, j], lw=1.0, color=f"C{j}", label=f"U{j + 1} (N·m)")
    ax.set_ylabel("U1 (N)")
    ax2.set_ylabel("U2, U3, U4 (N·m)")
    ax.set_xlabel("t (s)")
    handles = ax.get_legend_handles_labels()
    handles2 = ax2.get_legend_handles_labels()
    ax.legend(handles[0] + handles2[0], handles[1] + handles2[1], loc="best", fontsize=8)
    ax.grid(alpha=0.3)
    ax = fig.add_subplot(2, 2, 4)
    for j in range(4):
        ax.plot(t, s[:, 13 + j], lw=1.0, label=f"Ω{j + 1}")
    ax.axhline(run.scenario.plant_vehicle.rotor_speed_max_rad_s, color="k", ls=":", lw=0.8, label="Ω max")
    ax.set_ylabel("Ω (rad/s)")
    ax.set_xlabel("t (s)")
    ax.legend(loc="best", fontsize=8, ncol=2)
    ax.grid(alpha=0.3)
    fig.suptitle(title)
    return _save(fig, path)


def comparison_figure(runs: list[RunResult], labels: list[str], title: str, path: Path,
                      attitude: bool = False) -> Path:
    """Several controllers on one scenario: position per axis and U1, or the attitude panels.

    Parameters
    ----------
    runs : list of RunResult
        The runs, one per controller, on the same time grid; the reference is the first run's.
    labels : list of str
        Legend label of each run.
    title : str
        The figure's title.
    path : Path
        Where to write the PNG (its folder must exist).
    attitude : bool
        Draw heading (deg, unwrapped), z (m), yaw rate R (rad/s) and U4 (N·m) instead of x, y,
        z (m) and U1 (N).

    Returns
    -------
    Path
        ``path``, written.
    """
    fig = Figure(figsize=(11, 6))
    if attitude:
        panels = [("heading (deg)", lambda r: np.degrees(_yaw(r.states[:, 6:10])), lambda r: np.degrees(r.reference[:, 9])),
                  ("z (m)", lambda r: r.states[:, 2], lambda r: r.reference[:, 2]),
                  ("R (rad/s)", lambda r: r.states[:, 12], None),
                  ("U4 (N·m)", lambda r: r.inputs[:, 3], None)]
    else:
        panels = [(f"{a} (m)", (lambda j: lambda r: r.states[:, j])(j), (lambda j: lambda r: r.reference[:, j])(j))
                  for j, a in enumerate(AXES)]
        panels.append(("U1 (N)", lambda r: r.inputs[:, 0], None))
    for k, (label, value, reference) in enumerate(panels):
        ax = fig.add_subplot(2, 2, 1 + k)
        if reference is not None:
            ax.plot(runs[0].time_s, reference(runs[0]), "k--", lw=1, label="reference")
        for run, name in zip(runs, labels):
            ax.plot(run.time_s, value(run), lw=1.2, label=name)
        ax.set_ylabel(label)
        ax.set_xlabel("t (s)")
        ax.grid(alpha=0.3)
        if k == 0:
            ax.legend(loc="best", fontsize=8)
    fig.suptitle(title)
    return _save(fig, path)


def _yaw(q: np.ndarray) -> np.ndarray:
    return np.unwrap(np.arctan2(2.0 * (q[:, 0] * q[:, 3] + q[:, 1] * q[:, 2]), 1.0 - 2.0 * (q[:, 2] ** 2 + q[:, 3] ** 2)))


# --- controller comparison -------------------------------------------------------------------------
def _series(run: ComparisonRun, key: str) -> np.ndarray:
    return np.array([np.nan if v is None else v for v in run.series[key]], dtype=float)


def _colours() -> list[str]:
    return matplotlib.rcParams["axes.prop_cycle"].by_key()["color"]


def _colour(i: int) -> str:
    """The ``i``-th run's colour (the property cycle, repeating)."""
    colours = _colours()
    return colours[i % len(colours)]


def _finish(fig: Figure, axes, title: str, legend_axis=None, xlabel: str = "t (s)", suptitle: bool = True) -> None:
    for ax in np.atleast_1d(axes):
        ax.grid(alpha=0.3)
    (legend_axis if legend_axis is not None else np.atleast_1d(axes)[0]).legend(loc="best", fontsize=8)
    np.atleast_1d(axes)[-1].set_xlabel(xlabel)
    if suptitle:
        fig.suptitle(title)
    else:
        np.atleast_1d(axes)[0].set_title(title)


def overlay_position(runs: list[ComparisonRun], path: Path) -> Path:
    """x, y, z (m, inertial) of every run against the reference, one panel per axis.

    Parameters
    ----------
    runs : list of ComparisonRun
        The comparison's runs, one per controller, in legend order (their ``series``, sampled on
        the shared time grid; the reference is taken from the first).
    path : Path
        Where to write the PNG (its folder must exist).

    Returns
    -------
    Path
        ``path``, written.
    """
    fig = Figure(figsize=(9, 7.5))
    axes = fig.subplots(3, 1, sharex=True)
    reference = runs[0]
    for k, axis in enumerate("xyz"):
        axes[k].plot(_series(reference, "t"), _series(reference, f"{axis}_ref"), "k--", lw=1.2, label="reference")
        for i, run in enumerate(runs):
            axes[k].plot(_series(run, "t"), _series(run, axis), color=_colour(i), lw=1.2, label=run.label)
        axes[k].set_ylabel(f"{axis} (m)")
    _finish(fig, axes, "Position")
    return _save(fig, path)


def overlay_path(runs: list[ComparisonRun], path: Path) -> Path:
    """Top view (x, y in m, inertial) of every run and of the reference, equal axes.

    Parameters
    ----------
    runs : list of ComparisonRun
        The comparison's runs, one per controller, in legend order (their ``series``, sampled on
        the shared time grid; the reference is taken from the first).
    path : Path
        Where to write the PNG (its folder must exist).

    Returns
    -------
    Path
        ``path``, written.
    """
    fig = Figure(figsize=(6.5, 6.5))
    ax = fig.subplots()
    ax.plot(_series(runs[0], "x_ref"), _series(runs[0], "y_ref"), "k--", lw=1.2, label="reference")
    for i, run in enumerate(runs):
        ax.plot(_series(run, "x"), _series(run, "y"), color=_colour(i), lw=1.2, label=run.label)
    ax.set_ylabel("y (m)")
    ax.set_aspect("equal", adjustable="datalim")
    _finish(fig, ax, "Path, top view", xlabel="x (m)", suptitle=False)
    return _save(fig, path)


def overlay_error(runs: list[ComparisonRun], path: Path) -> Path:
    """Distance from the reference ``|p - p_ref|`` (m) of every run against time.

    Parameters
    ----------
    runs : list of ComparisonRun
        The comparison's runs, one per controller, in legend order (their ``series``, sampled on
        the shared time grid; the reference is taken from the first).
    path : Path
        Where to write the PNG (its folder must exist).

    Returns
    -------
    Path
        ``path``, written.
    """
    fig = Figure(figsize=(9, 4))
    ax = fig.subplots()
    for i, run in enumerate(runs):
        e = np.sqrt(sum((_series(run, a) - _series(run, f"{a}_ref")) ** 2 for a in "xyz"))
        ax.plot(_series(run, "t"), e, color=_colour(i), lw=1.2, label=run.label)
    ax.set_ylabel("|p - p_ref| (m)")
    _finish(fig, ax, "Tracking error", suptitle=False)
    return _save(fig, path)


def overlay_attitude(runs: list[ComparisonRun], path: Path) -> Path:
    """Roll, pitch and yaw (Z-Y-X angles, deg) of every run, with the reference yaw.

    Parameters
    ----------
    runs : list of ComparisonRun
        The comparison's runs, one per controller, in legend order (their ``series``, sampled on
        the shared time grid; the reference is taken from the first).
    path : Path
        Where to write the PNG (its folder must exist).

    Returns
    -------
    Path
        ``path``, written.
    """
    fig = Figure(figsize=(9, 7.5))
    axes = fig.subplots(3, 1, sharex=True)
    for i, run in enumerate(runs):
        q = np.column_stack([_series(run, c) for c in ("q0", "q1", "q2", "q3")])
        yaw, pitch, roll = quaternion.to_euler_zyx(q)
        for k, (name, values) in enumerate((("roll", roll), ("pitch", pitch), ("yaw", yaw))):
            axes[k].plot(_series(run, "t"), np.degrees(values), color=_colour(i), lw=1.2, label=run.label)
            axes[k].set_ylabel(f"{name} (deg)")
    axes[2].plot(_series(runs[0], "t"), np.degrees(_series(runs[0], "yaw_ref")), "k--", lw=1.0, label="reference")
    _finish(fig, axes, "Attitude (Z-Y-X angles)")
    return _save(fig, path)


def overlay_inputs(runs: list[ComparisonRun], path: Path) -> Path:
    """Commanded U1 (N) and U2..U4 (N·m) of every run, one panel each.

    Parameters
    ----------
    runs : list of ComparisonRun
        The comparison's runs, one per controller, in legend order (their ``series``, sampled on
        the shared time grid; the reference is taken from the first).
    path : Path
        Where to write the PNG (its folder must exist).

    Returns
    -------
    Path
        ``path``, written.
    """
    fig = Figure(figsize=(9, 9))
    axes = fig.subplots(4, 1, sharex=True)
    for i, run in enumerate(runs):
        for k, (name, unit) in enumerate((("u1", "N"), ("u2", "N·m"), ("u3", "N·m"), ("u4", "N·m"))):
            axes[k].plot(_series(run, "t"), _series(run, name), color=_colour(i), lw=1.0, label=run.label)
            axes[k].set_ylabel(f"U{k + 1} ({unit})")
    _finish(fig, axes, "Commanded inputs")
    return _save(fig, path)


def overlay_rotor_speeds(runs: list[ComparisonRun], path: Path) -> Path:
    """The fastest rotor's speed (rad/s) of every run against time.

    Parameters
    ----------
    runs : list of ComparisonRun
        The comparison's runs, one per controller, in legend order (their ``series``, sampled on
        the shared time grid; the reference is taken from the first).
    path : Path
        Where to write the PNG (its folder must exist).

    Returns
    -------
    Path
        ``path``, written.
    """
    fig = Figure(figsize=(9, 4))
    ax = fig.subplots()
    for i, run in enumerate(runs):
        speeds = np.column_stack([_series(run, f"omega{k}") for k in range(1, 5)])
        fastest = np.where(np.isnan(speeds), -np.inf, speeds).max(axis=1)
        fastest[~np.isfinite(fastest)] = np.nan
        ax.plot(_series(run, "t"), fastest, color=_colour(i), lw=1.0, label=run.label)
    ax.set_ylabel("fastest rotor (rad/s)")
    _finish(fig, ax, "Rotor speed", suptitle=False)
    return _save(fig, path)


OVERLAYS = {"position.png": overlay_position, "path_xy.png": overlay_path, "error.png": overlay_error,
            "attitude.png": overlay_attitude, "inputs.png": overlay_inputs, "rotor_speeds.png": overlay_rotor_speeds}


def write_overlay_plots(result: ComparisonResult, directory: str | Path) -> list[Path]:
    """Write overlay plots (PNG) of every controller's run of a comparison into ``directory``.

    Files: ``position.png`` (x, y, z against the reference), ``path_xy.png`` (top view),
    ``error.png`` (|p - p_ref|), ``attitude.png`` (roll, pitch, yaw), ``inputs.png`` (U1..U4),
    ``rotor_speeds.png`` (the fastest rotor).

    Parameters
    ----------
    result : ComparisonResult
        A controller comparison (:mod:`sim_core.compare`).
    directory : str or Path
        Folder to write into (created if missing; existing files of those names are replaced).

    Returns
    -------
    list of Path
        The files written (none for a comparison without runs).
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    if not result.runs:
        return []
    return [draw(result.runs, directory / name) for name, draw in OVERLAYS.items()]
