"""Worlds with a task object that moves: ``floating_funnel``, the funnel as one free body on a table.

The thesis aligns a free-floating object on an air bearing (§2.4): with the air on, the object slides on the
table with friction below 0.01, with it off it stands. Here the funnel of
:func:`~lmc_sim_bridge.worlds.plates.make_funnel` (four 45° plates, the square hole and its tube) stands on a
wide base plate that rests on a static table; it is free in x, y and yaw (and could tip, which its base keeps
it from). Its pose is the world's ground truth for benchmarks (:meth:`lmc_sim_bridge.physics.World.object_pose`,
the sim node's ``object_pose`` topic).

Friction: Bullet multiplies the two bodies' coefficients of a contact. The tool has 1.0, so the funnel's own
coefficient is the tool-funnel ``mu``; the table's is ``table_friction / mu``, which makes the funnel-table
contact's coefficient ``table_friction``.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from lmc_sim_bridge.worlds.base import TASK_X, Body, StartRegion, WorldSpec, records_params, sub3, success_test
from lmc_sim_bridge.worlds.plates import make_funnel

AIR_OFF, AIR_ON = 0.3, 0.005
"""Funnel-table friction coefficients with the air bearing off and on."""


@dataclass(frozen=True)
class MovingBody:
    """One rigid body with a mass, made of primitive parts.

    parts : :class:`Body` values whose ``position`` / ``quat_xyzw`` are in the body frame.
    position, quat_xyzw : initial pose of the body frame, world.
    mass : kg. com : centre of mass, body frame, m. inertia : principal moments about the COM (body axes),
        kg m^2.
    friction : the body's lateral friction coefficient.
    """

    name: str
    parts: tuple
    position: tuple
    quat_xyzw: tuple
    mass: float
    com: tuple
    inertia: tuple
    friction: float


@dataclass(frozen=True)
class FloatingWorldSpec(WorldSpec):
    """A :class:`WorldSpec` with moving bodies (``moving``); ``goal_reached`` is the static test at the
    initial object pose, :func:`goal_in_object` the test against the object where it is now."""

    moving: tuple = ()


def goal_in_object(spec, position_world, object_position, object_yaw, speed=0.0, max_speed=0.005):
    """The funnel test of ``spec`` in the frame of the moving funnel.

    Parameters
    ----------
    position_world : array, shape (3,)
        TCP, world, m.
    object_position : array, shape (3,)
        The funnel's frame origin (its hole centre at the rim), world, m.
    object_yaw : float
        Its yaw, rad.
    speed : float
        TCP speed, m/s; success needs it below ``max_speed``.
    """
    if speed > max_speed:
        return False
    rel = sub3(position_world, object_position)
    c, s = math.cos(object_yaw), math.sin(object_yaw)
    x, y = c * rel[0] + s * rel[1], -s * rel[0] + c * rel[1]
    g = spec.geometry
    return abs(x) < g["hole_half"] and abs(y) < g["hole_half"] and rel[2] < -g["goal_depth"]


@records_params
def make_floating_funnel(mass=2.0, table_friction=AIR_OFF, mu=0.2, bottom_z=0.10, hole_half=0.018, width=0.10,
                         tube_depth=0.04, base_half=0.10):
    """The funnel as one moving body of ``mass`` kg on a table, funnel-table friction ``table_friction``.

    Parameters
    ----------
    mass : float
        kg, > 0.
    table_friction : float
        Funnel-table coefficient (:data:`AIR_OFF` 0.3, :data:`AIR_ON` 0.005), >= 0.
    mu : float
        Tool-funnel coefficient, > 0.
    base_half : float
        Half size of the square base plate the funnel stands on, m.
    """
    if not mass > 0:
        raise ValueError(f"mass: expected a number > 0 kg, got {mass!r}")
    if not table_friction >= 0:
        raise ValueError(f"table_friction: expected a number >= 0, got {table_friction!r}")
    if not mu > 0:
        raise ValueError(f"mu: expected a number > 0, got {mu!r}")
    static = make_funnel(mu=mu, bottom_z=bottom_z, hole_half=hole_half, width=width, tube_depth=tube_depth)
    origin = tuple(static.geometry["hole_center"])
    parts = []
    for b in static.bodies[:-1]:  # the plates and tube walls; the small floor is replaced by the base
        parts.append(dataclasses.replace(b, position=tuple(sub3(b.position, origin)), task_object=False))
    base_thick = 0.005
    base_z = -tube_depth - 0.0005 - base_thick  # its top face carries the tube walls' bottom
    parts.append(Body("box", (base_half, base_half, base_thick), (0.0, 0.0, base_z), task_object=False,
                      rgba=(0.45, 0.6, 0.45, 1)))
    table_top = bottom_z + base_z - base_thick
    table = Body("box", (0.35, 0.35, 0.5 * table_top), (TASK_X, 0.0, 0.5 * table_top),
                 friction=table_friction / mu, task_object=False, rgba=(0.7, 0.6, 0.5, 1))
    # a plate carrying the mass (an air-bearing puck): its inertia about z dominates the yaw response
    com_z = base_z + 0.5 * tube_depth
    izz = mass * (2 * base_half ** 2) / 3.0
    ixx = mass * (base_half ** 2 / 3.0 + tube_depth ** 2 / 12.0)
    funnel = MovingBody(name="funnel", parts=tuple(parts), position=origin, quat_xyzw=(0.0, 0.0, 0.0, 1.0),
                        mass=float(mass), com=(0.0, 0.0, com_z), inertia=(ixx, ixx, izz), friction=float(mu))
    geometry = dict(static.geometry)
    geometry["kind"] = "floating_funnel"
    geometry["table_top"] = table_top
    return FloatingWorldSpec(
        name="floating_funnel", bodies=(table,), mu=mu, tool=static.tool, geometry=geometry,
        start=StartRegion((origin[0] + 0.018, origin[1], bottom_z + 0.05), (0.0, 0.0, 0.005)),
        success="TCP inside the hole of the funnel where it is now (|dx|, |dy| < hole_half in its frame), more "
                "than goal_depth below the rim, settled",
        description=f"the funnel as one free {mass:g} kg body on a table (friction {table_friction:g})",
        moving=(funnel,))


MOVING_PARAMS = {"object_mass": "mass", "table_friction": "table_friction"}
"""Sim node parameters of a world with a moving body -> the builder parameter they set."""


def moving_overrides(spec, object_mass=0.0, table_friction=-1.0):
    """Builder overrides of world ``spec`` (its default :class:`WorldSpec`) from the sim node's
    ``object_mass`` (kg, 0 = the world's default) and ``table_friction`` (-1 = the world's default).

    Returns
    -------
    overrides : dict
        For :func:`lmc_sim_bridge.worlds.get_world`; empty when both are at their defaults.

    Raises
    ------
    ValueError
        A value set for a world without a moving body, or a bad value (one line, naming the parameter and
        what it expects).
    """
    given = {}
    if object_mass != 0.0:
        if not (math.isfinite(object_mass) and object_mass > 0):
            raise ValueError(f"object_mass: expected a mass > 0 kg (0 = the world's default), got {object_mass!r}")
        given["object_mass"] = float(object_mass)
    if table_friction != -1.0:
        if not (math.isfinite(table_friction) and table_friction >= 0):
            raise ValueError(f"table_friction: expected a coefficient >= 0 (-1 = the world's default), got "
                             f"{table_friction!r}")
        given["table_friction"] = float(table_friction)
    if given and not getattr(spec, "moving", ()):
        key = next(iter(given))
        raise ValueError(f"{key}: world {spec.name!r} has no moving object; expected the default "
                         f"({'0' if key == 'object_mass' else '-1'}) or a world with one, e.g. floating_funnel")
    return {MOVING_PARAMS[k]: v for k, v in given.items()}


@success_test("floating_funnel")
def _static_test(g, p, tol):
    """The success test at the funnel's initial pose (a world whose object has not moved)."""
    rel = sub3(p, g["hole_center"])
    return abs(rel[0]) < g["hole_half"] and abs(rel[1]) < g["hole_half"] and rel[2] < -g["goal_depth"]

