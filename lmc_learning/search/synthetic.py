"""Synthetic blindfolded search demonstrations, for tests and quick benchmarks of :mod:`lmc_learning.search`
(the physics check is the simulator's job; the kinematic trial model is :mod:`lmc.bench.search_kinematic`).

The teacher model: the start is the hole plus an offset drawn from ``N(0, offset_cov)`` (the teacher does
not know where the hole is, only roughly how far it can be). From the start the teacher descends onto the
plate, presses down with a roughly constant force and wanders; the wander is underdamped Langevin
dynamics whose stationary distribution is ``N(start, offset_cov)`` - a person sweeping back and forth over
the region they believe holds the hole - until the tool passes within ``capture_radius`` of the hole, where
the peg drops in. Friction is Coulomb, opposing the motion.

Frames and units: world frame, m, N, N m, rad; quaternions (x, y, z, w), tool pointing down (world -z).
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from lmc_msgs_py.demo import Demo

from .timing import check_in_workspace

#: nominal hole position (world x, y, m) and plate height (m) of the synthetic scene
NOMINAL_HOLE_XY = (0.55, 0.0)
SURFACE_Z = 0.10
#: default hole-offset uncertainty: std 4 mm along x, 2.5 mm along y, correlated 0.3
DEFAULT_OFFSET_COV = np.array([[4e-3 ** 2, 0.3 * 4e-3 * 2.5e-3], [0.3 * 4e-3 * 2.5e-3, 2.5e-3 ** 2]])
#: default workspace (world x-y box, m)
DEFAULT_WORKSPACE = (np.array([0.3, -0.3]), np.array([0.8, 0.3]))


def tool_down_quat(yaw):
    """Quaternions (x, y, z, w) of a tool pointing down (world -z) with the given yaw about world z.

    Parameters
    ----------
    yaw : array, shape (n,)
        rad.

    Returns
    -------
    quat_xyzw : array, shape (n, 4)
    """
    yaw = np.atleast_1d(np.asarray(yaw, dtype=float))
    return (Rotation.from_euler("z", yaw[:, None]) * Rotation.from_euler("x", np.pi)).as_quat()


def offset_covariance(dim=2, yaw_std=0.08, cov_xy=None):
    """array, shape (dim, dim): the hole-offset covariance (m², and rad² for yaw in 3-D)."""
    cxy = DEFAULT_OFFSET_COV if cov_xy is None else np.asarray(cov_xy, dtype=float)
    if dim == 2:
        return cxy.copy()
    out = np.zeros((3, 3))
    out[:2, :2] = cxy
    out[2, 2] = yaw_std ** 2
    return out


def draw_holes(n, rng, nominal=NOMINAL_HOLE_XY, offset_cov=None, nominal_yaw=0.0):
    """Hole poses drawn around the nominal one.

    Parameters
    ----------
    n : int
    rng : numpy.random.Generator
    nominal : array, shape (2,)
        World x, y, m.
    offset_cov : array, shape (d, d) or None
        d = 2 (x, y) or 3 (x, y, yaw); None = :data:`DEFAULT_OFFSET_COV`.
    nominal_yaw : float
        rad (3-D).

    Returns
    -------
    holes : array, shape (n, d)
        World (x, y[, yaw]).
    """
    cov = DEFAULT_OFFSET_COV if offset_cov is None else np.asarray(offset_cov, dtype=float)
    d = len(cov)
    centre = np.asarray(nominal, dtype=float)[:2]
    if d == 3:
        centre = np.append(centre, nominal_yaw)
    return centre + rng.multivariate_normal(np.zeros(d), cov, size=n)


def make_search_demo(rng, hole, start, offset_cov, capture_radius=1e-3, yaw_tolerance=0.05,
                     speed_rms=8e-3, damping=1.0, rate_hz=100.0, normal_force=10.0, friction=0.3,
                     force_noise=0.5, max_duration=120.0, drop_depth=10e-3, approach_height=0.02,
                     surface_z=SURFACE_Z, name="synthetic-search"):
    """One blindfolded search demonstration.

    Parameters
    ----------
    rng : numpy.random.Generator
    hole : array, shape (d,)
        True hole pose, world (x, y[, yaw]), m[, rad]; unknown to the teacher.
    start : array, shape (d,)
        Where the teacher touches down, world.
    offset_cov : array, shape (d, d)
        The teacher's belief of where the hole is relative to the start; the wander's stationary
        covariance.
    capture_radius : float
        The peg drops when the tool passes within this of the hole, m.
    yaw_tolerance : float
        ... and (3-D) its yaw is within this of the hole's, rad.
    speed_rms : float
        RMS translational speed of the wander, m/s.
    damping : float
        Langevin damping, 1/s (velocity correlation time ``1 / damping``).
    rate_hz : float
    normal_force : float
        Mean pressing force, N.
    friction : float
        Coulomb coefficient.
    force_noise : float
        Std of the force noise, N (torque noise is 2 % of it, N m).
    max_duration : float
        The teacher gives up after this long searching, s (``meta["found"]`` False).
    drop_depth : float
        How far the peg sinks after capture, m.
    approach_height : float
        Free-space descent before the touch-down, m.
    surface_z : float
        Plate height, m.
    name : str

    Returns
    -------
    demo : lmc_msgs_py.demo.Demo
        ``meta``: ``hole``, ``start``, ``found``, ``search_time`` (s), ``capture_radius``.
    """
    hole = np.asarray(hole, dtype=float)
    start = np.asarray(start, dtype=float)
    d = len(hole)
    dt = 1.0 / rate_hz
    chol = np.linalg.cholesky(np.asarray(offset_cov, dtype=float))
    sig_xy = np.sqrt(np.trace(np.asarray(offset_cov)[:2, :2]) / 2.0)
    omega = speed_rms / sig_xy  # whitened-coordinate "spring" frequency, 1/s
    yaw0 = start[2] if d == 3 else 0.0

    # 1. free-space descent above the start (no contact force)
    n_app = int(round(1.0 / dt))
    z_app = np.linspace(surface_z + approach_height, surface_z, n_app, endpoint=False)
    xy_app = np.repeat(start[None, :2], n_app, axis=0)
    yaw_app = np.full(n_app, yaw0)
    f_app = rng.normal(0.0, 0.05, size=(n_app, 3))

    # 2. wander on the plate until capture
    w = np.zeros(d)
    v = np.zeros(d)
    states, found = [start.copy()], False
    n_max = int(max_duration / dt)
    for _ in range(n_max):
        v += (-omega ** 2 * w - damping * v) * dt + np.sqrt(2 * damping * dt) * omega * rng.normal(size=d)
        w = w + v * dt
        s = start + chol @ w
        states.append(s)
        hit = np.linalg.norm(s[:2] - hole[:2]) <= capture_radius
        if d == 3:
            hit = hit and abs(s[2] - hole[2]) <= yaw_tolerance
        if hit:
            found = True
            break
    states = np.asarray(states)
    n_s = len(states)
    vel = np.gradient(states[:, :2], dt, axis=0)
    speed = np.linalg.norm(vel, axis=1, keepdims=True)
    v_hat = np.where(speed > 1e-5, vel / np.maximum(speed, 1e-12), 0.0)
    f_n = normal_force + rng.normal(0.0, force_noise, size=(n_s, 1))
    f_xy = -friction * f_n * v_hat + rng.normal(0.0, force_noise * 0.2, size=(n_s, 2))
    f_search = np.hstack([f_xy, f_n])

    # 3. drop into the hole (only if found): sink by drop_depth in 0.3 s, force ~ 0
    n_drop = int(round(0.3 / dt)) if found else 0
    z_drop = surface_z - drop_depth * np.linspace(0, 1, n_drop + 1)[1:]
    xy_drop = np.repeat(hole[None, :2], n_drop, axis=0)
    yaw_drop = np.full(n_drop, hole[2] if d == 3 else 0.0)
    f_drop = rng.normal(0.0, 0.1, size=(n_drop, 3))

    xy = np.vstack([xy_app, states[:, :2], xy_drop])
    z = np.concatenate([z_app, np.full(n_s, surface_z), z_drop])
    yaw = np.concatenate([yaw_app, states[:, 2] if d == 3 else np.zeros(n_s), yaw_drop])
    force = np.vstack([f_app, f_search, f_drop])
    n = len(z)
    torque = rng.normal(0.0, 0.02 * force_noise, size=(n, 3))
    phase = np.concatenate([np.zeros(n_app, int), np.ones(n_s, int), np.full(n_drop, 2, int)])
    return Demo(t=np.arange(n) * dt, position_world=np.column_stack([xy, z]), quat_xyzw=tool_down_quat(yaw),
                force_world=force, torque_world=torque, phase=phase, name=name,
                meta={"hole": hole.tolist(), "start": start.tolist(), "found": bool(found),
                      "search_time": (n_s - 1) * dt, "capture_radius": capture_radius,
                      "synthetic": "blindfolded search"})


def make_search_demos(n_demos=12, rng=None, nominal=NOMINAL_HOLE_XY, offset_cov=None, dim=2, yaw_std=0.08,
                      workspace=DEFAULT_WORKSPACE, **kwargs):
    """Several blindfolded search demonstrations with varied starts around a fixed hole.

    The hole stays at ``nominal``; each start is the hole minus an offset drawn from ``N(0, offset_cov)``,
    so in each demo's search frame the hole sits where the trial holes will be drawn.

    Parameters
    ----------
    n_demos : int
    rng : numpy.random.Generator or None
        None = ``default_rng(0)``.
    nominal : array, shape (2,)
        World hole position, m.
    offset_cov : array, shape (dim, dim) or None
        None = :func:`offset_covariance` (``dim``, ``yaw_std``).
    dim : {2, 3}
    yaw_std : float
        rad, for the default 3-D covariance.
    workspace : (lo, hi) or None
        World x-y box, m; the hole and every start must lie inside.
    **kwargs
        Forwarded to :func:`make_search_demo`.

    Returns
    -------
    demos : list of lmc_msgs_py.demo.Demo

    Raises
    ------
    ValueError
        The hole or a start outside the workspace.
    """
    rng = np.random.default_rng(0) if rng is None else rng
    cov = offset_covariance(dim, yaw_std) if offset_cov is None else np.asarray(offset_cov, dtype=float)
    if cov.shape != (dim, dim):
        raise ValueError(f"offset_cov: expected shape ({dim}, {dim}), got {cov.shape}")
    hole = np.asarray(nominal, dtype=float)[:2]
    if dim == 3:
        hole = np.append(hole, 0.0)
    if workspace is not None:
        check_in_workspace(hole[:2], workspace, "hole")
    demos = []
    for i in range(n_demos):
        start = hole - rng.multivariate_normal(np.zeros(dim), cov)
        if workspace is not None:
            check_in_workspace(start[:2], workspace, f"start of demo {i}")
        demos.append(make_search_demo(rng, hole, start, cov, name=f"synthetic-search-{i:02d}", **kwargs))
    return demos
