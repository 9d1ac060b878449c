"""Planners by name: ``plan_x(distribution_or_region, start_xy, rng, **params) -> waypoints (m, d)``, world
frame."""
from __future__ import annotations

from .baselines import plan_random_walk, plan_spiral
from .ergodic import plan_ergodic
from .tsp import plan_tshix

#: the search methods, in the order the benchmarks report them
METHODS = ("tshix", "ergodic", "spiral", "random")
#: the planner of each method
PLANNERS = {"tshix": plan_tshix, "ergodic": plan_ergodic, "spiral": plan_spiral, "random": plan_random_walk}


def plan(method, distribution_or_region, start_xy, rng, **params):
    """Dispatch to a planner by name.

    Parameters
    ----------
    method : {"tshix", "ergodic", "spiral", "random"}
    distribution_or_region : SearchDistribution or SearchRegion
        Search frame.
    start_xy : array, shape (d,)
        World start (x, y[, yaw]).
    rng : numpy.random.Generator
    **params
        Forwarded to the planner (see each ``plan_*``).

    Returns
    -------
    waypoints : array, shape (m, d)
        World frame; time them with :func:`~lmc_learning.search.time_parametrize` /
        :func:`~lmc_learning.search.sample_path`.
    """
    if method not in PLANNERS:
        raise ValueError(f"unknown search method {method!r}; expected one of {METHODS}")
    return PLANNERS[method](distribution_or_region, start_xy, rng, **params)
