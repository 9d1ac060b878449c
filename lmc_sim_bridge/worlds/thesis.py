"""Worlds of the thesis' single-arm experiments whose centre of compliance is the wrist: ``hose_coupler``
(align a coupler that starts tilted one way or the other, thesis sec. 4.4, Fig. 4.11) and ``table_edge``
(rotate a peg about a table's edge, Fig. 4.6, eq. 4.4).

In both the teacher holds the tool at the flange and the environment turns or moves it about the tool's
tip, so what the learner must see happens at the wrist: the flange translates because the tool turns.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from lmc_msgs_py.rotations import quat_from_axes_tuple, quat_to_matrix_tuple
from lmc_sim_bridge.worlds.base import (TASK_X, TOOL_DOWN, Body, StartRegion, ToolSpec, WorldSpec,
                                        records_params, sub3)
from lmc_sim_bridge.worlds.bores import make_peg_hole


def tool_axis_world(quat_xyzw):
    """The tool's +z axis (from the flange toward the tip) in world axes, (3,) tuple, of a TCP orientation."""
    R = quat_to_matrix_tuple(quat_xyzw)
    return (R[0][2], R[1][2], R[2][2])


@dataclass(frozen=True)
class _OrientedWorldSpec(WorldSpec):
    """A :class:`WorldSpec` whose success test also needs the tool orientation (as the coupler's)."""

    uses_orientation = True

    def goal_reached(self, position_world, speed=0.0, tol=0.003, max_speed=0.005, quat_xyzw=None,
                     angular_speed=0.0, max_angular_speed=0.05) -> bool:
        if quat_xyzw is None:
            raise ValueError(f"world {self.name!r}: the success test needs the tool orientation (quat_xyzw=...); "
                             "use lmc_sim_bridge.worlds.goal_test(spec, position, speed, quat)")
        if speed > max_speed or angular_speed > max_angular_speed:
            return False
        test = {"hose_coupler": _coupler_aligned, "table_edge": _rotated_on_edge}[self.geometry["kind"]]
        return test(self.geometry, [float(v) for v in position_world], tool_axis_world(quat_xyzw))


# ------------------------------------------------------------------------------------------- hose coupler
@records_params
def make_hose_coupler(mu=0.2, top_z=0.10, radius=0.016, length=0.12, clearance=0.002, depth=0.070,
                      chamfer=0.006, goal_depth=0.060, align_deg=3.5, start_tilt_deg=12.0):
    """Hose-coupler alignment: push the male half (a cylinder of ``radius`` with a flat end face, ``length``
    from the flange to that face) into the female half (a bore of ``radius + clearance``, ``depth`` deep, with a 45 deg
    ``chamfer``, built as ``peg_hole``'s bore) from a start tilted by about ``start_tilt_deg`` either way
    about world x, its nose at the mouth.

    The compliance centre is the flange: the coupler turns upright about its nose, so the flange moves
    sideways by about ``length sin(tilt)`` (21 mm at 10 deg). TCP = the end face's centre (the nose).
    Success: nose on the bore axis (< 2 mm), deeper than ``goal_depth``, tool axis within ``align_deg`` of
    the bore axis (the faces mated), settled.
    """
    bore = make_peg_hole(mu=mu, top_z=top_z, peg_radius=radius, peg_length=length, clearance=clearance,
                         depth=depth, chamfer=chamfer, goal_depth=goal_depth)
    g = dict(bore.geometry, kind="hose_coupler", align_tol=math.radians(align_deg),
             start_tilt=math.radians(start_tilt_deg), tilt_axis=(1.0, 0.0, 0.0), top_z=top_z, length=length)
    c = g["hole_center"]
    return _OrientedWorldSpec(
        name="hose_coupler", bodies=bore.bodies, mu=mu,
        tool=ToolSpec(kind="flat_peg", tcp_offset=length, radius=radius),
        geometry=g, start=StartRegion((c[0], c[1], top_z + 0.010), (0.001, 0.001, 0.002), TOOL_DOWN),
        success=("nose on the bore axis (< 2 mm), more than goal_depth below the top face, tool axis within "
                 "align_tol of the bore axis, settled"),
        description=(f"hose-coupler alignment: {2e3 * radius:g} mm flat-faced coupler, {1e3 * clearance:g} mm "
                     f"clearance, {1e3 * chamfer:g} mm chamfer; starts tilted +-{start_tilt_deg:g} deg about x; "
                     "compliance centre at the flange"))


def _coupler_aligned(g, p, z_tool):
    rel = sub3(p, g["hole_center"])
    axis = g["hole_axis"]
    cos_a = sum(z_tool[i] * axis[i] for i in range(3))
    return (math.hypot(rel[0], rel[1]) < 0.002 and -rel[2] > g["goal_depth"]
            and cos_a > math.cos(g["align_tol"]))


# ------------------------------------------------------------------------------------------- table edge
def _groove_segment(centre, radius, ang, half_ang, length, thick, rgba):
    """One box of the round groove along world y: its inner face tangent to the circle of ``radius`` about
    ``centre`` (x, z) at ``ang`` (rad from straight down, toward +x), ``length`` long along y."""
    s, c = math.sin(ang), math.cos(ang)
    inward = (-s, 0.0, c)
    x_axis = (c, 0.0, s)  # (y x inward): the box axes (tangent, y, inward normal) are right-handed
    rc = radius + 0.5 * thick
    pos = (centre[0] + rc * s, 0.0, centre[1] - rc * c)
    half_w = (radius + thick) * math.tan(half_ang) + 0.0005
    return Body("box", (half_w, 0.5 * length, 0.5 * thick), pos, quat_from_axes_tuple(x_axis, (0.0, 1.0, 0.0),
                                                                                         inward), rgba=rgba)


@records_params
def make_table_edge(mu=0.2, edge_z=0.10, ball_radius=0.012, shaft_radius=0.008, length=0.20, clearance=0.0003,
                    lip_deg=110.0, length_y=0.12, goal_tilt_deg=20.0, start_tilt_deg=(-12.0, -6.0)):
    """Rotating a peg about a table's edge (thesis Fig. 4.6): the peg's ball tip rests on the edge, which
    runs along world y at x = TASK_X, z = ``edge_z``; the teacher only turns the peg about the edge (world
    +y), and the edge moves the flange on a circle about it.

    The edge is a round groove of radius ``ball_radius + clearance`` (boxes tangent to it, from
    -``lip_deg`` to +``lip_deg`` off straight down; its lips are narrower than the ball, so the edge keeps the
    tip without a push), set into a table whose top is level with the lips. Tool: the ball tool (shaft
    ``shaft_radius``, ball ``ball_radius``, TCP = the ball centre, ``length`` from the flange). The shaft
    meets the lips at about +-29 deg of tilt: the stop. Tilt = the tool's lean about +y from vertical,
    positive toward +x. Starts: tilted ``start_tilt_deg`` (range); success: ball on the edge line (< 2 mm in
    x and z), tilt past ``goal_tilt_deg``, settled.
    """
    r_g = ball_radius + clearance
    centre = (TASK_X, edge_z)
    step = math.radians(10.0)
    n = int(round(2 * math.radians(lip_deg) / step))
    rgba = (0.55, 0.45, 0.35, 1)
    bodies = [_groove_segment(centre, r_g, -math.radians(lip_deg) + (k + 0.5) * step, 0.5 * step, length_y, 0.006,
                              rgba) for k in range(n)]
    lip = math.radians(lip_deg)
    lip_x, lip_z = r_g * math.sin(lip), edge_z - r_g * math.cos(lip)
    x_in = r_g + 0.006  # outside the groove's boxes, so the table never reaches into the groove
    for side in (1.0, -1.0):  # the table top on either side, level with the lips
        bodies.append(Body("box", (0.06, 0.5 * length_y, 0.02),
                           (TASK_X + side * (x_in + 0.06), 0.0, lip_z - 0.02), rgba=rgba))
    bodies.append(Body("box", (x_in + 0.001, 0.5 * length_y, 0.01), (TASK_X, 0.0, edge_z - r_g - 0.016),
                       rgba=rgba))  # under the groove
    # "pivot" is the edge point (a perturbation moves it with the table), "bottom_dir" the edge's direction
    g = {"kind": "table_edge", "pivot": (TASK_X, 0.0, edge_z), "bottom_dir": (0.0, 1.0, 0.0),
         "goal_tilt": math.radians(goal_tilt_deg),
         "start_tilt": tuple(math.radians(v) for v in start_tilt_deg), "groove_radius": r_g, "length": length}
    return _OrientedWorldSpec(
        name="table_edge", bodies=tuple(bodies), mu=mu,
        tool=ToolSpec(kind="ball", tcp_offset=length, radius=ball_radius, shaft_radius=shaft_radius),
        geometry=g, start=StartRegion((TASK_X, 0.0, edge_z), (0.0, 0.01, 0.0), TOOL_DOWN),
        success="ball centre on the edge line (< 2 mm), tool tilted past goal_tilt toward +x about the edge, settled",
        description="peg rotated about a table edge: ball tip held on the edge (a round groove), turned about +y")


def _rotated_on_edge(g, p, z_tool):
    rel = sub3(p, g["pivot"])
    # the shaft points from the ball up to the flange, -z_tool; its lean toward +x about +y
    tilt = math.atan2(-z_tool[0], -z_tool[2])
    return math.hypot(rel[0], rel[2]) < 0.002 and tilt > g["goal_tilt"]


def edge_tilt(quat_xyzw):
    """The tool's lean about world +y from vertical, rad, positive toward +x (``table_edge``'s tilt)."""
    z = tool_axis_world(quat_xyzw)
    return math.atan2(-z[0], -z[2])


WORLD_BUILDERS = {"hose_coupler": make_hose_coupler, "table_edge": make_table_edge}
"""This family's builders, by world name (:data:`lmc_sim_bridge.worlds.catalog.BUILDERS` lists them)."""

__all__ = ["WORLD_BUILDERS", "edge_tilt", "make_hose_coupler", "make_table_edge", "tool_axis_world"]
