"""Satellite emulation (docs/DESIGN.md §11–§13): relative orbital motion, maneuvers, dynamic-similarity mapping.

Modules
-------
relative_motion
    Clohessy–Wiltshire equations in LVLH (closed-form state transition, numerical propagation with
    thrust) and full two-body propagation for checking them.
maneuvers
    The five maneuver presets, their kinematics and the satellite's required thrust.
presets
    Satellite presets (1U, 3U, 6U CubeSats, a 100 kg-class small satellite) with their sources.
specification
    ``SatelliteSpec``, ``LabSpec`` and ``MappingRequest`` (importable without the scenario schema).
mapping
    ``map_satellite(request) -> MappingResult``: length and time scales, scaled trajectory, limits.
emulation
    ``emulation_scenario`` and the map-back of a flown track to LVLH.

This package imports nothing from the web layer. It deliberately imports nothing here either:
:mod:`sim_core.trajectories` imports :mod:`sim_core.satellite.specification` while the scenario
schema is still being built, so the package must stay cheap and free of import cycles.
"""
