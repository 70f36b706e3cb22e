"""Satellite presets with their sources and assumptions.

Masses and outer dimensions come from the CubeSat standards; the inertia of each preset is that of
a uniform-density box of those outer dimensions, ``I_xx = M (b² + c²) / 12`` and so on (a real
satellite with dense parts near its centre has somewhat less). Body axes: ``x`` and ``y`` across,
``z`` along the longest side, so in the default "level" attitude (body x along-track, body z
radial) the long axis points radially, the gravity-gradient-stable orientation.

Thrust and torque limits are *assumptions* of the class of hardware such a satellite carries, not
data of a particular mission; they are stated per preset below so that a user can override them.

Sources
-------
- CubeSat Design Specification (CDS) Rev. 13, The CubeSat Program, Cal Poly SLO, 2014: 1U
  100 × 100 × 113.5 mm at most 1.33 kg; 3U 100 × 100 × 340.5 mm at most 4.00 kg. (Rev. 14.1, 2022,
  raised the limits to 2.00 kg and 6.00 kg; we keep the older, typical-of-flight values.)
- 6U/12U CubeSat Design Specification Rev. 1.0, Cal Poly SLO, 2018: 6U 100 × 226.3 × 366 mm,
  up to 12 kg; we assume 10 kg.
- 100 kg class: an ESPA-class small satellite (EELV Secondary Payload Adapter ports take
  satellites up to about 180 kg within roughly 0.6 × 0.7 × 1.0 m); we assume 100 kg in a
  0.6 × 0.6 × 0.8 m box with a 1 N-class monopropellant hydrazine thruster set (the class of the
  Aerojet Rocketdyne MR-103, ~1 N) and small-satellite reaction wheels.
"""
from __future__ import annotations

from typing import Any


def box_inertia(mass_kg: float, x_m: float, y_m: float, z_m: float) -> list[list[float]]:
    """Inertia tensor (kg·m²) of a uniform box of the given side lengths about its centre.

    Parameters
    ----------
    mass_kg : float
        Mass of the box (kg).
    x_m, y_m, z_m : float
        Side lengths along the body x, y and z axes (m).

    Returns
    -------
    list of list of float
        The diagonal 3×3 tensor ``m/12 · diag(y² + z², x² + z², x² + y²)`` in body axes, as nested
        lists (the JSON form the presets use).
    """
    k = mass_kg / 12.0
    return [[k * (y_m**2 + z_m**2), 0.0, 0.0], [0.0, k * (x_m**2 + z_m**2), 0.0], [0.0, 0.0, k * (x_m**2 + y_m**2)]]


SATELLITE_PRESETS: dict[str, dict[str, Any]] = {
    "cubesat_1u": {
        "mass_kg": 1.33,
        "inertia_kgm2": box_inertia(1.33, 0.100, 0.100, 0.1135),
        # Assumed: a cold-gas or electrospray micro-thruster unit of the mN class.
        "thrust_max_n": (0.005, 0.005, 0.005),
        # Assumed: pico reaction wheels of the 0.1 mN·m class.
        "torque_max_nm": (1e-4, 1e-4, 1e-4),
        # Most CubeSats start from the ISS deployers at about 400 km.
        "altitude_km": 400.0,
    },
    "cubesat_3u": {
        "mass_kg": 4.0,
        "inertia_kgm2": box_inertia(4.0, 0.100, 0.100, 0.3405),
        # Assumed: a 10 mN-class cold-gas propulsion module.
        "thrust_max_n": (0.01, 0.01, 0.01),
        # Assumed: nano reaction wheels of the 1 mN·m class.
        "torque_max_nm": (1e-3, 1e-3, 1e-3),
        "altitude_km": 500.0,
    },
    "cubesat_6u": {
        "mass_kg": 10.0,
        "inertia_kgm2": box_inertia(10.0, 0.2263, 0.100, 0.366),
        # Assumed: a 50 mN-class propulsion module (cold gas or green monopropellant).
        "thrust_max_n": (0.05, 0.05, 0.05),
        # Assumed: reaction wheels of the 5 mN·m class.
        "torque_max_nm": (5e-3, 5e-3, 5e-3),
        "altitude_km": 500.0,
    },
    "smallsat_100kg": {
        "mass_kg": 100.0,
        "inertia_kgm2": box_inertia(100.0, 0.6, 0.6, 0.8),
        # Assumed: 1 N-class hydrazine thrusters, one pair per axis.
        "thrust_max_n": (1.0, 1.0, 1.0),
        # Assumed: small-satellite reaction wheels of the 50 mN·m class.
        "torque_max_nm": (0.05, 0.05, 0.05),
        "altitude_km": 600.0,
    },
}
"""Preset name -> SatelliteSpec field values (SI units; see the module docstring for sources)."""
