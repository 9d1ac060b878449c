"""What every world is made of: the spec dataclasses, the success-test table, the builders' decorator, the
object-offset perturbation and the body pieces shared by several families of worlds.

Frames and units: world frame (z up, the robot base at the origin), metres, radians, quaternions in
(x, y, z, w) order (PyBullet and ROS order). The tool points along its own +z; ``TOOL_DOWN`` points it
along world -z.
"""
from __future__ import annotations

import dataclasses
import functools
import inspect
import math
from dataclasses import dataclass, field

from lmc_msgs_py.rotations import quat_from_axis_angle, quat_multiply_tuple

TOOL_DOWN = (1.0, 0.0, 0.0, 0.0)  # quat_xyzw: 180 deg about world x, tool +z -> world -z
SQRT1_2 = math.sqrt(0.5)

TASK_X = 0.60  # task objects sit 0.6 m in front of the robot base


@dataclass(frozen=True)
class Body:
    """One static primitive.

    shape : "box" (size = half extents, 3), "cylinder" / "capsule" (size = (radius, length); axis = local z),
        "sphere" (size = (radius,)).
    position, quat_xyzw : pose of the shape centre, world frame.
    friction : lateral friction coefficient; None = the world's ``mu``. (Bullet multiplies the two bodies'
        coefficients; the tool has 1.0, so this is the contact's mu.)
    task_object : shifted/turned by an ``object_offset`` perturbation.
    """

    shape: str
    size: tuple
    position: tuple
    quat_xyzw: tuple = (0.0, 0.0, 0.0, 1.0)
    friction: float | None = None
    task_object: bool = True
    rgba: tuple = (0.6, 0.6, 0.65, 1.0)


@dataclass(frozen=True)
class ToolSpec:
    """The tool behind the F/T sensor; its frame is the flange frame, +z along the tool.

    kind : "ball" (a shaft of ``shaft_radius`` ending in a sphere of ``radius`` whose centre is the TCP) or
        "peg" (a capsule of ``radius``: a cylinder with a hemispherical (rounded) tip; TCP = the tip point).
    tcp_offset : flange -> TCP along the tool, m.
    radius : ball radius or peg radius, m.
    """

    kind: str = "ball"
    tcp_offset: float = 0.20
    radius: float = 0.012
    shaft_radius: float = 0.008

    @property
    def tip_to_surface(self) -> float:
        """Distance TCP -> tool surface straight ahead (ball: radius; peg: 0, the TCP is the tip)."""
        return self.radius if self.kind == "ball" else 0.0


@dataclass(frozen=True)
class StartRegion:
    """Box of TCP start positions (centre +- half_size, world frame) with one default orientation."""

    center: tuple
    half_size: tuple = (0.0, 0.0, 0.0)
    quat_xyzw: tuple = TOOL_DOWN


@dataclass(frozen=True)
class WorldSpec:
    """A task world.

    name : key in :data:`WORLDS`.
    bodies : static primitives (see :class:`Body`).
    mu : the world's friction coefficient (tool vs. task surfaces).
    tool : the default tool for this world.
    geometry : task geometry, world frame: points (keys in ``POINT_KEYS``), unit directions (``DIR_KEYS``)
        and scalars (m). E.g. valley: bottom_point, bottom_dir, across_dir, plate_normals.
    start : default start region of the TCP.
    success : plain-words success test; :meth:`goal_reached` implements it.
    params : the builder arguments this spec was made with (for ``get_world(name, **overrides)``).
    object_offset : (dx, dy, dyaw) or (dx, dy, dyaw, dz) applied to the task objects and geometry (m, m, rad
        about ``pivot``, m).
    """

    name: str
    bodies: tuple
    mu: float
    tool: ToolSpec
    geometry: dict
    start: StartRegion
    success: str
    params: dict = field(default_factory=dict)
    object_offset: tuple = (0.0, 0.0, 0.0)
    description: str = ""

    def goal_reached(self, position_world, speed=0.0, tol=0.003, max_speed=0.005) -> bool:
        """The success test of ``self.success`` for a TCP at ``position_world`` (3,) moving at ``speed`` m/s
        (the test of the world's kind in :data:`SUCCESS_TESTS`)."""
        g = self.geometry
        p = [float(v) for v in position_world]
        if speed > max_speed:
            return False
        kind = g.get("kind")
        test = SUCCESS_TESTS.get(kind)
        if test is None:
            raise ValueError(f"world {self.name!r}: no success test for kind {kind!r}")
        return test(g, p, tol)


#: kind -> success test ``(geometry, position [x, y, z], tol) -> bool`` of :meth:`WorldSpec.goal_reached`
#: (speed already checked); each family module registers its own with :func:`success_test`. Worlds whose
#: test needs more (the search worlds, coupler) override ``goal_reached`` in a WorldSpec subclass instead.
SUCCESS_TESTS = {}


def success_test(*kinds):
    """Decorator: register the function as the success test of the world kinds ``kinds``."""
    def register(test):
        for kind in kinds:
            SUCCESS_TESTS[kind] = test
        return test
    return register


def goal_test(spec, position_world, speed=0.0, quat_xyzw=None, angular_speed=0.0) -> bool:
    """``spec.goal_reached`` with the orientation for worlds whose test needs it (coupler), else as before."""
    if getattr(spec, "uses_orientation", False):
        return spec.goal_reached(position_world, speed, quat_xyzw=quat_xyzw, angular_speed=angular_speed)
    return spec.goal_reached(position_world, speed)


def arm_options(spec, namespaces):
    """Per robot namespace, the :class:`~lmc_sim_bridge.physics.RobotSpec` fields a multi-robot world fixes
    for it (base pose, rest posture; ``spec.arms``), as a list of dicts; empty dicts for a single-robot world.

    ValueError in one line for a namespace that is no arm of a multi-robot world."""
    arms = getattr(spec, "arms", None)
    if not arms:
        return [{} for _ in namespaces]
    bad = [ns for ns in namespaces if ns not in arms]
    if bad:
        raise ValueError(f"robots: {bad[0]!r} is not an arm of world {spec.name!r}; expected namespaces among "
                         f"{', '.join(arms)}")
    return [arms[ns].robot_options() for ns in namespaces]


POINT_KEYS = ("bottom_point", "goal_point", "hole_center", "pivot")
Z_KEYS = ("top_z", "groove_z")
DIR_KEYS = ("bottom_dir", "across_dir", "hole_axis", "slide_dir")
DIR_LIST_KEYS = ("plate_normals", "side_normals")


def sub3(a, b):
    """a - b of two 3-vectors, as a list."""
    return [a[0] - b[0], a[1] - b[1], a[2] - b[2]]


def dot3(a, b):
    """Dot product of two 3-vectors."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def wrap_angle(a):
    """Angle ``a`` (rad) wrapped into [-pi, pi)."""
    return (a + math.pi) % (2 * math.pi) - math.pi


def records_params(builder):
    """Decorator: the built spec's ``params`` are the builder's arguments (defaults applied)."""
    sig = inspect.signature(builder)

    @functools.wraps(builder)
    def build(*args, **kwargs):
        bound = sig.bind(*args, **kwargs)
        bound.apply_defaults()
        return dataclasses.replace(builder(*args, **kwargs), params=dict(bound.arguments))

    return build


# ------------------------------------------------------------------------------------- shared bodies
def bore_wall(center, r_in, wall, n_segments, ang, z0, z1, rgba):
    """One straight wall box of a bore built from ``n_segments`` boxes: its inner face tangent to the circle of
    radius ``r_in`` at angle ``ang`` (rad, about world z), from ``z0`` to ``z1`` (m, relative to ``center``'s
    height), ``wall`` thick; a little wider than its share of the circle so neighbours overlap."""
    half_w = (r_in + wall) * math.tan(math.pi / n_segments) + 0.0005
    rc = r_in + 0.5 * wall
    return Body("box", (0.5 * wall, half_w, 0.5 * (z1 - z0)),
                (center[0] + math.cos(ang) * rc, center[1] + math.sin(ang) * rc, center[2] + 0.5 * (z0 + z1)),
                quat_from_axis_angle((0, 0, 1), ang), rgba=rgba)


def _transform(point, pivot, dx, dy, c, s, dz=0.0):
    x, y = point[0] - pivot[0], point[1] - pivot[1]
    return (pivot[0] + c * x - s * y + dx, pivot[1] + s * x + c * y + dy, point[2] + dz)


def _rotate(vec, c, s):
    return (c * vec[0] - s * vec[1], s * vec[0] + c * vec[1], vec[2])


def perturbed(spec: WorldSpec, object_offset) -> WorldSpec:
    """``spec`` with its task objects and task geometry shifted by (dx, dy) and turned by dyaw about
    ``geometry["pivot"]`` (world frame, m, rad), and raised by dz (m) when a 4th value is given. The start
    region is not moved (the teacher's start is relative to the world, so a perturbed world tests
    generalisation)."""
    if object_offset is None:
        return spec
    if len(object_offset) not in (3, 4):
        raise ValueError(f"object_offset: expected (dx, dy, dyaw) or (dx, dy, dyaw, dz), got {object_offset!r}")
    dx, dy, dyaw, dz = (float(v) for v in (*object_offset, 0.0)[:4])
    if dx == dy == dyaw == dz == 0.0 and spec.object_offset == (0.0, 0.0, 0.0):
        return spec
    if spec.object_offset != (0.0, 0.0, 0.0):
        raise ValueError(f"world {spec.name!r} is already perturbed by {spec.object_offset}")
    pivot = spec.geometry["pivot"]
    c, s = math.cos(dyaw), math.sin(dyaw)
    qyaw = quat_from_axis_angle((0, 0, 1), dyaw) if dyaw else (0.0, 0.0, 0.0, 1.0)
    bodies = []
    for b in spec.bodies:
        if b.task_object:
            b = dataclasses.replace(b, position=_transform(b.position, pivot, dx, dy, c, s, dz),
                                    quat_xyzw=quat_multiply_tuple(qyaw, b.quat_xyzw))
        bodies.append(b)
    geom = dict(spec.geometry)
    for k in POINT_KEYS:
        if k in geom:
            geom[k] = _transform(geom[k], pivot, dx, dy, c, s, dz)
    for k in Z_KEYS:  # heights (world z, m): raised with the object
        if k in geom:
            geom[k] = tuple(v + dz for v in geom[k]) if isinstance(geom[k], tuple) else geom[k] + dz
    for k in DIR_KEYS:
        if k in geom:
            geom[k] = _rotate(geom[k], c, s)
    for k in DIR_LIST_KEYS:
        if k in geom:
            geom[k] = tuple(_rotate(v, c, s) for v in geom[k])
    # a world's free bodies (worlds/floating.py) start where their geometry went
    moving = tuple(dataclasses.replace(m, position=_transform(m.position, pivot, dx, dy, c, s, dz),
                                       quat_xyzw=quat_multiply_tuple(qyaw, m.quat_xyzw))
                   for m in getattr(spec, "moving", ()))
    return dataclasses.replace(spec, bodies=tuple(bodies), geometry=geom,
                               object_offset=(dx, dy, dyaw) if dz == 0.0 else (dx, dy, dyaw, dz),
                               **({"moving": moving} if moving else {}))
