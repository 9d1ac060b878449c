"""The dual-arm world ``dual_arm``: two iiwas facing each other, a peg on the master, a bore on the slave.

Layout (world frame, z up): the master's base at ``(-distance / 2, 0, 0)`` facing +x, the slave's at
``(+distance / 2, 0, 0)`` turned 180 deg about z, so that each arm sees the task in front of it as a single
arm does. The insertion is horizontal, along world +x, at height ``height``: the slave's bore opens toward
the master at the world origin, the master's peg tip starts ``gap`` in front of it.

Tool frames at the start (both arms hold the same joint posture in their own base frame):

* master: tool z = world +x (the insertion direction), tool x = world +y (the lateral axis of the insertion
  plane), tool y = world +z (the normal of the insertion plane: a start tilt turns about it);
* slave: tool z = world -x (the bore's opening faces the master), tool x = world -y, tool y = world +z.

The slave's tool is a compound bore part (:class:`BoreToolSpec`): a stem from the flange, the bore floor,
``n_segments`` wall boxes tangent to the bore circle, as many boxes tilted 45 deg forming the chamfer and a
ring of top boxes, all in the tool frame; its TCP is the centre of the bore's mouth. Nothing here imports
pybullet (:mod:`lmc_sim_bridge.physics` builds the bodies).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from lmc_msgs_py.rotations import (cross_tuple, quat_from_axes_tuple, quat_from_axis_angle, quat_multiply_tuple,
                                   quat_to_matrix_tuple)
from lmc_sim_bridge.worlds.base import StartRegion, ToolSpec, WorldSpec, records_params

MASTER, SLAVE = "master", "slave"
"""The namespaces of the two arms."""


REST_Q_HORIZONTAL = (0.0, 0.35, 0.0, -1.7, 0.0, -0.5, 1.57)
"""rad: an iiwa posture holding the tool horizontal in front of its base, tool x to the base's left; the IK
seed of both arms (from it the start poses keep >= 0.3 rad from every joint limit, a test checks)."""


@dataclass(frozen=True)
class ToolBox:
    """One box of a compound tool, tool frame: half extents (m), centre (m), URDF ``rpy`` (rad)."""

    half_extents: tuple
    xyz: tuple
    rpy: tuple = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class BoreToolSpec(ToolSpec):
    """A bore part held by the robot: boxes in the tool frame (flange frame, +z toward the opening).

    radius : outer radius of the part, m (its inertia is that of a cylinder of this radius).
    tcp_offset : flange -> centre of the bore's mouth, m.
    boxes : tuple of :class:`ToolBox`.
    friction : lateral friction of the part's surface. Bullet multiplies the two bodies' coefficients and
        the peg has 1.0, so this is the peg-bore contact's mu.
    bore_radius, depth, chamfer : m.
    """

    kind: str = "compound"
    boxes: tuple = field(default=())
    friction: float = 0.2
    bore_radius: float = 0.01675
    depth: float = 0.035
    chamfer: float = 0.002


@dataclass(frozen=True)
class ArmSetup:
    """Where one arm of a multi-robot world stands and what it holds: base pose (world), tool, start region
    (of the TCP, world) and the IK's seed and null-space posture ``rest_q`` (rad)."""

    base_position: tuple
    base_quat_xyzw: tuple
    tool: ToolSpec
    start: StartRegion
    rest_q: tuple = REST_Q_HORIZONTAL

    def robot_options(self):
        """The :class:`~lmc_sim_bridge.physics.RobotSpec` fields this arm fixes (base pose, rest posture)."""
        return {"base_position": self.base_position, "base_quat_xyzw": self.base_quat_xyzw,
                "rest_q": self.rest_q}


@dataclass(frozen=True)
class DualArmWorldSpec(WorldSpec):
    """A :class:`WorldSpec` with one :class:`ArmSetup` per robot namespace (``arms``).

    The single-robot ``start`` and ``tool`` are the master's. The insertion is judged from both arms' poses
    (:func:`insertion_error`), so :meth:`goal_reached` of one TCP position refuses.
    """

    arms: dict = field(default_factory=dict)

    def goal_reached(self, position_world, speed=0.0, tol=0.003, max_speed=0.005) -> bool:
        raise ValueError(f"world {self.name!r}: the insertion is judged from both arms' poses; use "
                         "lmc_sim_bridge.worlds.dual_arm.insertion_error(master_position, slave_position, "
                         "slave_quat)")


def bore_boxes(bore_radius, depth, chamfer, stem, wall, n_segments):
    """The boxes of a chamfered bore part in its tool frame (+z toward the opening, mouth at ``stem + depth``).

    Parameters
    ----------
    bore_radius : float
        Radius of the bore, m (the wall boxes' inner faces are tangent to this circle at their centres).
    depth : float
        Mouth -> floor, m, chamfer included.
    chamfer : float
        Size of the 45 deg chamfer at the mouth, m (radial = axial).
    stem : float
        Flange -> bore floor, m (a solid block).
    wall : float
        Wall thickness, m.
    n_segments : int
        Boxes around the circle.

    Returns
    -------
    tuple of ToolBox
    """
    top = stem + depth
    r_out = bore_radius + wall
    half = math.pi / n_segments
    boxes = [ToolBox((r_out, r_out, 0.5 * stem), (0.0, 0.0, 0.5 * stem))]  # stem + floor
    wall_h = depth - chamfer
    th = 0.004  # chamfer box thickness behind its face
    s2 = math.sqrt(0.5)
    for k in range(n_segments):
        ang = 2 * math.pi * k / n_segments
        c, s = math.cos(ang), math.sin(ang)
        half_w = r_out * math.tan(half) + 0.0005  # a little wider than its share: neighbours overlap
        rc = bore_radius + 0.5 * wall
        boxes.append(ToolBox((0.5 * wall, half_w, 0.5 * wall_h), (c * rc, s * rc, stem + 0.5 * wall_h),
                             (0.0, 0.0, ang)))
        # chamfer face from (bore_radius, top - chamfer) to (bore_radius + chamfer, top); its box lies behind
        # the face (outward and down); rpy (0, -45 deg, ang) turns the box's z onto the face normal
        rm, zm = bore_radius + 0.5 * chamfer, top - 0.5 * chamfer
        rb, zb = rm + 0.5 * th * s2, zm - 0.5 * th * s2
        half_wc = (bore_radius + chamfer + th) * math.tan(half) + 0.0005
        boxes.append(ToolBox((0.5 * chamfer / s2, half_wc, 0.5 * th), (c * rb, s * rb, zb),
                             (0.0, -0.25 * math.pi, ang)))
        # top ring from the chamfer's outer edge to the outer radius, 3 mm thick below the mouth plane
        r0 = bore_radius + chamfer
        rt = 0.5 * (r0 + r_out)
        boxes.append(ToolBox((0.5 * (r_out - r0), r_out * math.tan(half) + 0.0005, 0.0015),
                             (c * rt, s * rt, top - 0.0015), (0.0, 0.0, ang)))
    return tuple(boxes)


def _face_x_quat(tool_z, tool_x):
    """quat_xyzw of a tool frame with the given z and x axes (world, unit, orthogonal)."""
    return quat_from_axes_tuple(tool_x, cross_tuple(tool_z, tool_x), tool_z)


MASTER_QUAT = _face_x_quat((1.0, 0.0, 0.0), (0.0, 1.0, 0.0))
"""The master's untilted start orientation: tool z = world +x, tool x = world +y, tool y = world +z."""
SLAVE_QUAT = _face_x_quat((-1.0, 0.0, 0.0), (0.0, -1.0, 0.0))
"""The slave's start orientation: tool z = world -x, tool x = world -y, tool y = world +z."""
TILT_AXIS = (0.0, 0.0, 1.0)
"""The normal of the insertion plane (world z = both tools' y): a start tilt turns the master about it."""
LATERAL_AXIS = (0.0, 1.0, 0.0)
"""The lateral axis of the insertion plane (world y = the master's tool x)."""
INSERTION_AXIS = (1.0, 0.0, 0.0)
"""The master's direction of insertion (world +x = its tool z)."""


def tilted_master_quat(theta_rad):
    """The master's start orientation tilted by ``theta_rad`` about :data:`TILT_AXIS` (world)."""
    return quat_multiply_tuple(quat_from_axis_angle(TILT_AXIS, theta_rad), MASTER_QUAT)


@records_params
def make_dual_arm(mu=0.2, distance=1.4, height=0.55, peg_radius=0.0165, peg_length=0.080, clearance=0.00025,
                  depth=0.035, chamfer=0.002, stem=0.02, wall=0.008, n_segments=24, gap=0.01,
                  goal_depth=0.030, peg_mass=0.6, bore_mass=0.8, peg_end="round"):
    """Two iiwas facing each other across ``distance`` (m), horizontal insertion at ``height`` (m).

    The master holds a capsule peg (``peg_radius``, ``peg_length``, TCP at the rounded tip), the slave a
    bore part (radius ``peg_radius + clearance``, ``depth`` deep, 45 deg ``chamfer``, ``wall`` thick on a
    ``stem`` from the flange; :func:`bore_boxes`) whose TCP is the mouth's centre, at the world origin
    raised to ``height``. The master's TCP starts ``gap`` (m) in front of the mouth on the bore axis.
    ``mu``: the peg-bore friction. ``peg_end``: ``round`` (a capsule: its hemispherical nose of the peg's
    radius guides it in like a large chamfer) or ``flat`` (a plain cylinder, TCP at the end face's centre:
    only the bore's chamfer guides it). Success (:func:`insertion_error`): the tip more than ``goal_depth``
    inside, less than 2 mm off the bore axis."""
    if peg_end not in ("round", "flat"):
        raise ValueError(f"peg_end: expected 'round' or 'flat', got {peg_end!r}")
    r_in = peg_radius + clearance
    peg = ToolSpec(kind="peg" if peg_end == "round" else "flat_peg", tcp_offset=peg_length, radius=peg_radius)
    bore = BoreToolSpec(tcp_offset=stem + depth, radius=r_in + wall, friction=mu, bore_radius=r_in, depth=depth,
                        chamfer=chamfer, boxes=bore_boxes(r_in, depth, chamfer, stem, wall, n_segments))
    mouth = (0.0, 0.0, height)
    master_start = StartRegion((mouth[0] - gap, 0.0, height), (0.0, 0.001, 0.001), MASTER_QUAT)
    slave_start = StartRegion(mouth, (0.0, 0.0, 0.0), SLAVE_QUAT)
    half = 0.5 * distance
    arms = {MASTER: ArmSetup((-half, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0), peg, master_start),
            SLAVE: ArmSetup((half, 0.0, 0.0), (0.0, 0.0, 1.0, 0.0), bore, slave_start)}
    return DualArmWorldSpec(
        name="dual_arm", bodies=(), mu=mu, tool=peg,
        geometry={"kind": "dual_arm", "mouth": mouth, "insertion_axis": INSERTION_AXIS,
                  "lateral_axis": LATERAL_AXIS, "tilt_axis": TILT_AXIS, "hole_radius": r_in,
                  "peg_radius": peg_radius, "clearance": clearance, "depth": depth, "chamfer": chamfer,
                  "goal_depth": goal_depth, "pivot": mouth, "gap": gap, "peg_mass": peg_mass,
                  "bore_mass": bore_mass},
        start=master_start, arms=arms,
        success=("peg tip more than goal_depth inside the slave's bore, < 2 mm off its axis, settled "
                 "(judged from both arms' poses)"),
        description="dual-arm peg-in-hole: two iiwas facing each other, 16.5 mm peg into a 16.75 mm bore "
                    "with a 2 mm chamfer held by the other arm, horizontal insertion")


def _tool_z(quat_xyzw):
    """The tool's z axis (world) of an orientation (x, y, z, w), normalised first."""
    q = [float(v) for v in quat_xyzw]
    n = math.sqrt(sum(v * v for v in q))
    R = quat_to_matrix_tuple(tuple(v / n for v in q))
    return R[0][2], R[1][2], R[2][2]


def insertion_error(master_position, slave_position, slave_quat_xyzw):
    """How far the master's peg tip is inside the slave's bore and how far off its axis.

    Parameters
    ----------
    master_position : array, shape (3,)
        The master's TCP (peg tip), world, m.
    slave_position : array, shape (3,)
        The slave's TCP (centre of the bore's mouth), world, m.
    slave_quat_xyzw : array, shape (4,)
        The slave's tool orientation (its z points out of the bore).

    Returns
    -------
    depth : float
        m of the tip inside the mouth along the bore axis (negative: outside).
    radial : float
        m of the tip off the bore axis.
    """
    axis = _tool_z(slave_quat_xyzw)
    rel = [float(a) - float(b) for a, b in zip(master_position, slave_position)]
    along = rel[0] * axis[0] + rel[1] * axis[1] + rel[2] * axis[2]
    perp = [rel[i] - along * axis[i] for i in range(3)]
    return -along, math.sqrt(perp[0] ** 2 + perp[1] ** 2 + perp[2] ** 2)


def relative_tilt(master_quat_xyzw, slave_quat_xyzw):
    """Angle between the peg axis (the master's tool z) and the bore axis (minus the slave's tool z), rad."""
    a, b = _tool_z(master_quat_xyzw), _tool_z(slave_quat_xyzw)
    c = -(a[0] * b[0] + a[1] * b[1] + a[2] * b[2])
    return math.acos(max(-1.0, min(1.0, c)))
