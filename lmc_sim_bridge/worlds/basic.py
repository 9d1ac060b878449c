"""The simple worlds: empty space (``free``) and a flat table (``table``)."""
from __future__ import annotations

import math

from lmc_sim_bridge.worlds.base import (TASK_X, Body, StartRegion, ToolSpec, WorldSpec, dot3, records_params,
                                        sub3, success_test)


@records_params
def make_free(goal=(TASK_X, 0.08, 0.30), mu=0.2):
    """No bodies at all: gravity-compensated motion from the start region toward a goal point."""
    return WorldSpec(
        name="free", bodies=(), mu=mu, tool=ToolSpec(),
        geometry={"kind": "free", "goal_point": tuple(goal), "pivot": tuple(goal)},
        start=StartRegion((TASK_X, -0.05, 0.35), (0.03, 0.03, 0.02)),
        success="TCP within 10 mm of goal_point, settled",
        description="empty space (no contact): free-space motion and F/T zero checks")


@records_params
def make_table(mu=0.2, top_z=0.10, slide=0.06):
    """A table top at ``top_z``; the scenario touches down and slides ``slide`` m along +x."""
    tool = ToolSpec()
    body = Body("box", (0.25, 0.35, 0.05), (TASK_X, 0.0, top_z - 0.05), rgba=(0.55, 0.45, 0.35, 1))
    rest = top_z + tool.radius
    return WorldSpec(
        name="table", bodies=(body,), mu=mu, tool=tool,
        geometry={"kind": "table", "top_z": top_z, "rest_height": rest, "pivot": (TASK_X, 0.0, top_z),
                  "goal_point": (TASK_X + slide, 0.0, rest), "slide": slide,
                  "slide_dir": (1.0, 0.0, 0.0)},
        start=StartRegion((TASK_X - 0.04, 0.0, rest + 0.03), (0.01, 0.03, 0.005)),
        success="TCP (ball centre) resting on the table, at or past goal_point along slide_dir (-5 mm), settled",
        description="flat table: pressing and sliding on a plane")


@success_test("free")
def _near_goal(g, p, tol):
    return math.dist(p, g["goal_point"]) < 0.01


@success_test("table")
def _slid_to_goal(g, p, tol):
    rel = sub3(p, g["goal_point"])
    return dot3(rel, g["slide_dir"]) > -0.005 and rel[2] < tol
