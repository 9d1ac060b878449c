"""Worlds of round, chamfered bores: ``peg_hole`` (push a capsule peg in) and the bayonet ``coupler``
(push the lugged peg in, then turn it to lock)."""
from __future__ import annotations

import math
from dataclasses import dataclass

from lmc_msgs_py.rotations import (cross_tuple, quat_from_axes_tuple, quat_from_axis_angle,
                                   quat_multiply_tuple, yaw_of)
from lmc_sim_bridge.worlds.base import (SQRT1_2, TASK_X, TOOL_DOWN, Body, StartRegion, ToolSpec, WorldSpec,
                                        bore_wall, records_params, sub3, success_test, wrap_angle)


def _chamfer_face(c, r_in, chamfer, ang, half_ang, rgba):
    """One segment of a 45 deg bore chamfer at azimuth ``ang``: the face from (r_in, top - chamfer) to
    (r_in + chamfer, top), a 5 mm box behind it, ``2 half_ang`` wide (``c``: bore centre on the top face)."""
    ox, oy = math.cos(ang), math.sin(ang)
    th = 0.005
    slope = (ox * SQRT1_2, oy * SQRT1_2, SQRT1_2)
    normal = (-ox * SQRT1_2, -oy * SQRT1_2, SQRT1_2)
    mid = (c[0] + ox * (r_in + 0.5 * chamfer), c[1] + oy * (r_in + 0.5 * chamfer), c[2] - 0.5 * chamfer)
    cen = tuple(mid[i] - 0.5 * th * normal[i] for i in range(3))
    q = quat_from_axes_tuple(slope, cross_tuple(normal, slope), normal)
    half_wc = (r_in + chamfer) * math.tan(half_ang) + 0.0005
    return Body("box", (0.5 * chamfer * math.sqrt(2.0), half_wc, 0.5 * th), cen, q, rgba=rgba)


def _top_ring(c, r0, ang, half_ang, rgba):
    """One segment of the 5 mm thick top face around a chamfered bore, from radius ``r0`` 4 cm outward."""
    r1 = r0 + 0.04
    return Body("box", (0.5 * (r1 - r0), r1 * math.tan(half_ang) + 0.0005, 0.005),
                (c[0] + math.cos(ang) * 0.5 * (r0 + r1), c[1] + math.sin(ang) * 0.5 * (r0 + r1), c[2] - 0.005),
                quat_from_axis_angle((0, 0, 1), ang), rgba=rgba)


@records_params
def make_peg_hole(mu=0.2, top_z=0.10, peg_radius=0.0165, peg_length=0.080, clearance=0.00025,
                  depth=0.035, chamfer=0.002, n_segments=32, wall=0.015, goal_depth=0.030):
    """A round hole (radius peg_radius + clearance, ``depth`` deep, with a 45 deg chamfer of ``chamfer``)
    in a block whose top face is at ``top_z``, built from primitives only: ``n_segments`` wall boxes whose
    inner faces are tangent to the hole circle (the clearance holds at the face centres), ``n_segments``
    boxes tilted 45 deg whose faces form the chamfer, a ring of top boxes and a floor. Tool: a capsule peg
    (cylinder + hemispherical rounded tip), TCP at the tip."""
    tool = ToolSpec(kind="peg", tcp_offset=peg_length, radius=peg_radius)
    c = (TASK_X, 0.0, top_z)
    r_in = peg_radius + clearance
    bodies = []
    half_ang = math.pi / n_segments
    rgba = (0.7, 0.55, 0.4, 1)
    wall_z = depth - chamfer  # straight wall from the floor up to the chamfer's lower edge
    for k in range(n_segments):
        ang = 2 * math.pi * k / n_segments
        bodies.append(bore_wall(c, r_in, wall, n_segments, ang, -depth, -depth + wall_z, rgba))  # straight wall
        bodies.append(_chamfer_face(c, r_in, chamfer, ang, half_ang, rgba))
        bodies.append(_top_ring(c, r_in + chamfer, ang, half_ang, rgba))
    bodies.append(Body("cylinder", (r_in + 0.005, 0.01), (c[0], c[1], c[2] - depth - 0.005), rgba=rgba))
    return WorldSpec(
        name="peg_hole", bodies=tuple(bodies), mu=mu, tool=tool,
        geometry={"kind": "peg_hole", "hole_center": c, "hole_axis": (0.0, 0.0, -1.0), "hole_radius": r_in,
                  "peg_radius": peg_radius, "clearance": clearance, "depth": depth, "chamfer": chamfer,
                  "goal_depth": goal_depth, "pivot": c, "n_segments": n_segments},
        start=StartRegion((TASK_X, 0.0, top_z + 0.015), (0.003, 0.003, 0.003)),
        success="peg tip on the hole axis (< 2 mm) more than goal_depth below the top face, settled",
        description="peg-in-hole: 16.5 mm capsule peg, 0.25 mm clearance, 45 deg chamfer, primitives only")


@success_test("peg_hole")
def _peg_inserted(g, p, tol):
    rel = sub3(p, g["hole_center"])
    radial = math.hypot(rel[0], rel[1])
    return radial < 0.002 and -rel[2] > g["goal_depth"]


# --------------------------------------------------------------------------- coupler: a rotational phase
@dataclass(frozen=True)
class LugToolSpec(ToolSpec):
    """A capsule peg (as ``kind="peg"``, TCP = the tip) with one box lug sticking out along the tool's +x.

    lug_length : radial reach of the lug beyond the peg surface, m.
    lug_half_width, lug_half_height : half sizes of the lug across (tangential) and along the tool, m.
    lug_height : lug centre above the tip, along the tool, m.
    """

    kind: str = "lug_peg"
    lug_length: float = 0.0035
    lug_half_width: float = 0.002
    lug_half_height: float = 0.0025
    lug_height: float = 0.020


@dataclass(frozen=True)
class _CouplerWorldSpec(WorldSpec):
    """A :class:`WorldSpec` whose success test also needs the tool orientation (locked = turned to the stop).

    A subclass, as the search worlds' specs, so the base class' ``goal_reached`` stays untouched; callers
    that know the orientation use :func:`goal_test`.
    """

    uses_orientation = True

    def goal_reached(self, position_world, speed=0.0, tol=0.003, max_speed=0.005, quat_xyzw=None,
                     angular_speed=0.0, max_angular_speed=0.05) -> bool:
        g = self.geometry
        if g.get("kind") != "coupler":
            return WorldSpec.goal_reached(self, position_world, speed, tol, max_speed)
        if quat_xyzw is None:
            raise ValueError("world 'coupler': the success test needs the tool orientation (quat_xyzw=...); "
                             "use lmc_sim_bridge.worlds.goal_test(spec, position, speed, quat)")
        if speed > max_speed or angular_speed > max_angular_speed:
            return False
        rel = sub3([float(v) for v in position_world], g["hole_center"])
        inserted = math.hypot(rel[0], rel[1]) < 0.002 and -rel[2] > g["goal_depth"]
        yaw = wrap_angle(yaw_of(quat_xyzw) - g["slot_yaw"] - self.object_offset[2])  # relative to the slot
        return inserted and yaw > g["lock_yaw"] - g["lock_tol"]


@records_params
def make_coupler(mu=0.2, top_z=0.10, peg_radius=0.012, peg_length=0.080, clearance=0.0005, depth=0.034,
                 chamfer=0.0045, n_segments=36, wall=0.012, slot_half_deg=30.0, stop_deg=90.0,
                 groove_gap=0.001, lock_tol_deg=6.0, slot_yaw_deg=180.0):
    """A bayonet socket (the thesis' hose coupler, simplified): push the lugged peg down, turn it to lock.

    A round bore (radius peg_radius + clearance, ``depth`` deep, 45 deg ``chamfer``) in a block whose top
    face is at ``top_z``, from ``n_segments`` wall boxes tangent to the bore (as ``peg_hole``). Cut into the
    wall: a vertical **slot** (segments within +-``slot_half_deg`` of azimuth 0 = world +x) from the top down
    to the groove, wide enough for the lug at +-19 deg of yaw; at the bottom a circumferential **groove**
    (segments from the slot up to ``stop_deg``, each split into a part below and a part above the lug, with
    ``groove_gap`` above and below it) ending at the **stop** (the full segment at ``stop_deg``). The tool:
    a capsule peg with one lug (:class:`LugToolSpec`) along its +x. All azimuths and yaws are relative to
    ``slot_yaw_deg`` (world, about +z; 180 = the slot faces the robot: there the arm's rest posture has
    joint 7 near 0 and can turn the lug by the ~70 deg of the lock; at 0 it is 0.5 rad from its limit).
    Phase 0 pushes the peg down to the bore floor (the chamfer centres it, the lug runs down the slot);
    phase 1 turns it about +z until the lug stops, under the groove's ceiling (locked: it cannot be pulled
    out). Success: tip on the axis (< 2 mm), deeper than ``depth`` - 3 mm, yaw past ``lock_yaw`` -
    ``lock_tol_deg`` (``lock_yaw``: where the lug touches the stop, computed from the geometry), settled."""
    tool = LugToolSpec(tcp_offset=peg_length, radius=peg_radius)
    c = (TASK_X, 0.0, top_z)
    r_in = peg_radius + clearance
    half_ang = math.pi / n_segments
    rgba = (0.45, 0.55, 0.7, 1)
    groove_rgba = (0.75, 0.5, 0.35, 1)
    lug_lo = -depth + tool.lug_height - tool.lug_half_height  # lug extent (tool at the floor), rel. to top
    z_floor_g, z_ceil_g = lug_lo - groove_gap, lug_lo + 2 * tool.lug_half_height + groove_gap
    assert -chamfer - z_ceil_g > 0.004, "groove ceiling too close to the chamfer"
    r_out = r_in + wall
    half_w = r_out * math.tan(half_ang) + 0.0005
    slot_yaw = math.radians(slot_yaw_deg)
    bodies = []

    def wall_box(ang, z0, z1, col=rgba):
        return bore_wall(c, r_in, wall, n_segments, ang, z0, z1, col)

    for k in range(n_segments):
        rel = 2 * math.pi * k / n_segments
        ang = slot_yaw + rel
        deg = math.degrees(wrap_angle(rel))
        slot = abs(deg) <= slot_half_deg + 1e-9
        groove = slot_half_deg + 1e-9 < deg < stop_deg - 1e-9
        if slot:
            bodies.append(wall_box(ang, -depth, z_floor_g))
        elif groove:
            bodies.append(wall_box(ang, -depth, z_floor_g, groove_rgba))
            bodies.append(wall_box(ang, z_ceil_g, -chamfer, groove_rgba))
        else:
            bodies.append(wall_box(ang, -depth, -chamfer))
        if not slot:
            bodies.append(_chamfer_face(c, r_in, chamfer, ang, half_ang, rgba))
        bodies.append(_top_ring(c, r_in + chamfer, ang, half_ang, rgba))  # the lug passes inside its inner edge
    bodies.append(Body("cylinder", (r_in + 0.005, 0.01), (c[0], c[1], c[2] - depth - 0.005), rgba=rgba))
    # yaw at which the lug's leading face meets the stop segment (its inner corner, or its side face at the
    # lug's outer corner, whichever comes first)
    stop = math.radians(stop_deg)
    hw = tool.lug_half_width
    rc = math.hypot(r_in, half_w)
    yaw1 = stop - math.atan2(half_w, r_in) - math.asin(hw / rc)
    r_lug = peg_radius + tool.lug_length
    r_lo = math.hypot(r_lug, hw)
    yaw2 = stop - math.asin(half_w / r_lo) - math.atan2(hw, r_lug)
    lock_yaw = min(yaw1, yaw2)
    slot_edge = math.radians(slot_half_deg + 10.0) - math.atan2(half_w, r_in) - math.asin(hw / rc)
    assert r_lug + hw * hw / r_lug + clearance < r_in + chamfer, "the lug would hit the top ring"
    return _CouplerWorldSpec(
        name="coupler", bodies=tuple(bodies), mu=mu, tool=tool,
        geometry={"kind": "coupler", "hole_center": c, "hole_axis": (0.0, 0.0, -1.0), "hole_radius": r_in,
                  "peg_radius": peg_radius, "clearance": clearance, "depth": depth, "chamfer": chamfer,
                  "goal_depth": depth - 0.003, "pivot": c, "n_segments": n_segments, "top_z": top_z,
                  "slot_half_yaw": slot_edge, "lock_yaw": lock_yaw, "lock_tol": math.radians(lock_tol_deg),
                  "groove_z": (top_z + z_floor_g, top_z + z_ceil_g), "stop_deg": stop_deg,
                  "rotation_axis": (0.0, 0.0, 1.0), "slot_yaw": slot_yaw},
        start=StartRegion((TASK_X, 0.0, top_z + 0.012), (0.002, 0.002, 0.002),
                          quat_multiply_tuple(quat_from_axis_angle((0, 0, 1), slot_yaw), TOOL_DOWN)),
        success=("locked: peg tip on the bore axis (< 2 mm) more than depth - 3 mm deep, tool yaw (lug) "
                 "within lock_tol of the stop (lock_yaw, relative to the socket's slot), settled"),
        description="bayonet coupler: lugged 24 mm capsule peg, 0.5 mm clearance bore with a slot, a groove "
                    "and a stop; push down, then turn ~69 deg about +z to lock")
