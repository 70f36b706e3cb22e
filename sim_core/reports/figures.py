"""Figures in the form of the paper's Figs. 4–7 (matplotlib, object API: no global pyplot state)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from sim_core.simulate import RunResult

AXES = ("x", "y", "z")


def _save(fig: Figure, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path


def tracking_figure(run: RunResult, title: str, path: Path) -> Path:
    """Position and velocity against the reference, per axis (paper Figs. 4 and 6)."""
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
    """Quaternion, body rates, inputs U with their limits and rotor speeds (paper Figs. 5 and 7)."""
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
    """Several controllers on one scenario: position per axis (or yaw and U4) and U1."""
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
