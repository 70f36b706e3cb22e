"""Satellite emulation (docs/DESIGN.md §11–§13): relative orbital motion, maneuvers, dynamic-similarity mapping.

Modules
-------
relative_motion
    Clohessy–Wiltshire equations in LVLH (closed-form state transition, numerical propagation with
    thrust) and full two-body propagation for checking them.
maneuvers
    The five maneuver presets, their kinematics and the thrust they need (from plain values).
presets
    Satellite presets (1U, 3U, 6U CubeSats, a 100 kg-class small satellite) with their sources.
specification
    ``SatelliteSpec``, ``LabSpec``, the GNC settings and the perturbation (importable without the
    scenario schema).
request
    ``MappingRequest`` (the quadrotor and its plant added, or a formation's members; imports the scenario schema).
similarity
    The similarity map between LVLH and the lab, and where a maneuver (and its twin) sits.
in_the_loop
    The compiled law of the satellite in the loop and its twin, with their layouts.
design
    The design in Python: thrust and heading authority, the GNC's gain, the stability bound, the
    emulation vector.
vehicle_loop
    The quadrotor's acceleration lag from its closed-loop model.
mapping
    ``map_satellite(request) -> MappingResult``: length and time scales, scaled trajectory, limits.
judge
    The twin, the map-back of a flown track and the verdicts.
emulation
    ``emulation_scenario``.
formation
    Formations (docs/DESIGN.md §13.6): several satellites under one similarity map, one quadrotor
    each, flown as one batch; pair metrics and separation.

This package imports nothing from the web layer. It deliberately imports nothing here either:
:mod:`sim_core.trajectories` imports :mod:`sim_core.satellite.specification` while the scenario
schema is still being built, so the package must stay cheap and free of import cycles.
"""
