"""Reproduction of the paper's §5: LQR against integral LQR on one vehicle with a mass mismatch.

Three scenarios, each flown by both controllers with the plant ``mass_scale`` times heavier than
the nominal OS4 the controllers are designed for (feed-forward off, as in the paper). Integral
LQR is the paper's (height integral only, ``integral_axes`` ``["z"]``); the variant with x, y, z
and yaw integrals flies every scenario too and is reported in its own column and section:

- ``step``: a position step from (0, 0, 0) to (1, 1, 1) m — steady-state error as % of the step
  (the paper's "25 % in z"), overshoot, settling, U1 and rotor saturation;
- ``tracking``: a climbing circle (helix) — the paper's Figs. 4–7 (p, v tracking and q, ω, U, Ω),
  phase lag; an LQR with reference feed-forward flies it too, for context;
- ``attitude_step``: a 30° step of the heading quaternion (the paper's "step quaternion input").

The paper's fuzzy claim (less phase error than the LQR at about the same energy) is judged on the
tracking case by :func:`evaluate_fuzzy_claim`: LQR and fuzzy in a fair comparison
(:func:`sim_core.compare.compare_controllers`), both without reference feed-forward and both with
it, energy also given above hover power × time.

:func:`reproduce_paper` writes ``report.md``, PNG figures, ``metrics.json`` and ``fuzzy_claim.json``. Every number in the report is
measured from these runs; the comparison with the paper's statements is worded from them.
"""
from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from sim_core.compare import ComparisonResult, ComparisonRow, compare_controllers
from sim_core.controllers.base import default_input_limits
from sim_core.controllers.bryson import PAPER_INPUT_LIMITS
from sim_core.errors import ParameterError
from sim_core.reports import figures
from sim_core.scenario import Scenario
from sim_core.simulate import BatchResult, RunResult, simulate_batch
from sim_core.vehicle import GRAVITY_M_S2

AXES = ("x", "y", "z")
LABELS = {"lqr": "LQR", "integral_lqr": "integral LQR", "integral_lqr_all_axes": "integral LQR, all axes",
          "lqr_feedforward": "LQR + feed-forward"}
PAPER_INTEGRAL_AXES = ("z",)                      # the paper's ILQR integrates ζ11 (z) only
ALL_INTEGRAL_AXES = ("x", "y", "z", "yaw")        # the variant reported separately
FULL_DURATIONS_S = {"step": 20.0, "tracking": 40.0, "attitude_step": 10.0}
QUICK_DURATIONS_S = {"step": 6.0, "tracking": 20.0, "attitude_step": 3.0}
ALL_AXES_FIGURE = "integral_lqr_all_axes_tracking.png"
FUZZY_CLAIM_CONTROLLERS = ("lqr", "fuzzy")
FUZZY_CLAIM_CASES = {"feedforward_off": False, "feedforward_on": True}   # the shared feed-forward switches
FUZZY_CLAIM_FIGURES = {"feedforward_off": "fuzzy_claim_feedforward_off.png",
                       "feedforward_on": "fuzzy_claim_feedforward_on.png"}
PHASE_MARGIN_DEG = 1.0          # a smaller difference in phase lag counts as "the same phase"
ENERGY_MARGIN_PERCENT = 1.0     # a smaller difference in total energy counts as "about the same energy"
HELIX = {"type": "helix", "center_m": [0.0, 0.0, 1.0], "radius_m": 1.0, "period_s": 10.0, "climb_rate_m_s": 0.05}


@dataclasses.dataclass
class ReproductionResult:
    """What :func:`reproduce_paper` wrote and measured.

    Attributes
    ----------
    report_path : Path
    figure_paths : list of Path
    metrics : dict
        ``{case: {controller: metrics}}``.
    batches : dict
        ``{case: BatchResult}`` (members in the order of ``controllers``).
    controllers : dict
        ``{case: [controller labels]}``.
    fuzzy_claim : dict
        The fuzzy claim's evaluation (:func:`evaluate_fuzzy_claim`), as written to ``fuzzy_claim.json``.
    comparisons : dict
        ``{"feedforward_off" | "feedforward_on": ComparisonResult}`` it was measured from.
    """

    report_path: Path
    figure_paths: list[Path]
    metrics: dict[str, dict[str, dict[str, Any]]]
    batches: dict[str, BatchResult]
    controllers: dict[str, list[str]]
    fuzzy_claim: dict[str, Any]
    comparisons: dict[str, ComparisonResult]

    def summary(self) -> dict[str, Any]:
        """JSON-ready summary (paths, metrics and the fuzzy claim)."""
        return {"report": str(self.report_path), "figures": [str(p) for p in self.figure_paths],
                "metrics": self.metrics, "fuzzy_claim": self.fuzzy_claim}


def paper_cases(mass_scale: float = 1.2, quick: bool = False) -> dict[str, list[tuple[str, Scenario]]]:
    """The scenarios of the reproduction: ``{case: [(controller label, scenario), …]}``.

    Three cases on the OS4 with its plant's mass scaled (the controllers keep the nominal design):
    ``step`` (0 -> (1, 1, 1) m at 1 s), ``tracking`` (the :data:`HELIX`, starting at (1, 0, 1) m)
    and ``attitude_step`` (a 30° heading step at 1 s), each flown by LQR, the paper's integral
    LQR (z integrated), integral LQR on all axes, and for tracking also LQR with velocity and
    acceleration feed-forward.

    Parameters
    ----------
    mass_scale : float
        Flown mass / design mass of the plant (the paper's robustness case is 1.2).
    quick : bool
        Use the short durations of :data:`QUICK_DURATIONS_S` instead of
        :data:`FULL_DURATIONS_S` (s).

    Returns
    -------
    dict of str to list of (str, Scenario)
        Per case, the ``(label, scenario)`` pairs in the order above (labels are keys of
        :data:`LABELS`).

    Raises
    ------
    ParameterError
        If ``mass_scale`` is not a positive number the vehicle can lift.
    """
    if not (isinstance(mass_scale, (int, float)) and math.isfinite(mass_scale) and mass_scale > 0):
        raise ParameterError("mass_scale", f"must be a positive number, got {mass_scale!r}")
    durations = QUICK_DURATIONS_S if quick else FULL_DURATIONS_S
    controllers = {"lqr": {"type": "lqr"},
                   "integral_lqr": {"type": "integral_lqr", "integral_axes": list(PAPER_INTEGRAL_AXES)},
                   "integral_lqr_all_axes": {"type": "integral_lqr", "integral_axes": list(ALL_INTEGRAL_AXES)},
                   "lqr_feedforward": {"type": "lqr", "velocity_feedforward": True, "acceleration_feedforward": True}}
    setups = {
        "step": ({"type": "step", "from_m": [0, 0, 0], "to_m": [1, 1, 1], "at_s": 1.0}, [0, 0, 0],
                 ("lqr", "integral_lqr", "integral_lqr_all_axes")),
        "tracking": (HELIX, [1, 0, 1], ("lqr", "integral_lqr", "integral_lqr_all_axes", "lqr_feedforward")),
        "attitude_step": ({"type": "attitude_step", "position_m": [0, 0, 1], "at_s": 1.0}, [0, 0, 1],
                          ("lqr", "integral_lqr", "integral_lqr_all_axes")),
    }
    out: dict[str, list[tuple[str, Scenario]]] = {}
    for case, (reference, start, labels) in setups.items():
        members = []
        for label in labels:
            try:
                scenario = Scenario(name=f"{case} / {LABELS[label]}", vehicle="os4", plant={"mass_scale": mass_scale},
                                    controller=controllers[label], reference=reference,
                                    initial_state={"position_m": start}, duration_s=durations[case])
                scenario.plant_vehicle  # noqa: B018 (validates the scaled plant)
            except ParameterError as exc:
                raise ParameterError("mass_scale", exc.message) from None
            except ValueError as exc:
                raise ParameterError("mass_scale", str(exc)) from None
            members.append((label, scenario))
        out[case] = members
    return out


def fuzzy_claim_scenario(tracking: Scenario, feedforward: bool) -> Scenario:
    """The tracking case with a scenario controller that sets the shared feed-forward switches.

    :func:`sim_core.compare.compare_controllers` flies every compared controller with the outer-loop
    settings of the scenario's controller (:func:`sim_core.compare.shared_settings`), so an LQR
    with both feed-forward switches at ``feedforward`` makes LQR and fuzzy fly with them alike.

    Parameters
    ----------
    tracking : Scenario
        The tracking case (its controller and name are replaced).
    feedforward : bool
        Velocity and acceleration feed-forward on or off, for every compared controller.

    Returns
    -------
    Scenario
        The validated scenario, named after the switch.
    """
    base = tracking.model_dump(mode="json", exclude={"controller", "name"})
    return Scenario.model_validate({
        **base, "name": f"tracking / feed-forward {'on' if feedforward else 'off'} for every controller",
        "controller": {"type": "lqr", "velocity_feedforward": feedforward, "acceleration_feedforward": feedforward}})


def _claim_row(row: ComparisonRow, hover_energy_j: float) -> dict[str, Any]:
    energy = row.energy_j
    rms = [row.rms_error_m.x, row.rms_error_m.y, row.rms_error_m.z]
    return {
        "settings": row.settings,
        "phase_lag_deg": {"x": row.phase_lag_deg.x, "y": row.phase_lag_deg.y},
        "amplitude_ratio": {"x": row.amplitude_ratio.x, "y": row.amplitude_ratio.y},
        "rms_error_m": {"x": rms[0], "y": rms[1], "z": rms[2]},
        "rms_distance_m": None if None in rms else math.sqrt(sum(v * v for v in rms)),
        "energy_j": energy,
        "excess_energy_j": None if energy is None or row.diverged else energy - hover_energy_j,
        "peak_rotor_speed_rad_s": row.peak_rotor_speed_rad_s,
        "max_attitude_error_deg": row.max_attitude_error_deg,
        "rms_attitude_error_deg": row.rms_attitude_error_deg,
        "diverged": row.diverged,
    }


def _mean_abs(values: dict[str, float | None]) -> float | None:
    items = [abs(v) for v in values.values() if v is not None]
    return sum(items) / len(items) if items else None


def _percent(new: float | None, old: float | None) -> float | None:
    if new is None or old is None or old == 0:
        return None
    return 100.0 * (new - old) / abs(old)


def _claim_findings(rows: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """Fuzzy against LQR in one feed-forward setting: the differences the verdict is worded from."""
    lqr, fuzzy = rows["lqr"], rows["fuzzy"]
    lag_lqr, lag_fuzzy = _mean_abs(lqr["phase_lag_deg"]), _mean_abs(fuzzy["phase_lag_deg"])
    phase_gain = None if lag_lqr is None or lag_fuzzy is None else lag_lqr - lag_fuzzy
    energy_change = _percent(fuzzy["energy_j"], lqr["energy_j"])
    amplitude_error = {k: _mean_abs({a: None if v is None else v - 1.0 for a, v in r["amplitude_ratio"].items()})
                       for k, r in rows.items()}
    return {
        "phase_lag_lqr_deg": lag_lqr, "phase_lag_fuzzy_deg": lag_fuzzy,
        "phase_lag_reduction_deg": phase_gain,
        "less_phase_error": phase_gain is not None and phase_gain > PHASE_MARGIN_DEG,
        "energy_change_percent": energy_change,
        "about_the_same_energy": energy_change is not None and abs(energy_change) < ENERGY_MARGIN_PERCENT,
        "excess_energy_change_percent": _percent(fuzzy["excess_energy_j"], lqr["excess_energy_j"]),
        "peak_rotor_speed_change_percent": _percent(fuzzy["peak_rotor_speed_rad_s"], lqr["peak_rotor_speed_rad_s"]),
        "max_attitude_error_change_percent": _percent(fuzzy["max_attitude_error_deg"], lqr["max_attitude_error_deg"]),
        "rms_distance_change_percent": _percent(fuzzy["rms_distance_m"], lqr["rms_distance_m"]),
        "amplitude_error_change_percent": _percent(amplitude_error["fuzzy"], amplitude_error["lqr"]),
    }


def evaluate_fuzzy_claim(tracking: Scenario) -> tuple[dict[str, Any], dict[str, ComparisonResult]]:
    """The paper's fuzzy claim (less phase error at about the same energy), flown fairly.

    LQR and fuzzy fly the tracking case twice with :func:`sim_core.compare.compare_controllers`:
    both without reference feed-forward and both with it (:func:`fuzzy_claim_scenario`). Energy is
    given in total and above what hovering would take for the same time (``4 d Ω_hover³ × T`` of the
    plant), since carrying the weight dominates the total.

    Parameters
    ----------
    tracking : Scenario
        The tracking case (a periodic reference, so that phase lag is defined).

    Returns
    -------
    claim : dict
        JSON-ready: ``scenario``, ``controllers``, ``hover_power_w``, ``duration_s``,
        ``hover_energy_j``, ``margins``, ``cases: {feedforward_off|feedforward_on: {feedforward,
        title, shared_settings, rows: {lqr|fuzzy: {...}}, findings: {...}}}`` and ``verdict``
        (``"Reproduced"`` when fuzzy has less phase error at about the same energy in both cases,
        ``"Not reproduced"`` when it has less phase error in neither, else ``"Partly reproduced"``).
    comparisons : dict
        ``{case: ComparisonResult}``.
    """
    plant = tracking.plant_vehicle
    hover_power_w = 4.0 * plant.drag_coefficient * plant.hover_rotor_speed_rad_s**3
    hover_energy_j = hover_power_w * tracking.duration_s
    comparisons: dict[str, ComparisonResult] = {}
    cases: dict[str, Any] = {}
    for case, feedforward in FUZZY_CLAIM_CASES.items():
        result = compare_controllers(fuzzy_claim_scenario(tracking, feedforward), FUZZY_CLAIM_CONTROLLERS)
        comparisons[case] = result
        rows = {row.label: _claim_row(row, hover_energy_j) for row in result.rows}
        cases[case] = {"feedforward": feedforward, "title": result.title, "shared_settings": result.shared_settings,
                       "rows": rows, "findings": _claim_findings(rows)}
    findings = [c["findings"] for c in cases.values()]
    less = [f["less_phase_error"] for f in findings]
    same = all(f["about_the_same_energy"] for f in findings)
    verdict = ("Reproduced" if all(less) and same else "Not reproduced" if not any(less) else "Partly reproduced")
    claim = {"scenario": tracking.model_dump(mode="json", exclude={"controller"}), "controllers": list(FUZZY_CLAIM_CONTROLLERS), "hover_power_w": hover_power_w,
             "duration_s": tracking.duration_s, "hover_energy_j": hover_energy_j,
             "margins": {"phase_deg": PHASE_MARGIN_DEG, "energy_percent": ENERGY_MARGIN_PERCENT},
             "cases": cases, "verdict": verdict}
    return claim, comparisons


def reproduce_paper(out_dir: str | Path, mass_scale: float = 1.2, quick: bool = False,
                    record_every: int = 5) -> ReproductionResult:
    """Run the reproduction and write ``report.md``, the figures, ``metrics.json`` and ``fuzzy_claim.json``.

    Parameters
    ----------
    out_dir : path
        Created if missing.
    mass_scale : float
        Plant mass / nominal mass (the paper's parametric uncertainty; default +20 %).
    quick : bool
        Shorter runs (for tests).
    record_every : int
        Physics steps between recorded rows (figures and row-based metrics).

    Returns
    -------
    ReproductionResult
    """
    cases = paper_cases(mass_scale, quick)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    batches: dict[str, BatchResult] = {}
    metrics: dict[str, dict[str, dict[str, Any]]] = {}
    labels: dict[str, list[str]] = {}
    for case, members in cases.items():
        batch = simulate_batch([s for _, s in members], record_every=record_every)
        batches[case] = batch
        labels[case] = [label for label, _ in members]
        metrics[case] = {label: batch[i].metrics for i, label in enumerate(labels[case])}

    def run(case: str, label: str) -> RunResult:
        return batches[case][labels[case].index(label)]

    paths = [
        figures.tracking_figure(run("tracking", "lqr"), "Fig. 4 — LQR: position and velocity tracking (helix, "
                                f"plant mass ×{mass_scale:g})", out / "fig4_lqr_tracking.png"),
        figures.response_figure(run("tracking", "lqr"), "Fig. 5 — LQR: q, ω, U, Ω at trajectory tracking",
                                out / "fig5_lqr_q_omega_u_rotors.png"),
        figures.tracking_figure(run("tracking", "integral_lqr"), "Fig. 6 — integral LQR: position and velocity "
                                f"tracking (helix, plant mass ×{mass_scale:g})", out / "fig6_integral_lqr_tracking.png"),
        figures.response_figure(run("tracking", "integral_lqr"), "Fig. 7 — integral LQR: q, ω, U, Ω at trajectory tracking",
                                out / "fig7_integral_lqr_q_omega_u_rotors.png"),
        figures.tracking_figure(run("tracking", "integral_lqr_all_axes"), "Not in the paper — integral LQR on all axes "
                                f"(x, y, z, yaw integrals): position and velocity tracking (helix, plant mass ×{mass_scale:g})",
                                out / ALL_AXES_FIGURE),
        figures.comparison_figure([run("step", k) for k in labels["step"]], [LABELS[k] for k in labels["step"]],
                                  f"Position step (0,0,0) → (1,1,1) m, plant mass ×{mass_scale:g}",
                                  out / "step_response.png"),
        figures.comparison_figure([run("attitude_step", k) for k in labels["attitude_step"]],
                                  [LABELS[k] for k in labels["attitude_step"]],
                                  "Step of the quaternion reference (heading 0 → 30°)",
                                  out / "attitude_step.png", attitude=True),
    ]
    claim, comparisons = evaluate_fuzzy_claim(cases["tracking"][0][1])
    for case, comparison in comparisons.items():
        feedforward = "on" if FUZZY_CLAIM_CASES[case] else "off"
        paths.append(figures.comparison_figure(
            list(comparison.batch), ["LQR", "fuzzy"], f"Fuzzy claim — helix, plant mass ×{mass_scale:g}, reference "
            f"feed-forward {feedforward} for both", out / FUZZY_CLAIM_FIGURES[case]))
    report = out / "report.md"
    report.write_text(_report(batches, labels, metrics, claim, mass_scale, [p.name for p in paths]))
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2, allow_nan=False, default=float) + "\n")
    (out / "fuzzy_claim.json").write_text(json.dumps(claim, indent=2, allow_nan=False, default=float) + "\n")
    return ReproductionResult(report_path=report, figure_paths=paths, metrics=metrics, batches=batches,
                              controllers=labels, fuzzy_claim=claim, comparisons=comparisons)


# --- the report ---------------------------------------------------------------------------------
def _fmt(value: Any, digits: int = 3) -> str:
    if value is None:
        return "–"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        if not math.isfinite(value):
            return "–"
        if abs(value) >= 1e4:
            return f"{value:.{digits}g}"
        text = f"{value:.{digits}f}"
        return f"{0.0:.{digits}f}" if text.strip("-0.") == "" else text  # no "-0.000"
    return str(value)


ROWS = [
    ("steady-state error x, y, z (m)", lambda m: [m["steady_state_error_m"][a] for a in AXES]),
    ("steady-state error x, y, z (% of step)", lambda m: [m["steady_state_error_percent"][a] for a in AXES]),
    ("overshoot x, y, z (%)", lambda m: [m["overshoot_percent"][a] for a in AXES]),
    ("settling time x, y, z (s, 2 %)", lambda m: [m["settling_time_s"][a] for a in AXES]),
    ("RMS error x, y, z (m)", lambda m: [m["rms_error_m"][a] for a in AXES]),
    ("max error x, y, z (m)", lambda m: [m["max_error_m"][a] for a in AXES]),
    ("phase lag x, y (deg)", lambda m: [m["phase_lag_deg"][a] for a in ("x", "y")]),
    ("amplitude ratio x, y", lambda m: [m["amplitude_ratio"][a] for a in ("x", "y")]),
    ("max attitude error from reference (deg)", lambda m: [m["max_attitude_error_deg"]]),
    ("attitude step: rise (s, 90 %), overshoot (%), settling (s, 2 %)",
     lambda m: [(m.get("attitude_step") or {}).get(k) for k in ("rise_time_s", "overshoot_percent", "settling_time_s")]),
    ("peak rotor speed (rad/s)", lambda m: [m["max_rotor_speed_rad_s"]]),
    ("time with U1 at its limit (s)", lambda m: [(m["input_saturation_time_s"] or {}).get("U1")]),
    ("time with any command clipped (s)", lambda m: [m["saturation_time_s"]]),
    ("energy ∫Σ dΩ³ dt (J)", lambda m: [m["energy_j"]]),
    ("LQR cost ∫ ζ̃ᵀQζ̃ + δUᵀRδU dt", lambda m: [m["lqr_cost"]]),
    ("diverged", lambda m: [m["diverged"]]),
]


def _table(metrics: dict[str, dict[str, Any]], labels: list[str]) -> str:
    lines = ["| metric | " + " | ".join(LABELS[k] for k in labels) + " |",
             "|---|" + "---|" * len(labels)]
    for name, getter in ROWS:
        cells = []
        for k in labels:
            values = getter(metrics[k])
            cells.append(", ".join(_fmt(v) for v in values))
        if all(set(c.replace(", ", "")) <= {"–"} for c in cells):
            continue
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _percent_change(new: float, old: float) -> str:
    return f"{100.0 * (new - old) / old:+.2f} %" if old else "–"


@dataclasses.dataclass(frozen=True)
class _DesignFacts:
    """What the report says about the LQR design and the plant, measured from the step case's LQR run."""

    info: dict[str, Any]
    nominal_mass_kg: float
    plant_mass_kg: float
    height_gain_n_m: float
    predicted_height_offset_m: float
    mass_scale_for_25_percent: float
    slowest_eigenvalue: np.ndarray
    rotor_speed_max_rad_s: float
    plant_hover_speed_rad_s: float
    plant_hover_power_w: float
    vehicle_input_limits: np.ndarray

    @property
    def limits(self) -> dict[str, float]:
        return self.info["input_limits"]


def _design_facts(run: RunResult, step_m: float) -> _DesignFacts:
    info = run.controller.info
    nominal = run.controller.nominal
    plant = run.scenario.plant_vehicle
    k_z = float(np.array(info["gains"])[0, info["state_order"].index("z")])
    eig = np.array(info["closed_loop_eigenvalues"])
    hover_speed = plant.hover_rotor_speed_rad_s
    return _DesignFacts(
        info=info, nominal_mass_kg=nominal.mass_kg, plant_mass_kg=plant.mass_kg, height_gain_n_m=k_z,
        predicted_height_offset_m=-(plant.mass_kg - nominal.mass_kg) * GRAVITY_M_S2 / k_z,
        mass_scale_for_25_percent=1.0 + 0.25 * abs(step_m) * k_z / (GRAVITY_M_S2 * nominal.mass_kg),
        slowest_eigenvalue=eig[np.argmax(eig[:, 0])], rotor_speed_max_rad_s=plant.rotor_speed_max_rad_s,
        plant_hover_speed_rad_s=hover_speed, plant_hover_power_w=4.0 * plant.drag_coefficient * hover_speed**3,
        vehicle_input_limits=default_input_limits(nominal))


def _worst_axis(m: dict[str, Any]) -> str:
    errors = {a: abs(m["steady_state_error_m"][a] or 0.0) for a in AXES}
    return max(errors, key=errors.get)


def _saturation_time(m: dict[str, Any], name: str) -> float:
    """Time (s) input ``name`` (``"U1"``…) spent at its limit."""
    return (m["input_saturation_time_s"] or {}).get(name) or 0.0


def _steady_state_z_percent(metrics: dict[str, dict[str, dict[str, Any]]], label: str) -> float | None:
    return metrics["step"][label]["steady_state_error_percent"]["z"]


def _report(batches: dict[str, BatchResult], labels: dict[str, list[str]], metrics: dict[str, dict[str, dict[str, Any]]],
            claim: dict[str, Any], mass_scale: float, figure_names: list[str]) -> str:
    """The Markdown report: set-up, design, the three cases' tables and figures, the paper's statements."""
    step_m = metrics["step"]["lqr"]["commanded_step_m"]["z"] or 1.0
    facts = _design_facts(batches["step"][labels["step"].index("lqr")], step_m)
    sections = [_introduction(facts, mass_scale), _design_section(facts),
                _results_sections(metrics, labels, figure_names), _integral_axes_section(metrics),
                _fuzzy_claim_section(claim), _statements_section(metrics, claim, facts, mass_scale),
                _differences_section(mass_scale)]
    return "\n".join(line for section in sections for line in section)


def _introduction(facts: _DesignFacts, mass_scale: float) -> list[str]:
    return [
        "# Reproduction of the paper's simulation results (§5)",
        "",
        f"Vehicle: OS4 (nominal m = {facts.nominal_mass_kg:g} kg) as the controllers' design model; the flown plant is "
        f"**{mass_scale:g}×** as heavy (m = {facts.plant_mass_kg:.4g} kg). Controllers: LQR with Bryson's rule and "
        "integral LQR (the paper's \"ILQR\", which integrates the height error ζ11 only: `integral_axes` [\"z\"]), "
        "reference feed-forward off as in the paper, tilt limit 30°, rate limit π rad/s. Physics RK4 at 1 kHz, control "
        "at 100 Hz. The integral LQR with integrals of x, y, z and yaw, which is not the paper's configuration, is flown "
        "too and reported in its own column (\"integral LQR, all axes\") and section.",
        "",
    ]


def _design_section(facts: _DesignFacts) -> list[str]:
    info, limits, slowest = facts.info, facts.limits, facts.slowest_eigenvalue
    paper, own = PAPER_INPUT_LIMITS, facts.vehicle_input_limits
    return [
        "## Design",
        "",
        f"- ζ = ({', '.join(info['state_order'])}), linearised about hover (controllability rank "
        f"{info['controllability_rank']} of 12).",
        "- Bryson limits ζmax: " + ", ".join(f"{k} {v:.3g}" for k, v in info["zeta_max"].items())
        + "; Umax: " + ", ".join(f"{k} {v:.3g}" for k, v in info["u_max"].items()) + ".",
        f"- U is clipped to 0 ≤ U1 ≤ {limits['U1_max']:.3g} N, |U2|, |U3| ≤ {limits['U2_max']:.3g} N·m, "
        f"|U4| ≤ {limits['U4_max']:.3g} N·m: per input the tighter of the paper's limits (U1 ≤ {paper[1]:.3g} N, "
        f"|U2|, |U3| ≤ {paper[2]:.3g} N·m, |U4| ≤ {paper[4]:.3g} N·m) and the OS4's own (U1 ≤ {own[1]:.3g} N; "
        f"|U2|, |U3| ≤ {own[2]:.3g} N·m and |U4| ≤ {own[4]:.3g} N·m, the torques its rotors give around hover "
        "without trading away thrust).",
        f"- LQR height gain k_z = {facts.height_gain_n_m:.4g} N/m; slowest closed-loop eigenvalue {slowest[0]:.3g} "
        f"{'±' if slowest[1] else '+'} {abs(slowest[1]):.3g}j 1/s.",
        "",
    ]


def _results_sections(metrics: dict[str, dict[str, dict[str, Any]]], labels: dict[str, list[str]],
                      figure_names: list[str]) -> list[str]:
    tracking_figures = [line for name in figure_names[:4] for line in (f"![{name}]({name})", "")]
    return [
        "## Position step (0, 0, 0) → (1, 1, 1) m", "", _table(metrics["step"], labels["step"]), "",
        "![step](step_response.png)", "",
        "## Trajectory tracking: helix (radius 1 m, 10 s per lap, climbing 0.05 m/s) — Figs. 4–7", "",
        _table(metrics["tracking"], labels["tracking"]), "", *tracking_figures,
        "## Step of the quaternion reference (heading 0 → 30°)", "",
        _table(metrics["attitude_step"], labels["attitude_step"]), "",
        "![attitude step](attitude_step.png)", "",
    ]


def _settling(time_s: float | None) -> str:
    return "longer than the run" if time_s is None else f"{time_s:.2f} s"


def _integral_axes_section(metrics: dict[str, dict[str, dict[str, Any]]]) -> list[str]:
    """What integrating x, y and yaw as well as z changes (the all-axes variant against the paper's)."""
    step_z, step_all = metrics["step"]["integral_lqr"], metrics["step"]["integral_lqr_all_axes"]
    track_z, track_all = metrics["tracking"]["integral_lqr"], metrics["tracking"]["integral_lqr_all_axes"]
    heading_z = metrics["attitude_step"]["integral_lqr"].get("attitude_step") or {}
    heading_all = metrics["attitude_step"]["integral_lqr_all_axes"].get("attitude_step") or {}
    amp_z, amp_all = track_z["amplitude_ratio"]["x"], track_all["amplitude_ratio"]["x"]
    lag_z, lag_all = track_z["phase_lag_deg"]["x"], track_all["phase_lag_deg"]["x"]
    z_only_offset = step_z["steady_state_error_percent"]["z"] or 0.0
    more_overshoot = ((step_all["overshoot_percent"]["x"] or 0.0) > (step_z["overshoot_percent"]["x"] or 0.0) + 1.0
                      and (heading_all.get("overshoot_percent") or 0.0) > (heading_z.get("overshoot_percent") or 0.0) + 1.0)
    circle = ("–" if amp_all is None else
              f"{'larger' if amp_all > 1 else 'smaller'} than the reference by {_fmt(abs(amp_all - 1.0) * 100.0, 1)} %")
    return [
        "## Integral LQR on all axes (not the paper's configuration)",
        "",
        f"The paper's ILQR integrates the height error only; that is the \"integral LQR\" above "
        f"(`{{\"type\": \"integral_lqr\", \"integral_axes\": [\"z\"]}}`). Integrating x, y, z and yaw "
        f"(`{{\"type\": \"integral_lqr\", \"integral_axes\": [\"x\", \"y\", \"z\", \"yaw\"]}}`, the column "
        f"\"integral LQR, all axes\") changes the response: on the 1 m step the x and y overshoot goes from "
        f"{_fmt(step_z['overshoot_percent']['x'], 1)} % / {_fmt(step_z['overshoot_percent']['y'], 1)} % to "
        f"{_fmt(step_all['overshoot_percent']['x'], 1)} % / {_fmt(step_all['overshoot_percent']['y'], 1)} % "
        f"(z {_fmt(step_z['overshoot_percent']['z'], 1)} % → {_fmt(step_all['overshoot_percent']['z'], 1)} %) and the x "
        f"settling time (2 %) from {_settling(step_z['settling_time_s']['x'])} to "
        f"{_settling(step_all['settling_time_s']['x'])}; "
        f"on the helix the amplitude ratio goes from {_fmt(amp_z)} to {_fmt(amp_all)} (x; the flown circle is "
        f"{circle}) and the phase lag from {_fmt(lag_z, 1)}° to {_fmt(lag_all, 1)}° "
        f"({'less' if lag_all is not None and lag_z is not None and abs(lag_all) < abs(lag_z) else 'not less'} lag, "
        f"RMS error x {_fmt(track_z['rms_error_m']['x'])} m → {_fmt(track_all['rms_error_m']['x'])} m); "
        f"on the heading step the overshoot goes from {_fmt(heading_z.get('overshoot_percent'), 1)} % to "
        f"{_fmt(heading_all.get('overshoot_percent'), 1)} %. The z steady-state error on the step is "
        f"{_fmt(step_z['steady_state_error_percent']['z'], 2)} % and {_fmt(step_all['steady_state_error_percent']['z'], 2)} %"
        + (": the height integral alone removes the mass-mismatch offset" if abs(z_only_offset) < 1.0 else "")
        + ("; the horizontal and yaw integrals add overshoot." if more_overshoot else "."),
        "",
        f"![integral LQR, all axes]({ALL_AXES_FIGURE})",
        "",
    ]


CLAIM_ROWS = [
    ("velocity, acceleration feed-forward", lambda r: [_onoff(r["settings"].get("velocity_feedforward")),
                                                      _onoff(r["settings"].get("acceleration_feedforward"))]),
    ("phase lag x, y (deg)", lambda r: [_fmt(r["phase_lag_deg"][a], 2) for a in ("x", "y")]),
    ("amplitude ratio x, y", lambda r: [_fmt(r["amplitude_ratio"][a]) for a in ("x", "y")]),
    ("RMS error x, y, z (m)", lambda r: [_fmt(r["rms_error_m"][a]) for a in AXES]),
    ("energy ∫Σ dΩ³ dt (J)", lambda r: [_fmt(r["energy_j"], 2)]),
    ("energy above hover power × time (J)", lambda r: [_fmt(r["excess_energy_j"], 3)]),
    ("peak rotor speed (rad/s)", lambda r: [_fmt(r["peak_rotor_speed_rad_s"], 1)]),
    ("max, RMS attitude error from reference (deg)", lambda r: [_fmt(r["max_attitude_error_deg"], 2),
                                                                 _fmt(r["rms_attitude_error_deg"], 2)]),
    ("diverged", lambda r: [_fmt(r["diverged"])]),
]
# (figure, findings key) — lower is better for every one; a change within ±CHANGE_MARGIN_PERCENT is "about equal"
CLAIM_FIGURES = [("excess energy", "excess_energy_change_percent"),
                 ("peak rotor speed", "peak_rotor_speed_change_percent"),
                 ("largest attitude error", "max_attitude_error_change_percent"),
                 ("RMS distance from the reference", "rms_distance_change_percent"),
                 ("amplitude error |A − 1|", "amplitude_error_change_percent")]
CHANGE_MARGIN_PERCENT = 0.5


def _onoff(value: bool | None) -> str:
    return "–" if value is None else ("on" if value else "off")


def _claim_table(claim: dict[str, Any]) -> str:
    columns = [(case, label) for case in FUZZY_CLAIM_CASES for label in FUZZY_CLAIM_CONTROLLERS]
    head = [f"{'LQR' if label == 'lqr' else 'fuzzy'}, feed-forward {_onoff(FUZZY_CLAIM_CASES[case])}"
            for case, label in columns]
    lines = ["| metric | " + " | ".join(head) + " |", "|---|" + "---|" * len(columns)]
    for name, getter in CLAIM_ROWS:
        cells = [", ".join(getter(claim["cases"][case]["rows"][label])) for case, label in columns]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _signed(value: float | None, digits: int = 1) -> str:
    if value is None:
        return "–"
    return f"{0.0:.{digits}f} %" if round(value, digits) == 0 else f"{value:+.{digits}f} %"


def _and(items: list[str]) -> str:
    return items[0] if len(items) == 1 else ", ".join(items[:-1]) + " and " + items[-1]


def _fuzzy_phase_sentence(claim: dict[str, Any]) -> str:
    off, on = (claim["cases"][c]["findings"] for c in FUZZY_CLAIM_CASES)
    margin = claim["margins"]["phase_deg"]
    reductions = [f["phase_lag_reduction_deg"] for f in (off, on)]
    if None in reductions:
        return "The phase lag is not defined on this reference, so the claim cannot be judged."
    described = [f"{abs(r):.2f}° {'less' if r > 0 else 'more'}" for r in reductions]
    sentence = (f"The fuzzy controller lags {described[0]} than the LQR without feed-forward and {described[1]} with it")
    if all(abs(r) < margin for r in reductions):
        sentence += f", the same to within {margin:g}°"
    gain_lqr = off["phase_lag_lqr_deg"] - on["phase_lag_lqr_deg"]
    gain_fuzzy = off["phase_lag_fuzzy_deg"] - on["phase_lag_fuzzy_deg"]
    sentence += (f"; switching the feed-forward on takes {gain_lqr:.1f}° (LQR) and {gain_fuzzy:.1f}° (fuzzy) off "
                 "the lag")
    if min(gain_lqr, gain_fuzzy) > 5.0 * max(abs(r) for r in reductions):
        sentence += (". The phase error is set by the reference feed-forward, not by the attitude controller: a "
                     "comparison that gives only one of them feed-forward measures the feed-forward")
    return sentence + "."


def _fuzzy_energy_sentence(claim: dict[str, Any]) -> str:
    off, on = (claim["cases"][c]["findings"] for c in FUZZY_CLAIM_CASES)
    same = off["about_the_same_energy"] and on["about_the_same_energy"]
    return (f"Total energy differs by {_signed(off['energy_change_percent'], 3)} (feed-forward off) and "
            f"{_signed(on['energy_change_percent'], 3)} (on), fuzzy against LQR — "
            f"{'about the same' if same else 'not the same'} (margin ±{claim['margins']['energy_percent']:g} %); "
            f"hovering for the same time takes {claim['hover_energy_j']:.1f} J ({claim['hover_power_w']:.2f} W × "
            f"{claim['duration_s']:g} s), so the energy the controllers spend above it differs by "
            f"{_signed(off['excess_energy_change_percent'])} and {_signed(on['excess_energy_change_percent'])}.")


def _fuzzy_difference_sentence(claim: dict[str, Any]) -> str:
    off, on = (claim["cases"][c]["findings"] for c in FUZZY_CLAIM_CASES)
    better, worse, parts = [], [], []
    for name, key in CLAIM_FIGURES:
        changes = (off[key], on[key])
        if None in changes:
            continue
        parts.append(f"{name} {_signed(changes[0])} / {_signed(changes[1])}")
        if all(c < -CHANGE_MARGIN_PERCENT for c in changes):
            better.append(name)
        elif all(c > CHANGE_MARGIN_PERCENT for c in changes):
            worse.append(name)
    sentence = "Fuzzy against LQR, feed-forward off / on: " + "; ".join(parts) + "."
    if better:
        sentence += (" Where the fuzzy controller is better with and without feed-forward (by more than "
                     f"{CHANGE_MARGIN_PERCENT:g} %) is in its {_and(better)}, not in its phase")
    else:
        sentence += (f" No figure here is better by more than {CHANGE_MARGIN_PERCENT:g} % for the fuzzy controller "
                     "with and without feed-forward")
    if worse:
        sentence += f"; it is worse in {_and(worse)}"
    return sentence + "."


def _fuzzy_claim_section(claim: dict[str, Any]) -> list[str]:
    """The fuzzy claim: table of the four runs, what the numbers say, and the two figures."""
    off = claim["cases"]["feedforward_off"]
    shared = ", ".join(f"{k} {_onoff(v) if isinstance(v, bool) else format(v, '.4g')}"
                       for k, v in off["shared_settings"].items()
                       if k not in ("velocity_feedforward", "acceleration_feedforward"))
    return [
        "## Fuzzy attitude control against LQR: \"less phase error at about the same energy\"",
        "",
        "The paper credits its fuzzy controller with less phase error than the LQR at about the same energy. Here "
        "both fly the helix of the tracking case (same plant, start and grid) with the same outer-loop settings, as "
        "`quadsat compare` flies them: once both without reference velocity and acceleration feed-forward and once "
        f"both with it (shared as well: {shared}). The fuzzy controller keeps its own attitude loop, on the LQR's "
        "position loop (`outer_loop: \"lqr\"`).",
        "",
        _claim_table(claim),
        "",
        f"**{claim['verdict']}.** " + " ".join([_fuzzy_phase_sentence(claim), _fuzzy_energy_sentence(claim),
                                                 _fuzzy_difference_sentence(claim)]),
        "",
        *[line for name in FUZZY_CLAIM_FIGURES.values() for line in (f"![{name}]({name})", "")],
    ]


def _statements_section(metrics: dict[str, dict[str, dict[str, Any]]], claim: dict[str, Any], facts: _DesignFacts,
                        mass_scale: float) -> list[str]:
    return ["## Against the paper's statements", "",
            _statement_height_error(metrics, facts, mass_scale),
            _statement_thrust_saturation(metrics, facts),
            _statement_phase_error(metrics),
            _statement_integral_lqr_error(metrics),
            _statement_energy(metrics, facts),
            _statement_integral_lqr_rotors(metrics, facts),
            _statement_bounded(metrics),
            _statement_fuzzy(claim),
            ""]


def _statement_height_error(metrics: dict[str, dict[str, dict[str, Any]]], facts: _DesignFacts, mass_scale: float) -> str:
    lqr = metrics["step"]["lqr"]
    lqr_pct = _steady_state_z_percent(metrics, "lqr")
    return (f"1. **\"The biggest error is 25 % in z\" (LQR).** Here the LQR's largest steady-state error is also in "
            f"{_worst_axis(lqr)}: {_fmt(lqr['steady_state_error_m']['z'])} m on the 1 m step, i.e. "
            f"{_fmt(lqr_pct, 2)} %, where the gain predicts Δz = −Δm g / k_z = {facts.predicted_height_offset_m:.4f} m. "
            f"{'It matches' if abs(lqr_pct - 25.0) < 2.5 else 'It is not 25 %'}: the offset is set by the mass "
            f"mismatch and k_z = U1max / ζmax,z, neither of which the paper states; 25 % would take a plant "
            f"{facts.mass_scale_for_25_percent:.2f}× the nominal mass with these weights (or ζmax,z ≈ "
            f"{25.0 / max(lqr_pct, 1e-9) * facts.info['zeta_max']['z']:.2g} m at ×{mass_scale:g}).")


def _statement_thrust_saturation(metrics: dict[str, dict[str, dict[str, Any]]], facts: _DesignFacts) -> str:
    step, track, att = metrics["step"]["lqr"], metrics["tracking"]["lqr"], metrics["attitude_step"]["lqr"]
    return (f"2. **\"U1 requires its maximum value, the rotors reach 278 rad/s\" (LQR).** On the step the LQR holds U1 at "
            f"{facts.limits['U1_max']:.3g} N for {_fmt(_saturation_time(step, 'U1'), 2)} s while climbing and the rotors peak at "
            f"{step['max_rotor_speed_rad_s']:.1f} rad/s (limit {facts.rotor_speed_max_rad_s:g}). On the helix U1 "
            f"{'also saturates' if _saturation_time(track, 'U1') > 0 else 'never reaches its limit'} and the rotors peak at "
            f"{track['max_rotor_speed_rad_s']:.1f} rad/s: the heavier plant hovers at {facts.plant_hover_speed_rad_s:.1f} rad/s. "
            f"On the heading step U4 sits at its limit for {_fmt(_saturation_time(att, 'U4'), 2)} s and the rotors "
            f"peak at {att['max_rotor_speed_rad_s']:.1f} rad/s (a yaw torque needs one rotor pair well above "
            "hover speed). Saturation is a transient of climbs and turns here, not the steady state the paper "
            "describes.")


def _statement_phase_error(metrics: dict[str, dict[str, dict[str, Any]]]) -> str:
    track = metrics["tracking"]
    lag_lqr = track["lqr"]["phase_lag_deg"]
    lag_integral_lqr = track["integral_lqr"]["phase_lag_deg"]
    lag_feedforward = track["lqr_feedforward"]["phase_lag_deg"]
    return (f"3. **Phase error on the trajectory (LQR).** Reproduced: the LQR lags the helix by "
            f"{_fmt(lag_lqr['x'], 1)}° (x) and {_fmt(lag_lqr['y'], 1)}° (y), because it regulates towards the reference "
            f"position only (the paper's ζ_ref has no velocity); with reference velocity and acceleration feed-forward "
            f"the lag falls to {_fmt(lag_feedforward['x'], 1)}° / {_fmt(lag_feedforward['y'], 1)}°. Integral LQR lags by "
            f"{_fmt(lag_integral_lqr['x'], 1)}° / {_fmt(lag_integral_lqr['y'], 1)}°.")


def _statement_integral_lqr_error(metrics: dict[str, dict[str, dict[str, Any]]]) -> str:
    step, track = metrics["step"], metrics["tracking"]
    lqr_pct = _steady_state_z_percent(metrics, "lqr")
    integral_lqr_pct = _steady_state_z_percent(metrics, "integral_lqr")
    rms_lqr, rms_integral_lqr = track["lqr"]["rms_error_m"], track["integral_lqr"]["rms_error_m"]
    lower = all(rms_integral_lqr[a] <= rms_lqr[a] for a in AXES)
    reproduced = lower and integral_lqr_pct is not None and integral_lqr_pct < lqr_pct
    return (f"4. **\"The error is lower for the ILQR\".** "
            f"{'Reproduced' if reproduced else 'Partly reproduced'}: "
            f"on the step the z steady-state error falls from {_fmt(lqr_pct, 2)} % to {_fmt(integral_lqr_pct, 2)} %; on the "
            f"helix the RMS error goes from {_fmt(rms_lqr['x'])}, {_fmt(rms_lqr['y'])}, {_fmt(rms_lqr['z'])} m to "
            f"{_fmt(rms_integral_lqr['x'])}, {_fmt(rms_integral_lqr['y'])}, {_fmt(rms_integral_lqr['z'])} m (x, y, z). "
            f"The price is overshoot on steps "
            f"({_fmt(step['integral_lqr']['overshoot_percent']['z'], 1)} % in z against "
            f"{_fmt(step['lqr']['overshoot_percent']['z'], 1)} %).")


def _statement_energy(metrics: dict[str, dict[str, dict[str, Any]]], facts: _DesignFacts) -> str:
    energy_lines = []
    cheaper = []
    for case in ("step", "tracking", "attitude_step"):
        e_lqr, e_integral_lqr = metrics[case]["lqr"]["energy_j"], metrics[case]["integral_lqr"]["energy_j"]
        energy_lines.append(f"{case.replace('_', ' ')} {e_lqr:.1f} J vs {e_integral_lqr:.1f} J "
                            f"({_percent_change(e_integral_lqr, e_lqr)})")
        cheaper.append(e_integral_lqr < e_lqr)
    verdict = ("Reproduced" if all(cheaper) else "Not reproduced" if not any(cheaper) else "Mixed")
    return (f"5. **\"… as well as the energy consumption\" (ILQR lower).** {verdict}: LQR vs integral LQR "
            + "; ".join(energy_lines) + f". Shaft energy is dominated by carrying the weight (the plant's hover power "
            f"4 d Ω³ = {facts.plant_hover_power_w:.1f} W), which is the same for both controllers whatever the height error; "
            "the integral action's extra transient effort is what differs. The paper's energy argument rests on its "
            "LQR running U1 and the rotors at their limit, which these runs do not show in steady flight.")


def _statement_integral_lqr_rotors(metrics: dict[str, dict[str, dict[str, Any]]], facts: _DesignFacts) -> str:
    integral_lqr_peak = max(metrics[c]["integral_lqr"]["max_rotor_speed_rad_s"] for c in metrics)
    omega_max = facts.rotor_speed_max_rad_s
    return (f"6. **\"With ILQR the rotors do not reach their maximum\".** "
            f"{'Reproduced' if integral_lqr_peak < omega_max * 0.999 else 'Not reproduced'}: the integral LQR's peak rotor speed "
            f"over the three scenarios is {integral_lqr_peak:.1f} rad/s (limit {omega_max:g}); on the step it saturates U1 for "
            f"{_fmt(_saturation_time(metrics['step']['integral_lqr'], 'U1'), 2)} s, like the LQR.")


def _statement_bounded(metrics: dict[str, dict[str, dict[str, Any]]]) -> str:
    bounded = not any(m["diverged"] for case in metrics.values() for m in case.values())
    worst_attitude_deg = max(m["max_attitude_error_deg"] for case in ("step", "tracking") for m in metrics[case].values())
    return (f"7. **\"All state variables are bounded\".** {'Reproduced' if bounded else 'Not reproduced'}: "
            f"{'no run diverged' if bounded else 'a run diverged (see the tables)'}; attitude stays within "
            f"{worst_attitude_deg:.1f}° of the reference on the position scenarios.")


def _statement_fuzzy(claim: dict[str, Any]) -> str:
    off, on = (claim["cases"][c]["findings"] for c in FUZZY_CLAIM_CASES)
    return (f"8. **\"The fuzzy controller has less phase error at about the same energy\".** {claim['verdict']} "
            f"with both flying the same outer-loop settings: phase lag LQR / fuzzy {_fmt(off['phase_lag_lqr_deg'], 2)}° / "
            f"{_fmt(off['phase_lag_fuzzy_deg'], 2)}° without feed-forward and {_fmt(on['phase_lag_lqr_deg'], 2)}° / "
            f"{_fmt(on['phase_lag_fuzzy_deg'], 2)}° with it, total energy {_signed(off['energy_change_percent'], 3)} / "
            f"{_signed(on['energy_change_percent'], 3)} (see the section on the fuzzy controller).")


def _differences_section(mass_scale: float) -> list[str]:
    return [
        "## How this differs from the paper's set-up",
        "",
        "- The paper does not give its trajectory, its mass mismatch or its ζmax for position and velocity; the "
        f"helix, the step, ×{mass_scale:g} mass and 1 m / 1 m/s are choices made here.",
        "- The LQR runs as an exactly equivalent cascade of its own gains (position → attitude reference → rate "
        "reference → torque) so that the paper's ±30° attitude and ±π rad/s limits can clip the references; near "
        "hover it is the paper's U = −Kζ.",
        "- Linearisation is about hover at the reference's initial heading with the quaternion part of ζ taken "
        "relative to that heading (identical to the paper's q1..q3 at heading 0).",
        "- Energy is shaft energy ∫ Σ d Ω³ dt, with the rotors following their commands without lag; thrust b Ω² "
        "does not depend on the climb rate in this rotor model, so the helix's climb costs no shaft power beyond "
        "hovering and \"energy above hover power × time\" is what the controller's own motion costs.",
        "",
    ]
