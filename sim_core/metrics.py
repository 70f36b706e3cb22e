"""Run metrics (DESIGN §4), computed for every member of a batch at once.

Metrics that need every physics step (RMS and max tracking error, energy, saturation, peak rotor
speed) come from the compiled loop's accumulators; the others from the recorded rows.
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from sim_core.integrate import (A_ENERGY, A_MAX_ATTITUDE_ERROR, A_MAX_ERROR, A_MAX_ROTOR_SPEED,
                                A_SATURATED_STEPS, A_SSE, A_SSE_ATTITUDE, A_STEPS, DIVERGENCE_REASONS)

if TYPE_CHECKING:
    from sim_core.simulate import BatchResult

AXES = ("x", "y", "z")


def _axes(values: np.ndarray) -> dict[str, float]:
    return {axis: float(v) for axis, v in zip(AXES, values)}


def compute_metrics(batch: BatchResult) -> list[dict[str, Any]]:
    """Metrics of each member of ``batch``, as JSON-ready dictionaries.

    Keys include ``rms_error_m`` and ``max_error_m`` (per axis), ``final_error_m``,
    ``max_rotor_speed_rad_s``, ``energy_j`` (shaft, ``∫ Σ d Ω³ dt``), ``saturation_fraction``
    (share of physics steps with a clipped command), ``rms_attitude_error_deg`` and
    ``max_attitude_error_deg`` (against the reference attitude), ``diverged``, ``diverged_at_s``
    and ``divergence_reason``.
    """
    acc = batch.accumulators
    steps = np.maximum(acc[:, A_STEPS], 1.0)
    rms = np.sqrt(acc[:, A_SSE:A_SSE + 3] / steps[:, None])
    out = []
    for i, run in enumerate(batch):
        code = int(batch.status[i, 0])
        states = run.states
        ref = run.reference
        final_error = states[-1, :3] - ref[-1, :3] if len(states) else np.full(3, np.nan)
        m: dict[str, Any] = {
            "rms_error_m": _axes(rms[i]),
            "max_error_m": _axes(acc[i, A_MAX_ERROR:A_MAX_ERROR + 3]),
            "final_error_m": _axes(final_error),
            "max_rotor_speed_rad_s": float(acc[i, A_MAX_ROTOR_SPEED]),
            "energy_j": float(acc[i, A_ENERGY]),
            "saturation_fraction": float(acc[i, A_SATURATED_STEPS] / steps[i]),
            "rms_attitude_error_deg": math.degrees(math.sqrt(acc[i, A_SSE_ATTITUDE] / steps[i])),
            "max_attitude_error_deg": math.degrees(acc[i, A_MAX_ATTITUDE_ERROR]),
            "diverged": code != 0,
            "diverged_at_s": None if code == 0 else float(batch.status[i, 1]),
            "divergence_reason": DIVERGENCE_REASONS.get(code),
            "simulated_s": float(acc[i, A_STEPS] * run.scenario.physics_dt_s),
        }
        # A reference may report metrics of its own (e.g. the satellite emulation's map-back).
        extra = getattr(run.scenario.reference, "extra_metrics", None)
        if extra is not None:
            m.update(extra(run))
        out.append(m)
    return out
