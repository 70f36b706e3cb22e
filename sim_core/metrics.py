"""Run metrics (docs/DESIGN.md §10), computed for every member of a batch at once.

Metrics that need every physics step (RMS and max tracking error, energy, saturation, peak rotor
speed) come from the compiled loop's accumulators; the others from the recorded rows.
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from sim_core import quaternion
from sim_core.integrate import (A_ENERGY, A_MAX_ATTITUDE_ERROR, A_MAX_ERROR, A_MAX_ROTOR_SPEED,
                                A_SATURATED_STEPS, A_SSE, A_SSE_ATTITUDE, A_STEPS, DIVERGENCE_REASONS)

if TYPE_CHECKING:
    from sim_core.simulate import BatchResult

AXES = ("x", "y", "z")


def _axes(values: np.ndarray) -> dict[str, float]:
    return {axis: float(v) for axis, v in zip(AXES, values)}


def accumulator_metrics(batch: BatchResult) -> list[dict[str, Any]]:
    """The metrics of each member that come from the loop's accumulators and status alone (every
    physics step, no recorded rows): ``rms_error_m``, ``max_error_m``, ``max_rotor_speed_rad_s``,
    ``energy_j``, ``saturation_fraction``, ``rms_attitude_error_deg``, ``max_attitude_error_deg``,
    ``diverged``, ``diverged_at_s``, ``divergence_reason``, ``simulated_s``, ``saturation_time_s``.

    :func:`compute_metrics` reports the same values; this is the cheap part, for searches that fly
    thousands of members (``sim_core.tuning``).
    """
    acc = batch.accumulators
    steps = np.maximum(acc[:, A_STEPS], 1.0)
    rms = np.sqrt(acc[:, A_SSE:A_SSE + 3] / steps[:, None])
    out = []
    for i, scenario in enumerate(batch.scenarios):
        code = int(batch.status[i, 0])
        out.append({
            "rms_error_m": _axes(rms[i]),
            "max_error_m": _axes(acc[i, A_MAX_ERROR:A_MAX_ERROR + 3]),
            "max_rotor_speed_rad_s": float(acc[i, A_MAX_ROTOR_SPEED]),
            "energy_j": float(acc[i, A_ENERGY]),
            "saturation_fraction": float(acc[i, A_SATURATED_STEPS] / steps[i]),
            "rms_attitude_error_deg": math.degrees(math.sqrt(acc[i, A_SSE_ATTITUDE] / steps[i])),
            "max_attitude_error_deg": math.degrees(acc[i, A_MAX_ATTITUDE_ERROR]),
            "diverged": code != 0,
            "diverged_at_s": None if code == 0 else float(batch.status[i, 1]),
            "divergence_reason": DIVERGENCE_REASONS.get(code),
            "simulated_s": float(acc[i, A_STEPS] * scenario.physics_dt_s),
            "saturation_time_s": float(acc[i, A_SATURATED_STEPS] * scenario.physics_dt_s),
        })
    return out


def compute_metrics(batch: BatchResult) -> list[dict[str, Any]]:
    """Metrics of each member of ``batch``, as JSON-ready dictionaries.

    Keys include ``rms_error_m`` and ``max_error_m`` (per axis), ``final_error_m``,
    ``max_rotor_speed_rad_s``, ``energy_j`` (shaft, ``∫ Σ d Ω³ dt``), ``saturation_fraction``
    (share of physics steps with a clipped command), ``rms_attitude_error_deg`` and
    ``max_attitude_error_deg`` (against the reference attitude), ``diverged``, ``diverged_at_s``
    and ``divergence_reason`` (:func:`accumulator_metrics`); and the tracking metrics of
    :func:`tracking_metrics`.
    """
    out = []
    for run, base in zip(batch, accumulator_metrics(batch)):
        states = run.states
        ref = run.reference
        final_error = states[-1, :3] - ref[-1, :3] if len(states) else np.full(3, np.nan)
        m: dict[str, Any] = {"rms_error_m": base.pop("rms_error_m"), "max_error_m": base.pop("max_error_m"),
                             "final_error_m": _axes(final_error), **base}
        m.update(tracking_metrics(run))
        # A reference may report metrics of its own (e.g. the satellite emulation's map-back).
        extra = getattr(run.scenario.reference, "extra_metrics", None)
        if extra is not None:
            m.update(extra(run))
        out.append(m)
    return out


# --- tracking metrics (docs/DESIGN.md §10) ------------------------------------------------------------
FINAL_WINDOW_FRACTION = 0.1   # steady state: the mean over the last 10 % of the run
SETTLING_BAND = 0.02          # settled: within 2 % of the step of the final value
MIN_STEP_M = 1e-6             # smaller commanded moves are "no step"


def _none_axes() -> dict[str, None]:
    return {axis: None for axis in AXES}


def _periodic_window(t: np.ndarray, period_s: float | None) -> int | None:
    """Number of final samples spanning whole periods after the first (transient) period, or None."""
    if period_s is None or len(t) < 4:
        return None
    dt = t[1] - t[0]
    periods = int(math.floor((t[-1] - t[0]) / period_s)) - 1
    if periods < 1:
        return None
    samples = int(round(periods * period_s / dt))
    return samples if 8 <= samples <= len(t) else None


def _step_metrics(t: np.ndarray, p: np.ndarray, p_ref: np.ndarray, diverged: bool,
                  period_s: float | None) -> dict[str, Any]:
    """Steady-state error per axis; overshoot and settling time on axes whose reference ends still."""
    n = len(t)
    window = max(1, int(math.ceil(FINAL_WINDOW_FRACTION * n)))
    # On a periodic reference the steady-state error is the bias over whole periods.
    periodic = _periodic_window(t, period_s)
    final = periodic or window
    steady = (p[-final:] - p_ref[-final:]).mean(axis=0) if n else np.full(3, np.nan)
    out: dict[str, Any] = {
        "steady_state_error_m": _axes(steady) if n and not diverged else _none_axes(),
        "commanded_step_m": _none_axes(),
        "steady_state_error_percent": _none_axes(),
        "overshoot_percent": _none_axes(),
        "settling_time_s": _none_axes(),
    }
    if n < 2 or diverged:
        return out
    # Axis by axis on contiguous copies of the columns: the rows are strided records, and numpy's
    # loops over (n, 3) strided views cost several times those over contiguous columns (same values).
    p_axes, p_ref_axes = [p[:, j].copy() for j in range(3)], [p_ref[:, j].copy() for j in range(3)]
    still = [np.ptp(column[-window:]) <= 1e-12 for column in p_ref_axes]
    final_ref = p_ref[-1]
    step = final_ref - p[0]
    final_value = p[-window:].mean(axis=0)
    for j, axis in enumerate(AXES):
        if not still[j] or abs(step[j]) < MIN_STEP_M:
            continue
        size = abs(step[j])
        out["commanded_step_m"][axis] = float(step[j])
        out["steady_state_error_percent"][axis] = float(100.0 * abs(steady[j]) / size)
        beyond = (p_axes[j] - final_value[j]) * np.sign(step[j])
        out["overshoot_percent"][axis] = float(100.0 * max(0.0, beyond.max()) / size)
        # Time from the last change of the reference until the response stays in the band.
        changed = np.nonzero(np.abs(p_ref_axes[j] - final_ref[j]) > 1e-12)[0]
        t0 = t[changed[-1] + 1] if len(changed) else t[0]
        outside = np.nonzero(np.abs(p_axes[j] - final_value[j]) > SETTLING_BAND * size)[0]
        if len(outside) == 0:
            out["settling_time_s"][axis] = 0.0
        elif outside[-1] < n - window:
            out["settling_time_s"][axis] = float(max(0.0, t[outside[-1] + 1] - t0))
    return out


def _phase_metrics(t: np.ndarray, p: np.ndarray, p_ref: np.ndarray, period_s: float | None) -> dict[str, Any]:
    """Phase lag of the response behind a periodic reference, per axis, at the reference's dominant
    harmonic (1 or 2 per period), over whole periods after the first (transient) one, fitted
    together with a linear trend (a helix climbs)."""
    out = {"phase_lag_deg": _none_axes(), "phase_lag_s": _none_axes(), "amplitude_ratio": _none_axes()}
    samples = _periodic_window(t, period_s)
    if samples is None:
        return out
    start = len(t) - samples
    tw = t[start:] - t[start]
    w = 2.0 * math.pi / period_s
    # Joint least squares on a trend and the first two harmonics (a separate detrend over few
    # periods would take part of the fundamental with it).
    basis = np.column_stack([np.ones_like(tw), tw, np.cos(w * tw), np.sin(w * tw), np.cos(2 * w * tw),
                             np.sin(2 * w * tw)])
    coeffs_ref = np.linalg.lstsq(basis, p_ref[start:], rcond=None)[0]
    coeffs_resp = np.linalg.lstsq(basis, p[start:], rcond=None)[0]
    for j, axis in enumerate(AXES):
        # Complex amplitude a - i b of a cos + b sin, per harmonic.
        harmonics_ref = [complex(coeffs_ref[2 + 2 * h, j], -coeffs_ref[3 + 2 * h, j]) for h in range(2)]
        harmonics_resp = [complex(coeffs_resp[2 + 2 * h, j], -coeffs_resp[3 + 2 * h, j]) for h in range(2)]
        h = int(np.argmax(np.abs(harmonics_ref)))
        c_ref, c_resp = harmonics_ref[h], harmonics_resp[h]
        if abs(c_ref) < 1e-6:
            continue
        out["amplitude_ratio"][axis] = float(abs(c_resp) / abs(c_ref))
        if abs(c_resp) > 0:
            lag = float(np.angle(c_ref / c_resp))
            out["phase_lag_deg"][axis] = math.degrees(lag)
            out["phase_lag_s"][axis] = lag / ((h + 1) * w)
    return out


def _input_saturation(t: np.ndarray, u: np.ndarray, info: dict[str, Any]) -> dict[str, Any] | None:
    """Time each input spent at its limit (from the recorded commands; rows hold until the next)."""
    limits = info.get("input_limits")
    if not limits or len(t) < 2:
        return None
    dt = np.diff(t)
    tol = 1e-9
    at_limit = {
        "U1": (u[:-1, 0] >= limits["U1_max"] * (1 - tol)) | (u[:-1, 0] <= limits["U1_min"] + tol * limits["U1_max"]),
        "U2": np.abs(u[:-1, 1]) >= limits["U2_max"] * (1 - tol),
        "U3": np.abs(u[:-1, 2]) >= limits["U3_max"] * (1 - tol),
        "U4": np.abs(u[:-1, 3]) >= limits["U4_max"] * (1 - tol),
    }
    return {name: float(np.sum(dt[flag])) for name, flag in at_limit.items()}


def lqr_cost(run) -> float | None:
    """``∫ (ζ̃ᵀ Q ζ̃ + δUᵀ R δU) dt`` (trapezoid over the recorded rows) with the controller's own
    Bryson weights on the 12 states of ζ (integral states left out, so LQR and integral LQR
    compare on the same terms); ``ζ̃``: attitude (vector part of ``q_ref* ⊗ q``), body rates,
    position and velocity error; ``δU = U - (m_nominal g, 0, 0, 0)``. None for controllers without
    ``Q_diag`` / ``R_diag``."""

    info = run.controller.info
    if "Q_diag" not in info or "R_diag" not in info:
        return None
    t = run.time_s
    if len(t) < 2:
        return 0.0
    q_diag = np.asarray(info["Q_diag"], dtype=float)[:12]
    r_diag = np.asarray(info["R_diag"], dtype=float)
    s = run.states
    ref = run.reference
    e = quaternion.error(s[:, 6:10], ref[:, 11:15])[:, 1:4]
    zeta = np.column_stack([e[:, 0], s[:, 10], e[:, 1], s[:, 11], e[:, 2], s[:, 12],
                            s[:, 0] - ref[:, 0], s[:, 3] - ref[:, 3], s[:, 1] - ref[:, 1], s[:, 4] - ref[:, 4],
                            s[:, 2] - ref[:, 2], s[:, 5] - ref[:, 5]])
    du = run.inputs - np.array([run.controller.nominal.weight_n, 0.0, 0.0, 0.0])
    integrand = zeta**2 @ q_diag + du**2 @ r_diag
    return float(np.trapezoid(integrand, t))


def tracking_metrics(run) -> dict[str, Any]:
    """Tracking metrics of one run (docs/DESIGN.md §10).

    Keys
    ----
    ``steady_state_error_m`` {x, y, z}
        Mean of ``p - p_ref`` over the last 10 % of the run (signed); on periodic references over
        the whole periods after the first.
    ``commanded_step_m``, ``steady_state_error_percent``, ``overshoot_percent``, ``settling_time_s`` {x, y, z}
        Where the reference ends still and asked for a move (``p_ref(end) - p(0)``, at least 1 µm):
        the move, the steady-state error as % of it, the overshoot beyond the final value as % of
        it, and the time from the reference's last change until the response stays within 2 % of
        the move around its final value (None if it never does). None on other axes.
    ``phase_lag_deg``, ``phase_lag_s``, ``amplitude_ratio`` {x, y, z}
        On periodic references (those with ``period_s``): lag of the response behind the reference
        at its dominant harmonic, over whole periods after the first. None otherwise.
    ``input_saturation_time_s`` {U1..U4}
        Time each input sat at its limit, for controllers that report ``input_limits``.
    ``lqr_cost``
        :func:`lqr_cost`, for controllers with ``Q_diag`` and ``R_diag``.
    """
    diverged = bool(np.isfinite(run.batch.status[run.index, 1]))
    t = run.time_s
    states = run.states
    ref = run.reference
    p = states[:, :3]
    p_ref = ref[:, :3]
    period_s = None if diverged else getattr(run.scenario.reference, "period_s", None)
    out = _step_metrics(t, p, p_ref, diverged, period_s)
    out.update(_phase_metrics(t, p, p_ref, period_s))
    out["input_saturation_time_s"] = _input_saturation(t, run.inputs, run.controller.info)
    out["lqr_cost"] = None if diverged else lqr_cost(run)
    return out
