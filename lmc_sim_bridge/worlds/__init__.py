"""Task worlds as data: primitive static bodies, friction, tool, task geometry, start region, success test.

A world is a :class:`WorldSpec` value; a new world is a builder, a small function of its parameters (so that
``get_world("valley", mu=0.4)`` rebuilds it), in the module of its family, listed in :data:`BUILDERS`.
Nothing here imports pybullet: :mod:`lmc_sim_bridge.physics` turns a spec into bodies.

One module per family of worlds, each holding the geometry, start region and success test of its worlds:

- :mod:`~lmc_sim_bridge.worlds.basic`: ``free`` (no bodies) and ``table``;
- :mod:`~lmc_sim_bridge.worlds.plates`: sloped plates, ``valley``, ``valley_slide``, ``funnel``;
- :mod:`~lmc_sim_bridge.worlds.bores`: chamfered round bores, ``peg_hole``, ``coupler``;
- :mod:`~lmc_sim_bridge.worlds.search`: the blindfolded-search worlds, ``peg_hole_search``, ``plug_socket``;
- :mod:`~lmc_sim_bridge.worlds.dual_arm`: two arms, ``dual_arm`` (a peg on one, a bore on the other);
- :mod:`~lmc_sim_bridge.worlds.floating`: ``floating_funnel`` (the funnel as a free body on a table);
- :mod:`~lmc_sim_bridge.worlds.thesis`: ``hose_coupler`` and ``table_edge`` (compliance at the wrist);
- :mod:`~lmc_sim_bridge.worlds.base`: the spec dataclasses and the pieces the families share;
- :mod:`~lmc_sim_bridge.worlds.catalog`: :data:`BUILDERS`, :data:`WORLDS`, :func:`get_world`.

Frames and units: world frame (z up, the robot base at the origin), metres, radians, quaternions in
(x, y, z, w) order (PyBullet and ROS order). The tool points along its own +z; ``TOOL_DOWN`` points it
along world -z.
"""
from lmc_sim_bridge.worlds.base import (DIR_KEYS, DIR_LIST_KEYS, POINT_KEYS, SQRT1_2, SUCCESS_TESTS, TASK_X,
                                        TOOL_DOWN, Body, StartRegion, ToolSpec, WorldSpec, arm_options,
                                        goal_test, perturbed)
from lmc_sim_bridge.worlds.basic import make_free, make_table
from lmc_sim_bridge.worlds.bores import LugToolSpec, make_coupler, make_peg_hole
from lmc_sim_bridge.worlds.catalog import BUILDERS, WORLDS, get_world
from lmc_sim_bridge.worlds.plates import make_funnel, make_valley, make_valley_slide
from lmc_sim_bridge.worlds.search import (PLUG_YAW_STD, SEARCH_OFFSET_CORR, SEARCH_OFFSET_MAX_SIGMA,
                                          SEARCH_OFFSET_STD, SEARCH_PRIORS, KeyedPegSpec, check_prior,
                                          draw_plug_offset, search_offset_mean,
                                          draw_search_offset, make_peg_hole_search, make_plug_socket,
                                          search_offset_cov)

__all__ = [
    "BUILDERS", "Body", "arm_options", "DIR_KEYS", "DIR_LIST_KEYS", "KeyedPegSpec", "LugToolSpec", "PLUG_YAW_STD",
    "POINT_KEYS", "SEARCH_OFFSET_CORR", "SEARCH_OFFSET_MAX_SIGMA", "SEARCH_OFFSET_STD", "SEARCH_PRIORS", "SQRT1_2",
    "check_prior", "search_offset_mean",
    "SUCCESS_TESTS", "StartRegion", "TASK_X", "TOOL_DOWN", "ToolSpec", "WORLDS", "WorldSpec",
    "draw_plug_offset", "draw_search_offset", "get_world", "goal_test", "make_coupler", "make_free",
    "make_funnel", "make_peg_hole", "make_peg_hole_search", "make_plug_socket", "make_table", "make_valley",
    "make_valley_slide", "perturbed", "search_offset_cov",
]
