"""Run metrics (docs/DESIGN.md §10), computed for every member of a batch at once.

Metrics that need every physics step (RMS and max tracking error, energy, saturation, peak rotor
speed) come from the compiled loop's accumulators; the others from the recorded rows.

The recorded-row metrics are computed across members, as arrays with a leading member axis: members
that share what a metric depends on (their valid rows, divergence, the reference's period, the
controller's limits or weights) form a group, computed in blocks of members that bound the memory.
A single run is a batch of one; a member that diverged (fewer valid rows) is usually a group of one.
"""
from __future__ import annotations

import dataclasses
import math
from collections.abc import Hashable, Iterator, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from sim_core import quaternion
from sim_core.integrate import (A_ENERGY, A_MAX_ATTITUDE_ERROR, A_MAX_ERROR, A_MAX_ROTOR_SPEED,
                                A_SATURATED_STEPS, A_SSE, A_SSE_ATTITUDE, A_STEPS, DIVERGENCE_REASONS)

if TYPE_CHECKING:
    from sim_core.simulate import BatchResult

AXES = ("x", "y", "z")
INPUTS = ("U1", "U2", "U3", "U4")
BLOCK_ELEMENTS = 2**15  # members x rows computed at once (temporaries within a core's cache)


def _axes_rows(values: np.ndarray) -> list[dict[str, float]]:
    """``{x, y, z}`` of each row of ``values`` (M, 3), as Python floats."""
    return [dict(zip(AXES, row)) for row in values.tolist()]


def _axes_where(values: np.ndarray, ok: np.ndarray) -> list[dict[str, float | None]]:
    """``{x, y, z}`` of each row of ``values`` (M, 3), None where ``ok`` (M, 3) is False."""
    return [{axis: v if k else None for axis, v, k in zip(AXES, row, row_ok)}
            for row, row_ok in zip(values.tolist(), ok.tolist())]


def _none_axes() -> dict[str, None]:
    return {axis: None for axis in AXES}


def _groups(keys: Sequence[Hashable]) -> dict[Hashable, np.ndarray]:
    """Member indices (int64 arrays, ascending) of each distinct key, in order of first appearance."""
    groups: dict[Hashable, list[int]] = {}
    for i, key in enumerate(keys):
        groups.setdefault(key, []).append(i)
    return {key: np.array(members, dtype=np.int64) for key, members in groups.items()}


def _blocks(members: np.ndarray, rows: int) -> Iterator[np.ndarray]:
    """``members`` in blocks of at most :data:`BLOCK_ELEMENTS` member-rows (at least one member each)."""
    size = max(1, BLOCK_ELEMENTS // max(rows, 1))
    for k in range(0, len(members), size):
        yield members[k:k + size]


def _reference(batch: BatchResult, members: np.ndarray, rows: int, columns: slice) -> np.ndarray:
    """(M or 1, c, rows) reference of ``members`` by column (:func:`_by_axis`): one for all of them
    when the batch shares its reference."""
    return _by_axis(batch.reference, members if batch.reference.shape[0] > 1 else np.zeros(1, dtype=np.int64),
                    rows, columns)


def _by_axis(values: np.ndarray, members: np.ndarray, rows: int, columns: slice) -> np.ndarray:
    """Contiguous (M, c, rows) copy of ``values[members, :rows, columns]`` (N, R, ·), a column per row:
    numpy's loops over a record's few columns, or over strided columns, cost several times those over
    whole contiguous columns (same values)."""
    if len(members) and members[-1] - members[0] + 1 == len(members):   # a range: slice, no gather
        part = values[members[0]:members[-1] + 1, :rows, columns]
    else:
        part = values[members, :rows, columns]
    return np.ascontiguousarray(part.transpose(0, 2, 1))


def _row_mean(values: np.ndarray) -> np.ndarray:
    """Mean along the last axis, summed in row order: what numpy's mean over the rows of one run's
    (rows, 3) array gives, to the last bit (its sum along the contiguous last axis would be pairwise)."""
    return np.cumsum(values, axis=-1)[..., -1] / values.shape[-1]


def _valid_rows(batch: BatchResult) -> np.ndarray:
    """(N,) recorded rows valid per member (``RunResult.valid_rows``: all of them unless it diverged)."""
    rows = np.full(len(batch), len(batch.time_s), dtype=np.int64)
    for i in np.flatnonzero(~np.isnan(batch.status[:, 1])).tolist():
        rows[i] = batch[i].valid_rows
    return rows


def _last_true(mask: np.ndarray) -> np.ndarray:
    """Index of the last True along the last axis of ``mask``, -1 where there is none."""
    n = mask.shape[-1]
    first_from_end = np.argmax(mask[..., ::-1], axis=-1)
    return np.where((first_from_end == 0) & ~mask[..., -1], -1, n - 1 - first_from_end)


def accumulator_metrics(batch: BatchResult) -> list[dict[str, Any]]:
    """The metrics of each member that come from the loop's accumulators and status alone.

    They are accumulated at every physics step (no recorded rows are read), so they are cheap:
    :func:`compute_metrics` reports the same values; this is the part for searches that fly
    thousands of members (``sim_core.tuning``).

    Parameters
    ----------
    batch : BatchResult
        A simulated batch (its ``accumulators``, ``status`` and scenarios' physics step).

    Returns
    -------
    list of dict
        Per member: ``rms_error_m`` and ``max_error_m`` ({x, y, z}, position minus reference,
        inertial, m), ``max_rotor_speed_rad_s``, ``energy_j`` (∫ shaft power dt,
        :func:`sim_core.rigid_body.shaft_power`), ``saturation_fraction`` (share of physics steps
        with a clipped command), ``rms_attitude_error_deg`` and ``max_attitude_error_deg`` (angle
        of ``q_ref* ⊗ q``), ``diverged`` (bool), ``diverged_at_s`` (None unless diverged),
        ``divergence_reason`` (None or a sentence), ``simulated_s`` (physics steps flown × dt) and
        ``saturation_time_s`` (saturated physics steps × dt).
    """
    acc = batch.accumulators
    steps = np.maximum(acc[:, A_STEPS], 1.0)
    dt = np.array([scenario.physics_dt_s for scenario in batch.scenarios])
    columns = zip(
        _axes_rows(np.sqrt(acc[:, A_SSE:A_SSE + 3] / steps[:, None])),
        _axes_rows(acc[:, A_MAX_ERROR:A_MAX_ERROR + 3]),
        acc[:, A_MAX_ROTOR_SPEED].tolist(),
        acc[:, A_ENERGY].tolist(),
        (acc[:, A_SATURATED_STEPS] / steps).tolist(),
        np.degrees(np.sqrt(acc[:, A_SSE_ATTITUDE] / steps)).tolist(),
        np.degrees(acc[:, A_MAX_ATTITUDE_ERROR]).tolist(),
        batch.status[:, 0].astype(np.int64).tolist(),
        batch.status[:, 1].tolist(),
        (acc[:, A_STEPS] * dt).tolist(),
        (acc[:, A_SATURATED_STEPS] * dt).tolist(),
    )
    return [{
        "rms_error_m": rms,
        "max_error_m": max_error,
        "max_rotor_speed_rad_s": max_rotor_speed,
        "energy_j": energy,
        "saturation_fraction": saturation_fraction,
        "rms_attitude_error_deg": rms_attitude,
        "max_attitude_error_deg": max_attitude,
        "diverged": code != 0,
        "diverged_at_s": None if code == 0 else diverged_at,
        "divergence_reason": DIVERGENCE_REASONS.get(code),
        "simulated_s": simulated,
        "saturation_time_s": saturation_time,
    } for (rms, max_error, max_rotor_speed, energy, saturation_fraction, rms_attitude, max_attitude, code,
           diverged_at, simulated, saturation_time) in columns]


def compute_metrics(batch: BatchResult) -> list[dict[str, Any]]:
    """Metrics of each member of ``batch``, as JSON-ready dictionaries.

    Keys include ``rms_error_m`` and ``max_error_m`` (per axis), ``final_error_m``,
    ``max_rotor_speed_rad_s``, ``energy_j`` (shaft energy, ``∫ Σ max(0, d Ω³ + T v) dt`` of
    :func:`sim_core.rigid_body.shaft_power`), ``saturation_fraction``
    (share of physics steps with a clipped command), ``rms_attitude_error_deg`` and
    ``max_attitude_error_deg`` (against the reference attitude), ``diverged``, ``diverged_at_s``
    and ``divergence_reason`` (:func:`accumulator_metrics`); and the tracking metrics
    (``steady_state_error_m``, ``overshoot_percent``, ``phase_lag_deg``, … of docs/DESIGN.md §10).

    Parameters
    ----------
    batch : BatchResult
        A simulated batch; the tracking metrics are computed on the rows of
        :func:`metric_rows`.

    Returns
    -------
    list of dict
        Per member, the keys of :func:`accumulator_metrics` plus ``final_error_m`` ({x, y, z}, m,
        at the member's last valid row; NaN without one), the tracking metrics, ``warnings`` (list
        of str, :func:`run_warnings`) and whatever the reference's ``extra_metrics`` adds (e.g.
        ``attitude_step`` or ``emulation``).
    """
    batch = metric_rows(batch)
    rows = _valid_rows(batch)
    # Position error at each member's last valid row (NaN for a member without one).
    last = rows - 1
    members = np.arange(len(batch))
    ref_members = members if batch.reference.shape[0] > 1 else np.zeros_like(members)
    final_error = batch.records[members, last, 0:3] - batch.reference[ref_members, last, 0:3]
    final_error[rows == 0] = np.nan
    out = []
    for i, (base, final, tracking) in enumerate(zip(accumulator_metrics(batch), _axes_rows(final_error),
                                                    _tracking_metrics(batch, rows))):
        m: dict[str, Any] = {"rms_error_m": base.pop("rms_error_m"), "max_error_m": base.pop("max_error_m"),
                             "final_error_m": final, **base}
        m.update(tracking)
        m["warnings"] = run_warnings(batch.scenarios[i])
        # A reference may report metrics of its own (e.g. the satellite emulation's map-back).
        extra = getattr(batch.scenarios[i].reference, "extra_metrics", None)
        if extra is not None:
            m.update(extra(batch[i]))
        out.append(m)
    return out


# --- which rows, and what to warn about (docs/DESIGN.md §10) ---------------------------------------
METRIC_ROWS = 2001   # at most this many rows of a run enter the recorded-row metrics


def metric_record_every(steps: int) -> int:
    """Physics steps between the rows the recorded-row metrics use, for a run of ``steps`` physics steps.

    The smallest divisor of ``steps`` that keeps at most :data:`METRIC_ROWS` rows: the rows are
    evenly spaced and the last is the run's final step. A single run (which records every step)
    and a batch member (which records exactly these rows, :func:`sim_core.uncertainty.member_record_every`)
    so compute their metrics on the same rows.

    Parameters
    ----------
    steps : int
        Physics steps of the run (positive).

    Returns
    -------
    int
        1 for runs of up to ``METRIC_ROWS - 1`` steps.
    """
    steps = int(steps)
    target = max(1, math.ceil(steps / (METRIC_ROWS - 1)))
    best = steps
    for d in range(1, math.isqrt(steps) + 1):
        if steps % d == 0:
            for divisor in (d, steps // d):
                if target <= divisor < best:
                    best = divisor
    return best


def metric_rows(batch: BatchResult) -> BatchResult:
    """``batch`` on the rows of :func:`metric_record_every` (views, no copy).

    Parameters
    ----------
    batch : BatchResult
        A simulated batch (any ``record_every``).

    Returns
    -------
    BatchResult
        ``batch`` itself when its rows are those already, or are not a superset of them (its
        ``record_every`` does not divide the metric step: its metrics are then computed on the rows
        it has); otherwise a copy whose ``time_s``, ``records``, ``reference`` and
        ``satellite_thrust`` are strided views of every ``k``-th row.
    """
    stride = metric_record_every(batch.scenarios[0].steps)
    if stride == batch.record_every or stride % batch.record_every:
        return batch
    k = stride // batch.record_every
    return dataclasses.replace(
        batch, time_s=batch.time_s[::k], records=batch.records[:, ::k], reference=batch.reference[:, ::k],
        satellite_thrust=None if batch.satellite_thrust is None else batch.satellite_thrust[:, ::k],
        record_every=stride)


def run_warnings(scenario: Any) -> list[str]:
    """What a result should say about its scenario: wind or gusts on a vehicle with no aerodynamic
    coefficient (nothing for the air to act through, so the wind does nothing).

    Parameters
    ----------
    scenario : Scenario
        The flown scenario (its disturbances and vehicle).

    Returns
    -------
    list of str
        Sentences, empty when there is nothing to say.
    """
    disturbances = scenario.disturbances
    windy = any(w != 0.0 for w in disturbances.wind_m_s) or disturbances.gust_std_m_s > 0.0
    if windy and not scenario.nominal_vehicle.has_aerodynamics:
        return ["wind or gusts are set but the vehicle has no aerodynamic coefficients (rotor drag, inflow, "
                "body or parasitic drag are all zero): the wind does nothing"]
    return []


# --- tracking metrics (docs/DESIGN.md §10) ------------------------------------------------------------
FINAL_WINDOW_FRACTION = 0.1   # steady state: the mean over the last 10 % of the run
SETTLING_BAND = 0.02          # settled: within 2 % of the step of the final value
MIN_STEP_M = 1e-6             # smaller commanded moves are "no step"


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


def _no_step_metrics() -> dict[str, Any]:
    return {"steady_state_error_m": _none_axes(), "commanded_step_m": _none_axes(),
            "steady_state_error_percent": _none_axes(), "overshoot_percent": _none_axes(),
            "settling_time_s": _none_axes()}


def _step_metrics(t: np.ndarray, p: np.ndarray, p_ref: np.ndarray, diverged: bool,
                  period_s: float | None) -> list[dict[str, Any]]:
    """Steady-state error per axis; overshoot and settling time on axes whose reference ends still.

    ``t`` (n,) times (s) and ``p`` (M, 3, n) positions (m) of M members by axis; ``p_ref``
    (M or 1, 3, n) their reference (one for all of them when shared).
    """
    n = len(t)
    if diverged or n == 0:
        return [_no_step_metrics() for _ in range(len(p))]
    window = max(1, int(math.ceil(FINAL_WINDOW_FRACTION * n)))
    # On a periodic reference the steady-state error is the bias over whole periods, and only on the
    # axes where the reference stands still there: on a moving axis an error that turns with the
    # reference would average away (the mean and radial error, amplitude and phase of
    # _phase_metrics say what it is).
    periodic = _periodic_window(t, period_s)
    final = periodic or window
    steady = _row_mean(p[..., -final:] - p_ref[..., -final:])
    if periodic:
        moving = np.broadcast_to(np.ptp(p_ref[..., -final:], axis=-1) > 1e-12, steady.shape)
        steady_axes = _axes_where(steady, ~moving)
    else:
        steady_axes = _axes_rows(steady)
    if n < 2:
        return [{**_no_step_metrics(), "steady_state_error_m": axes} for axes in steady_axes]
    final_ref = p_ref[..., -1]
    step = final_ref - p[..., 0]
    final_value = _row_mean(p[..., -window:])
    size = np.abs(step)
    still = np.ptp(p_ref[..., -window:], axis=-1) <= 1e-12
    active = still & ~(size < MIN_STEP_M)
    with np.errstate(divide="ignore", invalid="ignore"):
        percent = 100.0 * np.abs(steady) / size
    overshoot = np.zeros_like(step)
    settling = np.zeros_like(step)
    settled = np.zeros(step.shape, dtype=bool)
    # The (member, axis) pairs with a step, as the rows of (k, n) arrays.
    members, axes = np.nonzero(active)
    if len(members):
        p_rows = p.reshape(-1, n) if len(members) == active.size else p[members, axes]
        size_rows = size[members, axes]
        deviation = p_rows - final_value[members, axes][:, None]
        # max of (p - final) sign(step): rounding is monotonic and symmetric, so this is the same.
        beyond = np.where(step[members, axes] > 0.0, deviation.max(axis=1), -deviation.min(axis=1))
        overshoot[members, axes] = 100.0 * np.where(beyond > 0.0, beyond, 0.0) / size_rows
        # Time from the last change of the reference until the response stays in the band (from t[0]
        # if it never changed); once per axis when the members share their reference.
        if len(p_ref) == 1:
            t0 = t[_last_true(np.abs(p_ref[0] - final_ref[0][:, None]) > 1e-12) + 1][axes]
        else:
            t0 = t[_last_true(np.abs(p_ref[members, axes] - final_ref[members, axes][:, None]) > 1e-12) + 1]
        outside = _last_true(np.abs(deviation, out=deviation) > SETTLING_BAND * size_rows[:, None])
        since = t[np.minimum(outside + 1, n - 1)] - t0   # used where it settled before the final window
        settling[members, axes] = np.where(outside < 0, 0.0, np.where(since > 0.0, since, 0.0))
        settled[members, axes] = outside < n - window
    columns = zip(steady_axes, _axes_where(step, active), _axes_where(percent, active),
                  _axes_where(overshoot, active), _axes_where(settling, active & settled))
    return [{"steady_state_error_m": steady_m, "commanded_step_m": step_m, "steady_state_error_percent": percent_m,
             "overshoot_percent": overshoot_m, "settling_time_s": settling_m}
            for steady_m, step_m, percent_m, overshoot_m, settling_m in columns]


def _complex_quotient(ar: np.ndarray, ai: np.ndarray, br: np.ndarray, bi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Real and imaginary parts of ``(ar + i ai) / (br + i bi)``, computed the way Python divides
    complex numbers (Smith's method, CPython's ``_Py_c_quot``), not numpy's way, so that a phase is
    the same to the last bit as one from Python complex numbers."""
    by_real = np.abs(br) >= np.abs(bi)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(by_real, bi / br, br / bi)
        denominator = np.where(by_real, br + bi * ratio, br * ratio + bi)
        real = np.where(by_real, ar + ai * ratio, ar * ratio + ai) / denominator
        imag = np.where(by_real, ai - ar * ratio, ai * ratio - ar) / denominator
    return real, imag


# Bound on |fast - lstsq| of a harmonic coefficient from the basis's pseudo-inverse, in units of
# eps ‖y‖₂ / σ_min(basis) (about twice the largest seen on flown circles, see tests/test_metrics_batch.py).
FIT_ERROR_BOUND = 32.0
FIT_TOLERANCE = 0.5e-12   # relative (absolute near zero) difference from lstsq that a metric may take


def _harmonics(coeffs_ref: np.ndarray, coeffs_resp: np.ndarray) -> dict[str, np.ndarray]:
    """Dominant harmonic of the reference and the response's at it, per axis, from fitted
    coefficients (R or M, 3, 6) and (M, 3, 6), as (M or R, 3) arrays."""
    # Complex amplitude a - i b of a cos + b sin, per harmonic (coefficients 2, 3 and 4, 5).
    abs_ref = np.hypot(coeffs_ref[..., 2::2], coeffs_ref[..., 3::2])
    second = abs_ref[..., 1] > abs_ref[..., 0]   # the first of equals, like argmax
    ref_real = np.where(second, coeffs_ref[..., 4], coeffs_ref[..., 2])
    ref_imag = -np.where(second, coeffs_ref[..., 5], coeffs_ref[..., 3])
    resp_real = np.where(second, coeffs_resp[..., 4], coeffs_resp[..., 2])
    resp_imag = -np.where(second, coeffs_resp[..., 5], coeffs_resp[..., 3])
    abs_c_ref = np.where(second, abs_ref[..., 1], abs_ref[..., 0])
    abs_c_resp = np.hypot(resp_real, resp_imag)
    with np.errstate(divide="ignore", invalid="ignore"):
        lag = np.arctan2(*_complex_quotient(ref_real, ref_imag, resp_real, resp_imag)[::-1])
        ratio = abs_c_resp / abs_c_ref
    return {"abs_ref": abs_ref, "h": second.astype(np.int64), "abs_c_ref": abs_c_ref, "abs_c_resp": abs_c_resp,
            "lag": lag, "ratio": ratio, "fitted": np.broadcast_to(~(abs_c_ref < 1e-6), abs_c_resp.shape)}


def _phase_metrics(t: np.ndarray, p: np.ndarray, p_ref: np.ndarray, period_s: float | None) -> list[dict[str, Any]]:
    """Phase lag of the response behind a periodic reference, per axis, at the reference's dominant
    harmonic (1 or 2 per period), over whole periods after the first (transient) one, fitted
    together with a linear trend (a helix climbs).

    ``t`` (n,) times (s) and ``p`` (M, 3, n) positions (m) of M members by axis; ``p_ref``
    (M or 1, 3, n) their reference (one for all of them when shared).
    """
    samples = _periodic_window(t, period_s)
    if samples is None:
        return [{"phase_lag_deg": _none_axes(), "phase_lag_s": _none_axes(), "amplitude_ratio": _none_axes(),
                 "mean_error_m": None, "mean_radial_error_m": None} for _ in range(len(p))]
    start = len(t) - samples
    tw = t[start:] - t[start]
    w = 2.0 * math.pi / period_s
    # Joint least squares on a trend and the first two harmonics (a separate detrend over few
    # periods would take part of the fundamental with it).
    basis = np.column_stack([np.ones_like(tw), tw, np.cos(w * tw), np.sin(w * tw), np.cos(2 * w * tw),
                             np.sin(2 * w * tw)])
    # Every member at once through the basis's pseudo-inverse: lstsq's solution to rounding (the
    # bound below). Where a metric is that sensitive to rounding (a response lost in it, a lag of
    # a fraction of a degree), the member is fitted again by lstsq, as one run is.
    y_ref, y = p_ref[..., start:], p[..., start:]
    u, sigma, vt = np.linalg.svd(basis, full_matrices=False)
    fit = vt.T @ (1.0 / sigma[:, None] * u.T)   # np.linalg.pinv(basis), full rank
    scale = FIT_ERROR_BOUND * np.finfo(float).eps / sigma[-1]
    coeffs_resp = _fit_rows(y, fit)   # (M, 3, 6)
    err_resp = scale * np.sqrt(np.sum(y**2, axis=-1))
    if len(y_ref) == 1:
        # One reference for all: fitted by lstsq, so that no member's refit can change it.
        coeffs_ref = np.linalg.lstsq(basis, y_ref[0].T, rcond=None)[0].T[None]
        err_ref = np.zeros(y_ref.shape[:2])
    else:
        coeffs_ref = _fit_rows(y_ref, fit)
        err_ref = scale * np.sqrt(np.sum(y_ref**2, axis=-1))
    for refitted in (False, True):
        f = _harmonics(coeffs_ref, coeffs_resp)
        if refitted:
            break
        # Reference rows whose harmonic choice or 1e-6 threshold the rounding could flip.
        unsure_ref = ((np.abs(f["abs_c_ref"] - 1e-6) < err_ref)
                      | ((np.abs(f["abs_ref"][..., 1] - f["abs_ref"][..., 0]) < 2.0 * err_ref)
                         & (f["abs_c_ref"] + err_ref >= 1e-6))).any(axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            rel = err_resp / f["abs_c_resp"] + err_ref / f["abs_c_ref"]
        unsure = f["fitted"] & ((f["abs_c_resp"] < 2.0 * err_resp)
                                | ((rel > FIT_TOLERANCE) & (f["ratio"] * rel > 1e-3 * FIT_TOLERANCE))
                                | ((rel > FIT_TOLERANCE * np.abs(f["lag"])) & (rel > 1e-5 * FIT_TOLERANCE)))
        members = np.flatnonzero(unsure.any(axis=1))
        if len(coeffs_ref) == len(coeffs_resp) and len(coeffs_ref) > 1:   # a reference per member
            unsure_ref |= np.isin(np.arange(len(coeffs_ref)), members)
        # Each member's decision reads only its own rows (and the shared reference's lstsq fit), so
        # the metrics of a member do not depend on the members computed beside it.
        if not unsure_ref.any() and not len(members):
            break
        for rows, coeffs, err, values in ((np.flatnonzero(unsure_ref), coeffs_ref, err_ref, y_ref),
                                          (members, coeffs_resp, err_resp, y)):
            for k in rows.tolist():
                coeffs[k] = np.linalg.lstsq(basis, values[k].T, rcond=None)[0].T
                err[k] = 0.0
    lagging = f["fitted"] & (f["abs_c_resp"] > 0)
    lag_s = f["lag"] / ((f["h"] + 1) * w)
    columns = zip(_axes_where(np.degrees(f["lag"]), lagging),
                  _axes_where(np.broadcast_to(lag_s, f["lag"].shape), lagging), _axes_where(f["ratio"], f["fitted"]))
    # Error magnitude and radial error over the same whole periods: the centre is the reference's
    # mean there (a circle's centre), the radial error the response's distance from it minus the
    # reference's (positive: flown wide).
    centre = _row_mean(y_ref)[..., None]
    distance = np.sqrt(_axis_sum((y - centre) ** 2))
    distance_ref = np.sqrt(_axis_sum((y_ref - centre) ** 2))
    mean_error = _row_mean(np.sqrt(_axis_sum((y - y_ref) ** 2))[:, None])[:, 0]
    radial = _row_mean((distance - distance_ref)[:, None])[:, 0]
    return [{"phase_lag_deg": lag_m, "phase_lag_s": lag_s_m, "amplitude_ratio": ratio_m, "mean_error_m": error_m,
             "mean_radial_error_m": radial_m}
            for (lag_m, lag_s_m, ratio_m), error_m, radial_m in zip(columns, mean_error.tolist(), radial.tolist())]


def _axis_sum(values: np.ndarray) -> np.ndarray:
    """``values[:, 0] + values[:, 1] + values[:, 2]`` of (M, 3, n) values, as (M, n), in that order."""
    return values[:, 0] + values[:, 1] + values[:, 2]


def _fit_rows(values: np.ndarray, fit: np.ndarray) -> np.ndarray:
    """``values @ fit.T`` for (M, 3, n) values and a (6, n) fit, each coefficient summed along its own
    row (numpy's pairwise sum over the contiguous last axis): the same bits for a row whatever the
    other rows, which a matrix product does not promise (its kernels block by the number of rows)."""
    out = np.empty(values.shape[:2] + (fit.shape[0],))
    for k in range(fit.shape[0]):
        out[..., k] = np.add.reduce(values * fit[k], axis=-1)
    return out


def _input_saturation(batch: BatchResult, rows: np.ndarray) -> list[dict[str, float] | None]:
    """Time each input of each member spent at its limit (s), from the recorded commands (rows hold
    until the next); None for controllers that report no ``input_limits`` or fewer than two rows."""
    tol = 1e-9
    thresholds: dict[int, tuple[float, ...] | None] = {}
    keys = []
    for i, controller in enumerate(batch.controllers):
        if id(controller) not in thresholds:
            limits = controller.info.get("input_limits")
            # U1 at or above U1_max, at or below U1_min; |U2..U4| at or above their max.
            thresholds[id(controller)] = None if not limits else (
                limits["U1_max"] * (1 - tol), limits["U1_min"] + tol * limits["U1_max"],
                limits["U2_max"] * (1 - tol), limits["U3_max"] * (1 - tol), limits["U4_max"] * (1 - tol))
        keys.append((thresholds[id(controller)], int(rows[i])))
    out: list[dict[str, float] | None] = [None] * len(batch)
    for (limit, n), members in _groups(keys).items():
        if limit is None or n < 2:
            continue
        dt = np.diff(batch.time_s[:n])
        for block in _blocks(members, n):
            u = _by_axis(batch.inputs, block, n - 1, slice(None))   # (M, 4, n - 1)
            at_limit = ((u[:, 0] >= limit[0]) | (u[:, 0] <= limit[1]), np.abs(u[:, 1]) >= limit[2],
                        np.abs(u[:, 2]) >= limit[3], np.abs(u[:, 3]) >= limit[4])
            times = np.stack([np.where(flag, dt, 0.0).sum(axis=-1) for flag in at_limit], axis=-1)
            for i, values in zip(block.tolist(), times.tolist()):
                out[i] = dict(zip(INPUTS, values))
    return out


def _lqr_costs(batch: BatchResult, rows: np.ndarray, members: np.ndarray) -> list[float | None]:
    """:func:`lqr_cost` of the ``members`` (indices) over their ``rows`` valid rows; None elsewhere."""
    weights: dict[int, tuple | None] = {}
    keys: list[Hashable] = [None] * len(batch)
    for i in members.tolist():
        controller = batch.controllers[i]
        if id(controller) not in weights:
            info = controller.info
            weights[id(controller)] = None if "Q_diag" not in info or "R_diag" not in info else (
                tuple(np.asarray(info["Q_diag"], dtype=float)[:12].tolist()),
                tuple(np.asarray(info["R_diag"], dtype=float).tolist()), controller.nominal.weight_n)
        keys[i] = (weights[id(controller)], int(rows[i]))
    out: list[float | None] = [None] * len(batch)
    for key, group in _groups(keys).items():
        if key is None or key[0] is None:
            continue
        (q_diag, r_diag, weight_n), n = key
        if n < 2:
            for i in group.tolist():
                out[i] = 0.0
            continue
        q_diag, r_diag = np.array(q_diag), np.array(r_diag)
        nominal_u = np.array([weight_n, 0.0, 0.0, 0.0])
        t = batch.time_s[:n]
        for block in _blocks(group, n):
            s = batch.states[block, :n, :13]
            ref = batch.reference[:, :n] if batch.reference.shape[0] == 1 else batch.reference[block, :n]
            e = quaternion.error(s[..., 6:10], ref[..., 11:15])[..., 1:4]
            zeta = np.stack([e[..., 0], s[..., 10], e[..., 1], s[..., 11], e[..., 2], s[..., 12],
                             s[..., 0] - ref[..., 0], s[..., 3] - ref[..., 3], s[..., 1] - ref[..., 1],
                             s[..., 4] - ref[..., 4], s[..., 2] - ref[..., 2], s[..., 5] - ref[..., 5]], axis=-1)
            du = batch.inputs[block, :n] - nominal_u
            # Σ_k w_k x_k² per row, summed along the row (a matrix-vector product's kernels may round a
            # row differently with the number of rows: a member's cost must not depend on its block).
            integrand = np.add.reduce(zeta**2 * q_diag, axis=-1) + np.add.reduce(du**2 * r_diag, axis=-1)
            for i, cost in zip(block.tolist(), np.trapezoid(integrand, t, axis=-1).tolist()):
                out[i] = cost
    return out


def lqr_cost(batch: BatchResult) -> list[float | None]:
    """The LQR cost ``∫ (ζ̃ᵀ Q ζ̃ + δUᵀ R δU) dt`` each member flew, with its controller's own weights.

    Trapezoid over each member's valid recorded rows, with the controller's own Bryson weights
    on the 12 states of ζ (integral states left out, so LQR and integral LQR compare on the same
    terms); ``ζ̃``: attitude (vector part of ``q_ref* ⊗ q``), body rates, position and velocity
    error; ``δU = U - (m_nominal g, 0, 0, 0)``.

    Parameters
    ----------
    batch : BatchResult
        A simulated batch.

    Returns
    -------
    list of float or None
        The cost per member: the integral over time of a dimensionless integrand for Bryson
        weights (so in s); None for controllers without ``Q_diag`` / ``R_diag``.
    """
    return _lqr_costs(batch, _valid_rows(batch), np.arange(len(batch)))


def _tracking_metrics(batch: BatchResult, rows: np.ndarray) -> list[dict[str, Any]]:
    """Tracking metrics of each member of ``batch`` (docs/DESIGN.md §10).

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

    All but the input saturation are None for a member that diverged. ``rows`` (N,): each
    member's valid rows.
    """
    diverged = np.isfinite(batch.status[:, 1])
    # Members on the same rows with the same divergence and period share one computation.
    keys = [(int(n), d, None if d else getattr(scenario.reference, "period_s", None))
            for n, d, scenario in zip(rows.tolist(), diverged.tolist(), batch.scenarios)]
    out: list[dict[str, Any]] = [{} for _ in range(len(batch))]
    for (n, group_diverged, period_s), members in _groups(keys).items():
        t = batch.time_s[:n]
        for block in _blocks(members, n):
            p = _by_axis(batch.states, block, n, slice(0, 3))
            p_ref = _reference(batch, block, n, slice(0, 3))
            step = _step_metrics(t, p, p_ref, group_diverged, period_s)
            phase = _phase_metrics(t, p, p_ref, period_s)
            for i, step_m, phase_m in zip(block.tolist(), step, phase):
                step_m.update(phase_m)
                out[i] = step_m
    saturation = _input_saturation(batch, rows)
    costs = _lqr_costs(batch, rows, np.flatnonzero(~diverged))
    for m, saturation_m, cost in zip(out, saturation, costs):
        m["input_saturation_time_s"] = saturation_m
        m["lqr_cost"] = cost
    return out
