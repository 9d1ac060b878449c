"""The catalogue of worlds: every builder by name, the default-built specs and :func:`get_world`."""
from __future__ import annotations

import inspect

from lmc_sim_bridge.worlds.base import WorldSpec, perturbed
from lmc_sim_bridge.worlds.basic import make_free, make_table
from lmc_sim_bridge.worlds.bores import make_coupler, make_peg_hole
from lmc_sim_bridge.worlds.dual_arm import make_dual_arm
from lmc_sim_bridge.worlds.floating import make_floating_funnel
from lmc_sim_bridge.worlds.plates import make_funnel, make_valley, make_valley_slide
from lmc_sim_bridge.worlds.search import make_peg_hole_search, make_plug_socket
from lmc_sim_bridge.worlds.thesis import make_hose_coupler, make_table_edge

#: world name -> builder (keyword parameters with defaults); this order is the order worlds are listed in
BUILDERS = {
    "free": make_free,
    "table": make_table,
    "valley": make_valley,
    "funnel": make_funnel,
    "peg_hole": make_peg_hole,
    "valley_slide": make_valley_slide,
    "peg_hole_search": make_peg_hole_search,
    "coupler": make_coupler,
    "plug_socket": make_plug_socket,
    "floating_funnel": make_floating_funnel,
    "hose_coupler": make_hose_coupler,
    "table_edge": make_table_edge,
    "dual_arm": make_dual_arm,
}

#: world name -> the spec built with the default parameters
WORLDS: dict[str, WorldSpec] = {name: build() for name, build in BUILDERS.items()}


def get_world(name, **overrides) -> WorldSpec:
    """The world ``name``, rebuilt with builder parameters ``overrides`` (e.g. ``mu=0.4``).

    ``object_offset=(dx, dy, dyaw)`` among the overrides perturbs the task objects (see :func:`perturbed`).
    Unknown names or parameters raise ValueError listing what exists.
    """
    if isinstance(name, WorldSpec):
        return name
    if name not in BUILDERS:
        raise ValueError(f"unknown world {name!r}; worlds: {', '.join(BUILDERS)}")
    offset = overrides.pop("object_offset", None)
    if overrides:
        allowed = list(inspect.signature(BUILDERS[name]).parameters)
        bad = [k for k in overrides if k not in allowed]
        if bad:
            raise ValueError(f"world {name!r}: unknown parameter(s) {bad}; parameters: {allowed}")
        spec = BUILDERS[name](**overrides)
    else:
        spec = WORLDS[name]
    return perturbed(spec, offset) if offset is not None else spec
