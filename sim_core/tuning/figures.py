"""The tuning result as a figure: the Pareto front of the first two objectives, coloured by robustness
(matplotlib's object API on the Agg canvas, as :mod:`sim_core.reports.figures`)."""
from __future__ import annotations

from pathlib import Path
from typing import Any

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure


def robustness(point: dict[str, Any], objective: str) -> float:
    """The robustness shown for a point: its worst Monte Carlo member's value of ``objective``.

    Parameters
    ----------
    point : dict
        A trial or front point of a tuning result (its ``spread``).
    objective : str
        An objective name of :data:`~sim_core.tuning.objectives.REPORTED`.

    Returns
    -------
    float
        ``point["spread"][objective]["max"]``, in the objective's unit.
    """
    return float(point["spread"][objective]["max"])


def pareto_figure(result: dict[str, Any], path: str | Path) -> Path:
    """Write the front (first objective against the second; one objective: against trial number).

    Every feasible trial is drawn grey, the front coloured by the worst member's first objective
    (robustness over the Monte Carlo), each front point numbered as in ``result["pareto"]``, and the
    untuned design marked with a star (at trial -1 with one objective). Axes are in the
    objectives' units, reduced by the run's statistic.

    Parameters
    ----------
    result : dict
        A result of :func:`sim_core.tuning.search.tune`.
    path : str or Path
        Where to write the PNG (its folder is created).

    Returns
    -------
    Path
        The PNG written.
    """
    path = Path(path)
    names = [o["name"] for o in result["objectives"]]
    units = {o["name"]: o["unit"] for o in result["objectives"]}
    front = result["pareto"]
    feasible = [t for t in result["trials"] if t["feasible"]]
    default = result["default"]
    fig = Figure(figsize=(7.5, 5.5))
    ax = fig.add_subplot(1, 1, 1)
    x_name = names[0]
    y_name = names[1] if len(names) > 1 else None

    def xy(point: dict[str, Any]) -> tuple[float, float]:
        if y_name is None:
            return float(point.get("trial", -1)), point["objectives"][x_name]
        return point["objectives"][x_name], point["objectives"][y_name]

    if feasible:
        xs, ys = zip(*(xy(t) for t in feasible))
        ax.scatter(xs, ys, s=14, c="0.75", label=f"feasible trials ({len(feasible)})", zorder=1)
    if front:
        xs, ys = zip(*(xy(p) for p in front))
        colours = [robustness(p, x_name) for p in front]
        art = ax.scatter(xs, ys, s=46, c=colours, cmap="viridis", edgecolors="k", linewidths=0.5,
                         label=f"Pareto front ({len(front)})", zorder=3)
        bar = fig.colorbar(art, ax=ax)
        bar.set_label(f"worst member's {x_name} ({units[x_name]})")
        for k, (x, y) in enumerate(zip(xs, ys)):
            ax.annotate(str(k), (x, y), textcoords="offset points", xytext=(4, 4), fontsize=8)
    if default.get("feasible") or default["objectives"].get(x_name) is not None:
        dx, dy = (-1.0, default["objectives"][x_name]) if y_name is None else xy(default)
        ax.scatter([dx], [dy], marker="*", s=220, c="tab:red", edgecolors="k", linewidths=0.6,
                   label="untuned (default) design", zorder=4)
    ax.set_xlabel("trial" if y_name is None else f"{x_name} ({units[x_name]}, {result['statistic']})")
    ax.set_ylabel(f"{(y_name or x_name)} ({units[y_name or x_name]}, {result['statistic']})")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    ax.set_title(f"{result['controller']} tuning: {len(result['trials'])} trials × {result['monte_carlo']['runs']} "
                 f"plants, {result['sampler']}, seed {result['seed']}", fontsize=10)
    FigureCanvasAgg(fig)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    return path
