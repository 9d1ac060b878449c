"""Worlds of sloped plates that guide the tool: the V ``valley`` (and the long ``valley_slide``) and the
four-sided ``funnel`` over a square hole."""
from __future__ import annotations

import math

from lmc_msgs_py.rotations import cross_tuple, quat_from_axes_tuple, quat_from_axis_angle
from lmc_sim_bridge.worlds.base import (SQRT1_2, TASK_X, Body, StartRegion, ToolSpec, WorldSpec, dot3,
                                        records_params, sub3, success_test)


def _plate(point_on_surface, slope_dir, along_dir, normal, width, length, thickness, s_from=0.0, **kw):
    """A box plate whose top face contains ``point_on_surface`` and spans slope s in [s_from, width]."""
    s_mid = 0.5 * (s_from + width)
    c = [point_on_surface[i] + s_mid * slope_dir[i] - 0.5 * thickness * normal[i] for i in range(3)]
    # box axes: x = slope_dir, y = along_dir, z = normal -> quaternion from that rotation matrix
    q = quat_from_axes_tuple(slope_dir, along_dir, normal)
    return Body("box", (0.5 * (width - s_from), 0.5 * length, 0.5 * thickness), tuple(c), q, **kw)


@records_params
def make_valley(mu=0.2, bottom_z=0.10, width=0.12, length=0.30, thickness=0.01, name="valley",
                slide=0.0):
    """Two plates at +-45 deg forming a V whose bottom line runs along world y at x = TASK_X, z = bottom_z.

    The plates rise toward +x and -x; ``width`` is each plate's extent along its slope, m.
    """
    tool = ToolSpec()
    bottom = (TASK_X, 0.0, bottom_z)
    along = (0.0, 1.0, 0.0)
    bodies = []
    normals = []
    for side in (+1, -1):
        slope = (side * SQRT1_2, 0.0, SQRT1_2)
        normal = (-side * SQRT1_2, 0.0, SQRT1_2)  # up and toward the bottom line
        # the box axes (slope, along, normal) must be right-handed: flip `along` for one side
        al = along if side > 0 else (0.0, -1.0, 0.0)
        # start 5 mm past the bottom line so the edges are buried under the other plate
        bodies.append(_plate(bottom, slope, al, normal, width, length, thickness, s_from=-0.005,
                             rgba=(0.5, 0.6, 0.75, 1)))
        normals.append(normal)
    rest = tool.radius * math.sqrt(2.0)
    geom = {"kind": "valley_slide" if slide > 0 else "valley", "bottom_point": bottom, "bottom_dir": along,
            "across_dir": (1.0, 0.0, 0.0), "plate_normals": tuple(normals), "rest_height": rest,
            "plate_width": width, "length": length, "pivot": bottom}
    if slide > 0:
        geom["goal_point"] = (TASK_X, slide / 2, bottom_z + rest)
        geom["slide"] = slide
        start = StartRegion((TASK_X, -slide / 2, bottom_z + 0.085), (0.0, 0.01, 0.005))
        success = ("TCP at the valley bottom (|across| < 3 mm, height < rest + 3 mm), at or past goal_point "
                   "along bottom_dir, speed < 5 mm/s")
    else:
        start = StartRegion((TASK_X, 0.0, bottom_z + 0.085), (0.0, 0.03, 0.005))
        success = "TCP at the valley bottom (|across| < 3 mm, height < rest + 3 mm), speed < 5 mm/s"
    return WorldSpec(
        name=name, bodies=tuple(bodies), mu=mu, tool=tool, geometry=geom, start=start, success=success,
        description="V valley of two 45 deg plates, bottom along y" + (", long, for sliding along the bottom"
                                                                      if slide > 0 else ""))


@records_params
def make_valley_slide(mu=0.2, bottom_z=0.10, width=0.12, length=0.50, thickness=0.01, slide=0.12):
    """The valley, long enough (``length`` along y) to slide ``slide`` m along the bottom."""
    return make_valley(mu=mu, bottom_z=bottom_z, width=width, length=length, thickness=thickness,
                       name="valley_slide", slide=slide)


@records_params
def make_funnel(mu=0.2, bottom_z=0.10, hole_half=0.018, width=0.10, slope_deg=45.0, tube_depth=0.04,
                thickness=0.01):
    """Four plates sloping at ``slope_deg`` toward a square hole (half size ``hole_half``) at ``bottom_z``,
    a square tube of ``tube_depth`` below it with a floor. Side k rises toward +x, +y, -x, -y."""
    tool = ToolSpec()
    c = (TASK_X, 0.0, bottom_z)
    a = math.radians(slope_deg)
    bodies, normals = [], []
    for k in range(4):
        ang = k * math.pi / 2
        ox, oy = math.cos(ang), math.sin(ang)  # outward horizontal direction of this side
        slope = (ox * math.cos(a), oy * math.cos(a), math.sin(a))
        normal = (-ox * math.sin(a), -oy * math.sin(a), math.cos(a))
        along = (-oy, ox, 0.0)  # z x outward... chosen so (slope, along, normal) is right-handed
        if dot3(cross_tuple(slope, along), normal) < 0:
            along = (oy, -ox, 0.0)
        edge = (c[0] + ox * hole_half, c[1] + oy * hole_half, c[2])
        half_len = hole_half + width * math.cos(a) + 0.01
        bodies.append(_plate(edge, slope, along, normal, width, 2 * half_len, thickness,
                             rgba=(0.55, 0.7, 0.55, 1)))
        normals.append(normal)
        # tube wall below the hole edge
        wall_t = 0.01
        bodies.append(Body("box", (0.5 * wall_t, hole_half + wall_t, 0.5 * tube_depth),
                           (c[0] + ox * (hole_half + 0.5 * wall_t), c[1] + oy * (hole_half + 0.5 * wall_t),
                            c[2] - 0.5 * tube_depth - 0.0005),
                           quat_from_axis_angle((0, 0, 1), ang), rgba=(0.45, 0.6, 0.45, 1)))
    bodies.append(Body("box", (hole_half + 0.01, hole_half + 0.01, 0.005),
                       (c[0], c[1], c[2] - tube_depth - 0.005), rgba=(0.45, 0.6, 0.45, 1)))
    return WorldSpec(
        name="funnel", bodies=tuple(bodies), mu=mu, tool=tool,
        geometry={"kind": "funnel", "hole_center": c, "hole_half": hole_half, "hole_axis": (0.0, 0.0, -1.0),
                  "side_normals": tuple(normals), "slope_deg": slope_deg, "tube_depth": tube_depth,
                  "goal_depth": 0.015, "plate_width": width, "pivot": c},
        start=StartRegion((TASK_X + 0.05, 0.0, bottom_z + 0.09), (0.0, 0.005, 0.005)),
        success="TCP inside the hole (|dx|, |dy| < hole_half) more than goal_depth below the rim, settled",
        description="four-sided funnel (45 deg sides) with a square hole and a tube below")


@success_test("valley", "valley_slide")
def _at_valley_bottom(g, p, tol):
    rel = sub3(p, g["bottom_point"])
    across = dot3(rel, g["across_dir"])
    height = rel[2]
    ok = abs(across) < tol and height < g["rest_height"] + tol
    if g["kind"] == "valley_slide":
        ok = ok and dot3(sub3(p, g["goal_point"]), g["bottom_dir"]) > -0.01
    return ok


@success_test("funnel")
def _in_the_hole(g, p, tol):
    rel = sub3(p, g["hole_center"])
    return abs(rel[0]) < g["hole_half"] and abs(rel[1]) < g["hole_half"] and rel[2] < -g["goal_depth"]
