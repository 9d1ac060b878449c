"""Task worlds as data: primitive static bodies, friction, tool, task geometry, start region, success test.

A world is a :class:`WorldSpec` value; a new world is a new entry in :data:`WORLDS` (built by a small
function of its parameters so that ``get_world("valley", mu=0.4)`` rebuilds it), not a new module.
Nothing here imports pybullet: :mod:`lmc_sim_bridge.physics` turns a spec into bodies.

Frames and units: world frame (z up, the robot base at the origin), metres, radians, quaternions in
(x, y, z, w) order (PyBullet and ROS order). The tool points along its own +z; ``TOOL_DOWN`` points it
along world -z.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

TOOL_DOWN = (1.0, 0.0, 0.0, 0.0)  # quat_xyzw: 180 deg about world x, tool +z -> world -z
SQRT1_2 = math.sqrt(0.5)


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
    object_offset : (dx, dy, dyaw) applied to the task objects and geometry (m, m, rad about ``pivot``).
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
        """The success test of ``self.success`` for a TCP at ``position_world`` (3,) moving at ``speed`` m/s."""
        g = self.geometry
        p = [float(v) for v in position_world]
        if speed > max_speed:
            return False
        kind = g.get("kind")
        if kind in ("valley", "valley_slide"):
            rel = _sub(p, g["bottom_point"])
            across = _dot(rel, g["across_dir"])
            height = rel[2]
            ok = abs(across) < tol and height < g["rest_height"] + tol
            if kind == "valley_slide":
                ok = ok and _dot(_sub(p, g["goal_point"]), g["bottom_dir"]) > -0.01
            return ok
        if kind == "funnel":
            rel = _sub(p, g["hole_center"])
            return abs(rel[0]) < g["hole_half"] and abs(rel[1]) < g["hole_half"] and rel[2] < -g["goal_depth"]
        if kind == "peg_hole":
            rel = _sub(p, g["hole_center"])
            radial = math.hypot(rel[0], rel[1])
            return radial < 0.002 and -rel[2] > g["goal_depth"]
        if kind == "table":
            rel = _sub(p, g["goal_point"])
            return _dot(rel, g["slide_dir"]) > -0.005 and rel[2] < tol
        if kind == "free":
            return math.dist(p, g["goal_point"]) < 0.01
        raise ValueError(f"world {self.name!r}: no success test for kind {kind!r}")


POINT_KEYS = ("bottom_point", "goal_point", "hole_center", "pivot")
DIR_KEYS = ("bottom_dir", "across_dir", "hole_axis", "slide_dir")
DIR_LIST_KEYS = ("plate_normals", "side_normals")


def _sub(a, b):
    return [a[0] - b[0], a[1] - b[1], a[2] - b[2]]


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _quat_mul(a, b):
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz)


def _quat_axis_angle(axis, angle):
    s = math.sin(angle / 2)
    n = math.sqrt(_dot(axis, axis))
    return (axis[0] / n * s, axis[1] / n * s, axis[2] / n * s, math.cos(angle / 2))


# ----------------------------------------------------------------------------------------------- worlds
def _plate(point_on_surface, slope_dir, along_dir, normal, width, length, thickness, s_from=0.0, **kw):
    """A box plate whose top face contains ``point_on_surface`` and spans slope s in [s_from, width]."""
    s_mid = 0.5 * (s_from + width)
    c = [point_on_surface[i] + s_mid * slope_dir[i] - 0.5 * thickness * normal[i] for i in range(3)]
    # box axes: x = slope_dir, y = along_dir, z = normal -> quaternion from that rotation matrix
    q = _quat_from_axes(slope_dir, along_dir, normal)
    return Body("box", (0.5 * (width - s_from), 0.5 * length, 0.5 * thickness), tuple(c), q, **kw)


def _quat_from_axes(x, y, z):
    """quat_xyzw of the rotation whose columns are the unit vectors x, y, z (right-handed)."""
    m00, m10, m20 = x
    m01, m11, m21 = y
    m02, m12, m22 = z
    tr = m00 + m11 + m22
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        return ((m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s, 0.25 * s)
    if m00 > m11 and m00 > m22:
        s = math.sqrt(1.0 + m00 - m11 - m22) * 2
        return (0.25 * s, (m01 + m10) / s, (m02 + m20) / s, (m21 - m12) / s)
    if m11 > m22:
        s = math.sqrt(1.0 + m11 - m00 - m22) * 2
        return ((m01 + m10) / s, 0.25 * s, (m12 + m21) / s, (m02 - m20) / s)
    s = math.sqrt(1.0 + m22 - m00 - m11) * 2
    return ((m02 + m20) / s, (m12 + m21) / s, 0.25 * s, (m10 - m01) / s)


TASK_X = 0.60  # task objects sit 0.6 m in front of the robot base


def _records_params(builder):
    """Decorator: the built spec's ``params`` are the builder's arguments (defaults applied)."""
    import functools
    import inspect

    sig = inspect.signature(builder)

    @functools.wraps(builder)
    def build(*args, **kwargs):
        bound = sig.bind(*args, **kwargs)
        bound.apply_defaults()
        return dataclasses.replace(builder(*args, **kwargs), params=dict(bound.arguments))

    return build


@_records_params
def make_free(goal=(TASK_X, 0.08, 0.30), mu=0.2):
    """No bodies at all: gravity-compensated motion from the start region toward a goal point."""
    return WorldSpec(
        name="free", bodies=(), mu=mu, tool=ToolSpec(),
        geometry={"kind": "free", "goal_point": tuple(goal), "pivot": tuple(goal)},
        start=StartRegion((TASK_X, -0.05, 0.35), (0.03, 0.03, 0.02)),
        success="TCP within 10 mm of goal_point, settled",
        description="empty space (no contact): free-space motion and F/T zero checks")


@_records_params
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


@_records_params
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


@_records_params
def make_valley_slide(mu=0.2, bottom_z=0.10, width=0.12, length=0.50, thickness=0.01, slide=0.12):
    """The valley, long enough (``length`` along y) to slide ``slide`` m along the bottom."""
    return make_valley(mu=mu, bottom_z=bottom_z, width=width, length=length, thickness=thickness,
                       name="valley_slide", slide=slide)


@_records_params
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
        if _dot(_cross(slope, along), normal) < 0:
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
                           _quat_axis_angle((0, 0, 1), ang), rgba=(0.45, 0.6, 0.45, 1)))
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


def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _bore_wall(center, r_in, wall, n_segments, ang, z0, z1, rgba):
    """One straight wall box of a bore built from ``n_segments`` boxes: its inner face tangent to the circle of
    radius ``r_in`` at angle ``ang`` (rad, about world z), from ``z0`` to ``z1`` (m, relative to ``center``'s
    height), ``wall`` thick; a little wider than its share of the circle so neighbours overlap."""
    half_w = (r_in + wall) * math.tan(math.pi / n_segments) + 0.0005
    rc = r_in + 0.5 * wall
    return Body("box", (0.5 * wall, half_w, 0.5 * (z1 - z0)),
                (center[0] + math.cos(ang) * rc, center[1] + math.sin(ang) * rc, center[2] + 0.5 * (z0 + z1)),
                _quat_axis_angle((0, 0, 1), ang), rgba=rgba)


def _chamfer_face(c, r_in, chamfer, ang, half_ang, rgba):
    """One segment of a 45 deg bore chamfer at azimuth ``ang``: the face from (r_in, top - chamfer) to
    (r_in + chamfer, top), a 5 mm box behind it, ``2 half_ang`` wide (``c``: bore centre on the top face)."""
    ox, oy = math.cos(ang), math.sin(ang)
    th = 0.005
    slope = (ox * SQRT1_2, oy * SQRT1_2, SQRT1_2)
    normal = (-ox * SQRT1_2, -oy * SQRT1_2, SQRT1_2)
    mid = (c[0] + ox * (r_in + 0.5 * chamfer), c[1] + oy * (r_in + 0.5 * chamfer), c[2] - 0.5 * chamfer)
    cen = tuple(mid[i] - 0.5 * th * normal[i] for i in range(3))
    q = _quat_from_axes(slope, _cross(normal, slope), normal)
    half_wc = (r_in + chamfer) * math.tan(half_ang) + 0.0005
    return Body("box", (0.5 * chamfer * math.sqrt(2.0), half_wc, 0.5 * th), cen, q, rgba=rgba)


def _top_ring(c, r0, ang, half_ang, rgba):
    """One segment of the 5 mm thick top face around a chamfered bore, from radius ``r0`` 4 cm outward."""
    r1 = r0 + 0.04
    return Body("box", (0.5 * (r1 - r0), r1 * math.tan(half_ang) + 0.0005, 0.005),
                (c[0] + math.cos(ang) * 0.5 * (r0 + r1), c[1] + math.sin(ang) * 0.5 * (r0 + r1), c[2] - 0.005),
                _quat_axis_angle((0, 0, 1), ang), rgba=rgba)


@_records_params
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
        bodies.append(_bore_wall(c, r_in, wall, n_segments, ang, -depth, -depth + wall_z, rgba))  # straight wall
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


BUILDERS = {
    "free": make_free,
    "table": make_table,
    "valley": make_valley,
    "funnel": make_funnel,
    "peg_hole": make_peg_hole,
    "valley_slide": make_valley_slide,
}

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
        import inspect

        allowed = list(inspect.signature(BUILDERS[name]).parameters)
        bad = [k for k in overrides if k not in allowed]
        if bad:
            raise ValueError(f"world {name!r}: unknown parameter(s) {bad}; parameters: {allowed}")
        spec = BUILDERS[name](**overrides)
    else:
        spec = WORLDS[name]
    return perturbed(spec, offset) if offset is not None else spec


def _transform(point, pivot, dx, dy, c, s):
    x, y = point[0] - pivot[0], point[1] - pivot[1]
    return (pivot[0] + c * x - s * y + dx, pivot[1] + s * x + c * y + dy, point[2])


def _rotate(vec, c, s):
    return (c * vec[0] - s * vec[1], s * vec[0] + c * vec[1], vec[2])


def perturbed(spec: WorldSpec, object_offset) -> WorldSpec:
    """``spec`` with its task objects and task geometry shifted by (dx, dy) and turned by dyaw about
    ``geometry["pivot"]`` (world frame, m, rad). The start region is not moved (the teacher's start is
    relative to the world, so a perturbed world tests generalisation)."""
    if object_offset is None:
        return spec
    dx, dy, dyaw = (float(v) for v in object_offset)
    if dx == dy == dyaw == 0.0 and spec.object_offset == (0.0, 0.0, 0.0):
        return spec
    if spec.object_offset != (0.0, 0.0, 0.0):
        raise ValueError(f"world {spec.name!r} is already perturbed by {spec.object_offset}")
    pivot = spec.geometry["pivot"]
    c, s = math.cos(dyaw), math.sin(dyaw)
    qyaw = _quat_axis_angle((0, 0, 1), dyaw) if dyaw else (0.0, 0.0, 0.0, 1.0)
    bodies = []
    for b in spec.bodies:
        if b.task_object:
            b = dataclasses.replace(b, position=_transform(b.position, pivot, dx, dy, c, s),
                                    quat_xyzw=_quat_mul(qyaw, b.quat_xyzw))
        bodies.append(b)
    geom = dict(spec.geometry)
    for k in POINT_KEYS:
        if k in geom:
            geom[k] = _transform(geom[k], pivot, dx, dy, c, s)
    for k in DIR_KEYS:
        if k in geom:
            geom[k] = _rotate(geom[k], c, s)
    for k in DIR_LIST_KEYS:
        if k in geom:
            geom[k] = tuple(_rotate(v, c, s) for v in geom[k])
    return dataclasses.replace(spec, bodies=tuple(bodies), geometry=geom, object_offset=(dx, dy, dyaw))


# ------------------------------------------------------------------------------------ search worlds (issue 6)
#: hole-position uncertainty of the search worlds: std 8 mm along x, 6 mm along y, correlation 0.3 (m)
SEARCH_OFFSET_STD = (0.008, 0.006)
SEARCH_OFFSET_CORR = 0.3
#: the hole is drawn within this Mahalanobis radius of the nominal position
SEARCH_OFFSET_MAX_SIGMA = 2.5


@dataclass(frozen=True)
class _SearchWorldSpec(WorldSpec):
    """A :class:`WorldSpec` whose success test is the search's: the peg dropped into the hole.

    (A subclass, so that the base class' ``goal_reached`` stays untouched; ``dataclasses.replace`` in
    :func:`perturbed` keeps the subclass.)
    """

    def goal_reached(self, position_world, speed=0.0, tol=0.003, max_speed=0.05) -> bool:
        g = self.geometry
        if g.get("kind") != "peg_hole_search":
            return WorldSpec.goal_reached(self, position_world, speed, tol, max_speed)
        rel = _sub([float(v) for v in position_world], g["hole_center"])
        return math.hypot(rel[0], rel[1]) < g["hole_radius"] and -rel[2] > g["goal_depth"]


def search_offset_cov():
    """array-like 2x2 (nested tuples): covariance of the true hole around the nominal one, m^2."""
    sx, sy = SEARCH_OFFSET_STD
    c = SEARCH_OFFSET_CORR * sx * sy
    return ((sx * sx, c), (c, sy * sy))


def draw_search_offset(rng, max_sigma=SEARCH_OFFSET_MAX_SIGMA):
    """One (dx, dy) hole (or belief) offset from N(0, :func:`search_offset_cov`) within ``max_sigma``, m."""
    import numpy as np

    cov = np.asarray(search_offset_cov())
    inv = np.linalg.inv(cov)
    while True:
        d = rng.multivariate_normal(np.zeros(2), cov)
        if d @ inv @ d <= max_sigma ** 2:
            return float(d[0]), float(d[1])


def _plate_frame(c, r_in, wall, plate_half, depth, rgba):
    """The search plates' top face around a bore (4 boxes, 1 cm thick, their inner corners under the bore
    walls, out to ``plate_half``) and the floor disc ``depth`` below the top (``c``: bore centre on the top)."""
    a = (r_in + wall) / math.sqrt(2.0) - 0.001  # inner half size of the square frame
    assert a > r_in + 0.002
    th = 0.01
    w = 0.5 * (plate_half - a)
    out = []
    for sx, sy, hx, hy in ((1, 0, w, plate_half), (-1, 0, w, plate_half), (0, 1, a, w), (0, -1, a, w)):
        off = a + w
        out.append(Body("box", (hx, hy, 0.5 * th), (c[0] + sx * off, c[1] + sy * off, c[2] - 0.5 * th),
                        rgba=rgba))
    out.append(Body("cylinder", (r_in + 0.005, 0.01), (c[0], c[1], c[2] - depth - 0.005), rgba=rgba))
    return out


@_records_params
def make_peg_hole_search(mu=0.2, top_z=0.10, peg_radius=0.0165, peg_length=0.080, clearance=0.00025,
                         depth=0.035, n_segments=32, wall=0.015, plate_half=0.09, goal_depth=0.005):
    """A plate with a round hole and **no chamfer** (radius peg_radius + clearance, ``depth`` deep), for the
    blindfolded search: ``n_segments`` wall boxes tangent to the hole circle reaching the top face, a square
    plate (``plate_half`` m half size) framing them, a floor. Tool: a flat-ended cylinder peg of the same
    radius as in ``peg_hole`` (the capsule's round tip would centre itself from 16 mm away, no search
    needed); TCP = the centre of its end face. Success: the end face more than ``goal_depth`` below the top
    face, inside the hole. The true hole position of a trial is an ``object_offset`` (see
    :func:`draw_search_offset`)."""
    tool = ToolSpec(kind="flat_peg", tcp_offset=peg_length, radius=peg_radius)
    c = (TASK_X, 0.0, top_z)
    r_in = peg_radius + clearance
    half_ang = math.pi / n_segments
    rgba = (0.55, 0.6, 0.7, 1)
    bodies = []
    for k in range(n_segments):
        bodies.append(_bore_wall(c, r_in, wall, n_segments, 2 * math.pi * k / n_segments, -depth, 0.0, rgba))
    bodies += _plate_frame(c, r_in, wall, plate_half, depth, rgba)
    return _SearchWorldSpec(
        name="peg_hole_search", bodies=tuple(bodies), mu=mu, tool=tool,
        geometry={"kind": "peg_hole_search", "hole_center": c, "hole_axis": (0.0, 0.0, -1.0),
                  "hole_radius": r_in, "peg_radius": peg_radius, "clearance": clearance, "depth": depth,
                  "goal_depth": goal_depth, "pivot": c, "n_segments": n_segments, "top_z": top_z,
                  "nominal_hole": c, "plate_half": plate_half,
                  "offset_std": SEARCH_OFFSET_STD, "offset_corr": SEARCH_OFFSET_CORR},
        start=StartRegion((TASK_X, 0.0, top_z + 0.01), (0.0, 0.0, 0.0)),
        success="peg end face inside the hole, more than goal_depth below the plate's top face",
        description="search: flat plate with a 16.75 mm hole, no chamfer, flat 16.5 mm peg (0.25 mm clearance); "
                    "hole position unknown (object_offset per trial)")


BUILDERS["peg_hole_search"] = make_peg_hole_search
WORLDS["peg_hole_search"] = make_peg_hole_search()


# ------------------------------------------------------------------------- coupler: a rotational phase (issue 5)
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


def tool_yaw(quat_xyzw) -> float:
    """Yaw (rad) of the tool's +x axis (the lug) about world z: atan2 of its world x / y components."""
    x, y, z, w = (float(v) for v in quat_xyzw)
    return math.atan2(2 * (x * y + z * w), 1 - 2 * (y * y + z * z))


def _wrap(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


@dataclass(frozen=True)
class _CouplerWorldSpec(WorldSpec):
    """A :class:`WorldSpec` whose success test also needs the tool orientation (locked = turned to the stop).

    A subclass, as :class:`_SearchWorldSpec`, so the base class' ``goal_reached`` stays untouched; callers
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
        rel = _sub([float(v) for v in position_world], g["hole_center"])
        inserted = math.hypot(rel[0], rel[1]) < 0.002 and -rel[2] > g["goal_depth"]
        yaw = _wrap(tool_yaw(quat_xyzw) - g["slot_yaw"] - self.object_offset[2])  # relative to the slot
        return inserted and yaw > g["lock_yaw"] - g["lock_tol"]


def goal_test(spec, position_world, speed=0.0, quat_xyzw=None, angular_speed=0.0) -> bool:
    """``spec.goal_reached`` with the orientation for worlds whose test needs it (coupler), else as before."""
    if getattr(spec, "uses_orientation", False):
        return spec.goal_reached(position_world, speed, quat_xyzw=quat_xyzw, angular_speed=angular_speed)
    return spec.goal_reached(position_world, speed)


@_records_params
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
        return _bore_wall(c, r_in, wall, n_segments, ang, z0, z1, col)

    for k in range(n_segments):
        rel = 2 * math.pi * k / n_segments
        ang = slot_yaw + rel
        deg = math.degrees(_wrap(rel))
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
                          _quat_mul(_quat_axis_angle((0, 0, 1), slot_yaw), TOOL_DOWN)),
        success=("locked: peg tip on the bore axis (< 2 mm) more than depth - 3 mm deep, tool yaw (lug) "
                 "within lock_tol of the stop (lock_yaw, relative to the socket's slot), settled"),
        description="bayonet coupler: lugged 24 mm capsule peg, 0.5 mm clearance bore with a slot, a groove "
                    "and a stop; push down, then turn ~69 deg about +z to lock")


BUILDERS["coupler"] = make_coupler
WORLDS["coupler"] = make_coupler()


# ------------------------------------------------------------------ plug_socket: the 3-D search world (issue 6)
#: socket-yaw uncertainty of ``plug_socket`` (std, rad) and its cut-off (same Mahalanobis radius as x, y)
PLUG_YAW_STD = 0.20


@dataclass(frozen=True)
class KeyedPegSpec(ToolSpec):
    """A flat-ended cylinder peg (as ``kind="flat_peg"``, TCP = the end face centre) with one box key (pin)
    sticking out along the tool's +x, its lower face ``key_low`` above the end face.

    key_length : radial reach of the key beyond the peg surface, m.
    key_half_width : half size across (tangential), m; key_half_height : half size along the tool, m.
    key_low : key's lower face above the tool's end face, m.
    """

    kind: str = "keyed_peg"
    key_length: float = 0.004
    key_half_width: float = 0.001
    key_half_height: float = 0.002
    key_low: float = 0.003


def draw_plug_offset(rng, max_sigma=SEARCH_OFFSET_MAX_SIGMA, yaw_std=PLUG_YAW_STD):
    """One (dx, dy, dyaw) socket (or belief) offset: (dx, dy) as :func:`draw_search_offset`, dyaw from
    N(0, yaw_std^2) within ``max_sigma`` std (m, m, rad)."""
    dx, dy = draw_search_offset(rng, max_sigma)
    while True:
        a = float(rng.normal(0.0, yaw_std))
        if abs(a) <= max_sigma * yaw_std:
            return dx, dy, a


@dataclass(frozen=True)
class _PlugSocketWorldSpec(WorldSpec):
    """Success of ``plug_socket``: the plug's end face inside the bore, deeper than ``goal_depth`` below the
    top face (only possible with the key in the keyway). A subclass as :class:`_SearchWorldSpec`."""

    def goal_reached(self, position_world, speed=0.0, tol=0.003, max_speed=0.05) -> bool:
        g = self.geometry
        if g.get("kind") != "plug_socket":
            return WorldSpec.goal_reached(self, position_world, speed, tol, max_speed)
        rel = _sub([float(v) for v in position_world], g["hole_center"])
        return math.hypot(rel[0], rel[1]) < g["hole_radius"] and -rel[2] > g["goal_depth"]


@_records_params
def make_plug_socket(mu=0.2, top_z=0.10, peg_radius=0.0165, peg_length=0.080, clearance=0.00025,
                     depth=0.035, n_segments=32, wall=0.015, plate_half=0.09, goal_depth=0.005,
                     key_low=0.003, key_length=0.004, key_half_width=0.001, key_half_height=0.002,
                     slot_segments=3, slot_yaw_deg=180.0):
    """A keyed plug and socket, no chamfer, for the 3-D (x, y, yaw) blindfolded search.

    The socket is ``peg_hole_search``'s plate and bore (radius peg_radius + clearance, ``depth`` deep) with a
    **keyway**: the ``slot_segments`` wall segments centred on azimuth ``slot_yaw_deg`` (world, about +z;
    180 = facing the robot, as ``coupler``) end ``keyway_depth`` below the top face instead of at it. The
    plug (:class:`KeyedPegSpec`, tool kind ``keyed_peg``): the flat 16.5 mm peg with a 4 mm key along its +x,
    ``key_low`` above its end face. Finding the bore (2 translations) lets the end face sink ``key_low``, until
    the key stands on the top face ("a pin touches"); only turning the key over the keyway (1 rotation)
    lets it go deeper than ``goal_depth``. Success: end face inside the bore, more than ``goal_depth`` below
    the top face. A trial's socket pose is an ``object_offset`` (dx, dy, dyaw) (:func:`draw_plug_offset`);
    the key is aligned at a tool yaw of ``slot_yaw`` + dyaw (``geometry["slot_half_yaw"]``: the tolerance)."""
    tool = KeyedPegSpec(tcp_offset=peg_length, radius=peg_radius, key_length=key_length,
                        key_half_width=key_half_width, key_half_height=key_half_height, key_low=key_low)
    assert key_low + 0.0015 <= goal_depth, "the key must stop the plug above goal_depth"
    c = (TASK_X, 0.0, top_z)
    r_in = peg_radius + clearance
    half_ang = math.pi / n_segments
    slot_yaw = math.radians(slot_yaw_deg)
    keyway_depth = key_low + 2 * key_half_height + goal_depth + 0.004  # key bottom well clear at success
    assert keyway_depth < depth - 0.005 and key_length < wall - 0.003
    rgba, key_rgba = (0.55, 0.6, 0.7, 1), (0.75, 0.5, 0.35, 1)
    bodies = []
    half_slot = 0.5 * slot_segments
    for k in range(n_segments):
        rel = 2 * math.pi * k / n_segments
        ang = slot_yaw + rel
        in_slot = abs(_wrap(rel)) < (half_slot * 2 * half_ang) - 1e-9
        z_top = -keyway_depth if in_slot else 0.0
        bodies.append(_bore_wall(c, r_in, wall, n_segments, ang, -depth, z_top, key_rgba if in_slot else rgba))
    bodies += _plate_frame(c, r_in, wall, plate_half, depth, rgba)
    # yaw tolerance: the key (half width key_half_width at radius ~r_in) between the slot's neighbours,
    # whose inner corners sit at (half_slot + 0.5) * 2 half_ang - atan(half_w / r_in) from the slot centre
    half_w_in = (r_in + wall) * math.tan(half_ang) + 0.0005
    slot_half_yaw = ((half_slot + 0.5) * 2 * half_ang - math.atan2(half_w_in, r_in)
                     - math.asin(key_half_width / r_in))
    assert slot_half_yaw > 0.02, "keyway narrower than the key"
    return _PlugSocketWorldSpec(
        name="plug_socket", bodies=tuple(bodies), mu=mu, tool=tool,
        geometry={"kind": "plug_socket", "hole_center": c, "hole_axis": (0.0, 0.0, -1.0),
                  "hole_radius": r_in, "peg_radius": peg_radius, "clearance": clearance, "depth": depth,
                  "goal_depth": goal_depth, "pivot": c, "n_segments": n_segments, "top_z": top_z,
                  "nominal_hole": c, "plate_half": plate_half, "slot_yaw": slot_yaw,
                  "slot_half_yaw": slot_half_yaw, "keyway_depth": keyway_depth, "key_low": key_low,
                  "offset_std": SEARCH_OFFSET_STD, "offset_corr": SEARCH_OFFSET_CORR,
                  "yaw_std": PLUG_YAW_STD, "rotation_axis": (0.0, 0.0, 1.0)},
        start=StartRegion((TASK_X, 0.0, top_z + 0.01), (0.0, 0.0, 0.0),
                          _quat_mul(_quat_axis_angle((0, 0, 1), slot_yaw), TOOL_DOWN)),
        success="plug end face inside the bore, more than goal_depth below the top face (key in the keyway)",
        description="3-D search: keyed flat 16.5 mm plug (4 mm x 2 mm key 3 mm above the end face), bore with a "
                    "keyway, no chamfer; socket pose (x, y, yaw) unknown (object_offset per trial)")


BUILDERS["plug_socket"] = make_plug_socket
WORLDS["plug_socket"] = make_plug_socket()
