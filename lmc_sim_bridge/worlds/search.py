"""Worlds for the blindfolded search, no chamfer, the hole's pose unknown per trial: ``peg_hole_search``
(find a hole in a plate, x and y) and ``plug_socket`` (find a keyed socket, x, y and yaw), with the
distributions their hole offsets are drawn from."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from lmc_msgs_py.rotations import quat_from_axis_angle, quat_multiply_tuple
from lmc_sim_bridge.worlds.base import (TASK_X, TOOL_DOWN, Body, StartRegion, ToolSpec, WorldSpec, bore_wall,
                                        records_params, sub3, wrap_angle)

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
        rel = sub3([float(v) for v in position_world], g["hole_center"])
        return math.hypot(rel[0], rel[1]) < g["hole_radius"] and -rel[2] > g["goal_depth"]


def _rotated_cov(std, angle_deg):
    """2x2 covariance (nested tuples, m^2) with principal stds ``std`` (m), its first axis ``angle_deg`` from
    world x."""
    a = math.radians(angle_deg)
    c, s = math.cos(a), math.sin(a)
    r = np.array([[c, -s], [s, c]])
    cov = r @ np.diag(np.square(std)) @ r.T
    return tuple(tuple(float(v) for v in row) for row in cov)


def _default_cov():
    sx, sy = SEARCH_OFFSET_STD
    c = SEARCH_OFFSET_CORR * sx * sy
    return ((sx * sx, c), (c, sy * sy))


#: hole-position priors of the search worlds (the ``prior`` world option): a Gaussian mixture of the hole
#: offset from the nominal hole, ``((weight, mean (m), cov (m^2)), ...)``, each component cut off at
#: ``SEARCH_OFFSET_MAX_SIGMA`` of its own Mahalanobis radius.
#:
#: * ``default`` -- std 8 mm along x, 6 mm along y, correlation 0.3;
#: * ``anisotropic`` -- std 16 mm and 4 mm (ratio 4) along axes turned 30 degrees from x: a hole known well
#:   across a slot and poorly along it;
#: * ``bimodal`` -- two candidate positions 24 mm apart along x, std 3 mm each: demonstrations made on two
#:   fixtures;
#: * ``wide`` -- the default's stds doubled (four times the area to cover in the same budget).
SEARCH_PRIORS = {
    "default": ((1.0, (0.0, 0.0), _default_cov()),),
    "anisotropic": ((1.0, (0.0, 0.0), _rotated_cov((0.016, 0.004), 30.0)),),
    "bimodal": ((0.5, (-0.012, 0.0), _rotated_cov((0.003, 0.003), 0.0)),
                (0.5, (0.012, 0.0), _rotated_cov((0.003, 0.003), 0.0))),
    "wide": ((1.0, (0.0, 0.0), tuple(tuple(4.0 * v for v in row) for row in _default_cov())),),
}


def check_prior(prior):
    """``prior`` if it names a :data:`SEARCH_PRIORS` entry, else ValueError listing them."""
    if prior not in SEARCH_PRIORS:
        raise ValueError(f"unknown search prior {prior!r}; priors: {', '.join(SEARCH_PRIORS)}")
    return prior


def search_offset_cov(prior="default"):
    """array-like 2x2 (nested tuples): covariance of the true hole around the nominal one, m^2 (of the whole
    mixture for a multi-modal ``prior``, its moments matched)."""
    comps = SEARCH_PRIORS[check_prior(prior)]
    if len(comps) == 1:
        return comps[0][2]
    w = np.array([c[0] for c in comps])
    mu = np.array([c[1] for c in comps])
    m = w @ mu
    cov = sum(wk * (np.asarray(ck) + np.outer(mk - m, mk - m)) for wk, mk, ck in zip(w, mu, (c[2] for c in comps)))
    return tuple(tuple(float(v) for v in row) for row in cov)


def search_offset_mean(prior="default"):
    """(dx, dy) mean of the hole offset under ``prior``, m."""
    comps = SEARCH_PRIORS[check_prior(prior)]
    return tuple(float(v) for v in sum(c[0] * np.asarray(c[1], float) for c in comps))


def draw_search_offset(rng, max_sigma=SEARCH_OFFSET_MAX_SIGMA, prior="default"):
    """One (dx, dy) hole (or belief) offset from the ``prior`` mixture (:data:`SEARCH_PRIORS`), each component
    cut off at ``max_sigma`` of its Mahalanobis radius, m."""
    comps = SEARCH_PRIORS[check_prior(prior)]
    # one component draws no index: the default's random stream stays what it always was
    k = 0 if len(comps) == 1 else int(rng.choice(len(comps), p=[c[0] for c in comps]))
    _, mean, cov = comps[k]
    mean, cov = np.asarray(mean, float), np.asarray(cov, float)
    inv = np.linalg.inv(cov)
    while True:
        d = rng.multivariate_normal(np.zeros(2), cov)
        if d @ inv @ d <= max_sigma ** 2:
            return float(mean[0] + d[0]), float(mean[1] + d[1])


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


@records_params
def make_peg_hole_search(mu=0.2, top_z=0.10, peg_radius=0.0165, peg_length=0.080, clearance=0.00025,
                         depth=0.035, n_segments=32, wall=0.015, plate_half=0.09, goal_depth=0.005,
                         prior="default"):
    """A plate with a round hole and **no chamfer** (radius peg_radius + clearance, ``depth`` deep), for the
    blindfolded search: ``n_segments`` wall boxes tangent to the hole circle reaching the top face, a square
    plate (``plate_half`` m half size) framing them, a floor. Tool: a flat-ended cylinder peg of the same
    radius as in ``peg_hole`` (the capsule's round tip would centre itself from 16 mm away, no search
    needed); TCP = the centre of its end face. Success: the end face more than ``goal_depth`` below the top
    face, inside the hole. The true hole position of a trial is an ``object_offset`` (see
    :func:`draw_search_offset`), drawn from ``prior`` (:data:`SEARCH_PRIORS`), which the search teacher's
    demonstrations follow too."""
    check_prior(prior)
    tool = ToolSpec(kind="flat_peg", tcp_offset=peg_length, radius=peg_radius)
    c = (TASK_X, 0.0, top_z)
    r_in = peg_radius + clearance
    half_ang = math.pi / n_segments
    rgba = (0.55, 0.6, 0.7, 1)
    bodies = []
    for k in range(n_segments):
        bodies.append(bore_wall(c, r_in, wall, n_segments, 2 * math.pi * k / n_segments, -depth, 0.0, rgba))
    bodies += _plate_frame(c, r_in, wall, plate_half, depth, rgba)
    return _SearchWorldSpec(
        name="peg_hole_search", bodies=tuple(bodies), mu=mu, tool=tool,
        geometry={"kind": "peg_hole_search", "hole_center": c, "hole_axis": (0.0, 0.0, -1.0),
                  "hole_radius": r_in, "peg_radius": peg_radius, "clearance": clearance, "depth": depth,
                  "goal_depth": goal_depth, "pivot": c, "n_segments": n_segments, "top_z": top_z,
                  "nominal_hole": c, "plate_half": plate_half, "prior": prior,
                  "offset_std": SEARCH_OFFSET_STD, "offset_corr": SEARCH_OFFSET_CORR},
        start=StartRegion((TASK_X, 0.0, top_z + 0.01), (0.0, 0.0, 0.0)),
        success="peg end face inside the hole, more than goal_depth below the plate's top face",
        description="search: flat plate with a 16.75 mm hole, no chamfer, flat 16.5 mm peg (0.25 mm clearance); "
                    "hole position unknown (object_offset per trial)")


# ------------------------------------------------------------------------ plug_socket: the 3-D search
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


def draw_plug_offset(rng, max_sigma=SEARCH_OFFSET_MAX_SIGMA, yaw_std=PLUG_YAW_STD, prior="default"):
    """One (dx, dy, dyaw) socket (or belief) offset: (dx, dy) as :func:`draw_search_offset`, dyaw from
    N(0, yaw_std^2) within ``max_sigma`` std (m, m, rad)."""
    dx, dy = draw_search_offset(rng, max_sigma, prior)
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
        rel = sub3([float(v) for v in position_world], g["hole_center"])
        return math.hypot(rel[0], rel[1]) < g["hole_radius"] and -rel[2] > g["goal_depth"]


@records_params
def make_plug_socket(mu=0.2, top_z=0.10, peg_radius=0.0165, peg_length=0.080, clearance=0.00025,
                     depth=0.035, n_segments=32, wall=0.015, plate_half=0.09, goal_depth=0.005,
                     key_low=0.003, key_length=0.004, key_half_width=0.001, key_half_height=0.002,
                     slot_segments=3, slot_yaw_deg=180.0, prior="default"):
    """A keyed plug and socket, no chamfer, for the 3-D (x, y, yaw) blindfolded search.

    The socket is ``peg_hole_search``'s plate and bore (radius peg_radius + clearance, ``depth`` deep) with a
    **keyway**: the ``slot_segments`` wall segments centred on azimuth ``slot_yaw_deg`` (world, about +z;
    180 = facing the robot, as ``coupler``) end ``keyway_depth`` below the top face instead of at it. The
    plug (:class:`KeyedPegSpec`, tool kind ``keyed_peg``): the flat 16.5 mm peg with a 4 mm key along its +x,
    ``key_low`` above its end face. Finding the bore (2 translations) lets the end face sink ``key_low``, until
    the key stands on the top face ("a pin touches"); only turning the key over the keyway (1 rotation)
    lets it go deeper than ``goal_depth``. Success: end face inside the bore, more than ``goal_depth`` below
    the top face. A trial's socket pose is an ``object_offset`` (dx, dy, dyaw) (:func:`draw_plug_offset`);
    the key is aligned at a tool yaw of ``slot_yaw`` + dyaw (``geometry["slot_half_yaw"]``: the tolerance);
    (dx, dy) follow ``prior`` (:data:`SEARCH_PRIORS`)."""
    check_prior(prior)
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
        in_slot = abs(wrap_angle(rel)) < (half_slot * 2 * half_ang) - 1e-9
        z_top = -keyway_depth if in_slot else 0.0
        bodies.append(bore_wall(c, r_in, wall, n_segments, ang, -depth, z_top, key_rgba if in_slot else rgba))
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
                  "nominal_hole": c, "plate_half": plate_half, "slot_yaw": slot_yaw, "prior": prior,
                  "slot_half_yaw": slot_half_yaw, "keyway_depth": keyway_depth, "key_low": key_low,
                  "offset_std": SEARCH_OFFSET_STD, "offset_corr": SEARCH_OFFSET_CORR,
                  "yaw_std": PLUG_YAW_STD, "rotation_axis": (0.0, 0.0, 1.0)},
        start=StartRegion((TASK_X, 0.0, top_z + 0.01), (0.0, 0.0, 0.0),
                          quat_multiply_tuple(quat_from_axis_angle((0, 0, 1), slot_yaw), TOOL_DOWN)),
        success="plug end face inside the bore, more than goal_depth below the top face (key in the keyway)",
        description="3-D search: keyed flat 16.5 mm plug (4 mm x 2 mm key 3 mm above the end face), bore with a "
                    "keyway, no chamfer; socket pose (x, y, yaw) unknown (object_offset per trial)")
