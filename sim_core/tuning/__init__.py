"""Controller tuning: a seeded multi-objective search over controller settings (issue 15).

- :mod:`sim_core.tuning.space`: the building blocks of the search spaces the controller modules
  declare (their registry entries carry them: ``registry.search_space(type)``), the user's fixes and
  ranges, and how a point of the space becomes a complete settings object;
- :mod:`sim_core.tuning.objectives`: objectives and constraints computed from the run metrics of
  :mod:`sim_core.metrics` over a seeded Monte Carlo of the plant;
- :mod:`sim_core.tuning.search`: :class:`~sim_core.tuning.search.TuningSpec` and
  :func:`~sim_core.tuning.search.tune` (optuna's ask/tell, one vectorised batch per generation);
- :mod:`sim_core.tuning.figures`: the Pareto-front figure.

This package file imports nothing, so that the controllers can import :mod:`sim_core.tuning.space`
without pulling in the simulator.
"""
