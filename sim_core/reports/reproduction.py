"""Reproduction of the paper's §5: LQR against integral LQR on one vehicle with a mass mismatch.

Three scenarios, each flown by both controllers with the plant ``mass_scale`` times heavier than
the nominal OS4 the controllers are designed for (feed-forward off, as in the paper):

- ``step``: a position step from (0, 0, 0) to (1, 1, 1) m — steady-state error as % of the step
  (the paper's "25 % in z"), overshoot, settling, U1 and rotor saturation;
- ``tracking``: a climbing circle (helix) — the paper's Figs. 4–7 (p, v tracking and q, ω, U, Ω),
  phase lag; an LQR with reference feed-forward flies it too, for context;
- ``attitude_step``: a 30° step of the heading quaternion (the paper's "step quaternion input").

:func:`reproduce_paper` writes ``report.md`` and PNG figures. Every number in the report is
measured from these runs; the comparison with the paper's statements is worded from them.
"""
from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from sim_core.controllers.base import default_input_limits
from sim_core.controllers.bryson import PAPER_INPUT_LIMITS
from sim_core.errors import ParameterError
from sim_core.reports import figures
from sim_core.scenario import Scenario
from sim_core.simulate import BatchResult, RunResult, simulate_batch
from sim_core.vehicle import GRAVITY_M_S2

AXES = ("x", "y", "z")
LABELS = {"lqr": "LQR", "integral_lqr": "integral LQR", "lqr_feedforward": "LQR + feed-forward"}
FULL_DURATIONS_S = {"step": 20.0, "tracking": 40.0, "attitude_step": 10.0}
QUICK_DURATIONS_S = {"step": 6.0, "tracking": 20.0, "attitude_step": 3.0}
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
    """

    report_path: Path
    figure_paths: list[Path]
    metrics: dict[str, dict[str, dict[str, Any]]]
    batches: dict[str, BatchResult]
    controllers: dict[str, list[str]]

    def summary(self) -> dict[str, Any]:
        """JSON-ready summary (paths and metrics)."""
        return {"report": str(self.report_path), "figures": [str(p) for p in self.figure_paths],
                "metrics": self.metrics}


def paper_cases(mass_scale: float = 1.2, quick: bool = False) -> dict[str, list[tuple[str, Scenario]]]:
    """The scenarios of the reproduction: ``{case: [(controller label, scenario), …]}``.

    Raises
    ------
    ParameterError
        If ``mass_scale`` is not a positive number the vehicle can lift.
    """
    if not (isinstance(mass_scale, (int, float)) and math.isfinite(mass_scale) and mass_scale > 0):
        raise ParameterError("mass_scale", f"must be a positive number, got {mass_scale!r}")
    durations = QUICK_DURATIONS_S if quick else FULL_DURATIONS_S
    controllers = {"lqr": {"type": "lqr"}, "integral_lqr": {"type": "integral_lqr"},
                   "lqr_feedforward": {"type": "lqr", "velocity_feedforward": True, "acceleration_feedforward": True}}
    setups = {
        "step": ({"type": "step", "from_m": [0, 0, 0], "to_m": [1, 1, 1], "at_s": 1.0}, [0, 0, 0],
                 ("lqr", "integral_lqr")),
        "tracking": (HELIX, [1, 0, 1], ("lqr", "integral_lqr", "lqr_feedforward")),
        "attitude_step": ({"type": "attitude_step", "position_m": [0, 0, 1], "at_s": 1.0}, [0, 0, 1],
                          ("lqr", "integral_lqr")),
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


def reproduce_paper(out_dir: str | Path, mass_scale: float = 1.2, quick: bool = False,
                    record_every: int = 5) -> ReproductionResult:
    """Run the reproduction and write ``report.md``, the figures and ``metrics.json`` into ``out_dir``.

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
        figures.comparison_figure([run("step", "lqr"), run("step", "integral_lqr")], ["LQR", "integral LQR"],
                                  f"Position step (0,0,0) → (1,1,1) m, plant mass ×{mass_scale:g}",
                                  out / "step_response.png"),
        figures.comparison_figure([run("attitude_step", "lqr"), run("attitude_step", "integral_lqr")],
                                  ["LQR", "integral LQR"], "Step of the quaternion reference (heading 0 → 30°)",
                                  out / "attitude_step.png", attitude=True),
    ]
    report = out / "report.md"
    report.write_text(_report(batches, labels, metrics, mass_scale, [p.name for p in paths]))
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2, allow_nan=False, default=float) + "\n")
    return ReproductionResult(report_path=report, figure_paths=paths, metrics=metrics, batches=batches,
                              controllers=labels)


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
            mass_scale: float, figure_names: list[str]) -> str:
    """The Markdown report: set-up, design, the three cases' tables and figures, the paper's statements."""
    step_m = metrics["step"]["lqr"]["commanded_step_m"]["z"] or 1.0
    facts = _design_facts(batches["step"][labels["step"].index("lqr")], step_m)
    sections = [_introduction(facts, mass_scale), _design_section(facts),
                _results_sections(metrics, labels, figure_names), _statements_section(metrics, facts, mass_scale),
                _differences_section(mass_scale)]
    return "\n".join(line for section in sections for line in section)


def _introduction(facts: _DesignFacts, mass_scale: float) -> list[str]:
    return [
        "# Reproduction of the paper's simulation results (§5)",
        "",
        f"Vehicle: OS4 (nominal m = {facts.nominal_mass_kg:g} kg) as the controllers' design model; the flown plant is "
        f"**{mass_scale:g}×** as heavy (m = {facts.plant_mass_kg:.4g} kg). Controllers: LQR with Bryson's rule and "
        "integral LQR (the paper's \"ILQR\"), reference feed-forward off as in the paper, tilt limit 30°, rate limit "
        "π rad/s. Physics RK4 at 1 kHz, control at 100 Hz.",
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


def _statements_section(metrics: dict[str, dict[str, dict[str, Any]]], facts: _DesignFacts, mass_scale: float) -> list[str]:
    return ["## Against the paper's statements", "",
            _statement_height_error(metrics, facts, mass_scale),
            _statement_thrust_saturation(metrics, facts),
            _statement_phase_error(metrics),
            _statement_integral_lqr_error(metrics),
            _statement_energy(metrics, facts),
            _statement_integral_lqr_rotors(metrics, facts),
            _statement_bounded(metrics),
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
        "- Energy is shaft energy ∫ Σ d Ω³ dt, with the rotors following their commands without lag.",
        "",
    ]
