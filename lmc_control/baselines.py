"""Baselines for the convergence benchmark, all under the same impedance law and limits as the LMC.

* ``replay`` -- classic record-and-replay: the demonstrated pose trajectory, taken relative to its own start
  and replayed from the new start, as a time-indexed equilibrium trajectory (:class:`ReplayController`).
* ``dmp`` -- a Cartesian DMP (``movement_primitives.dmp.CartesianDMP``) imitating the demonstrations (weights
  averaged over them, each resampled to their mean duration), goal = the demonstrated end pose, rolled out
  open loop from the new start as the equilibrium trajectory (:class:`DMPController`).
* ``stiff`` -- the LMC's directions and speeds with stiffness on every axis (:func:`stiffen_phase`,
  :class:`StiffController`): what compliance buys.
* ``replay+compliance``, ``dmp+compliance`` -- the same references tracked with the policy phase's *learned*
  stiffness and damping (soft along its compliant axes) instead of stiff gains: the strongest fair version
  of a trajectory method, given the compliance LMC learned; what remains of LMC's advantage is its learned
  direction (the equilibrium moves along the intended direction from wherever the tool is).
* ``dmp-oracle`` -- ``dmp+compliance`` whose goal is moved with the task object (the trial's perturbation,
  which no real method knows): a ceiling, labelled as an oracle.

The trajectory baselines use the stiffened gains of the policy phase (a trajectory needs stiffness on every
axis to be followed) unless ``compliance`` is set, its damping and its ``force_limit`` / ``torque_limit`` /
``timeout`` / stall settings.
They end with ``goal`` when the trajectory is over and the TCP has settled (slower than the stall speeds for
``stall_time``), ``stalled`` when stuck in contact before that, or ``timeout``.
"""
from __future__ import annotations

import copy

import numpy as np

from lmc_control.execution import execution_params
from lmc_control.impedance import check_gain, impedance_wrench, nullspace_projector
from lmc_control.lmc_controller import LMCController, is_stall_sample, motion_gains, saturate_wrench
from lmc_msgs_py.rotations import continuous_quaternions, quat_conjugate, quat_multiply, quat_normalize

DEFAULT_FILL_STIFFNESS = {"translation": 500.0, "rotation": 10.0}
"""N/m and N m/rad put on compliant axes by :func:`stiffen_phase` when the phase has no stiffness at all."""


def stiffen_phase(phase, stiffness_f=None, stiffness_o=None):
    """The ``stiff`` transform: a copy of a policy phase with stiffness on its compliant axes too.

    ``K' = K + k P_c`` with ``P_c`` the projector onto the compliant axes and ``k`` the given value, else the
    largest eigenvalue of ``K``, else :data:`DEFAULT_FILL_STIFFNESS`. ``compliant_axes`` becomes empty.

    Parameters
    ----------
    phase : dict
        ``policy['phases'][i]`` (not modified).
    stiffness_f, stiffness_o : float, optional
        N/m and N m/rad to put on the compliant translational / rotational axes.

    Returns
    -------
    phase : dict
    """
    out = copy.deepcopy(phase)
    for part, fill in (("translation", stiffness_f), ("rotation", stiffness_o)):
        block = out[part]
        K = check_gain(block["stiffness"], f"{part}.stiffness")
        P = nullspace_projector(np.asarray(block.get("compliant_axes") or [], float).reshape(-1, 3))
        if fill is None:
            fill = float(np.linalg.eigvalsh(K).max()) or DEFAULT_FILL_STIFFNESS[part]
        block["stiffness"] = (K + fill * P).tolist()
        block["compliant_axes"] = []
    return out


class StiffController(LMCController):
    """:class:`LMCController` on :func:`stiffen_phase` of the phase (same constructor and API)."""

    def __init__(self, policy_phase, stiffness_f=None, stiffness_o=None, **overrides):
        super().__init__(stiffen_phase(policy_phase, stiffness_f, stiffness_o), **overrides)


def interpolate_pose(t_query, t, position, quat_xyzw):
    """Pose at ``t_query`` on a sampled trajectory (linear in position, normalised lerp in orientation).

    Parameters
    ----------
    t_query : float
        s; clamped to ``[t[0], t[-1]]``.
    t : array, shape (n,)
        Increasing sample times, s.
    position : array, shape (n, 3)
    quat_xyzw : array, shape (n, 4)
        Sign-continuous (see :func:`lmc_msgs_py.rotations.continuous_quaternions`).

    Returns
    -------
    position : array, shape (3,)
    quat_xyzw : array, shape (4,)
    """
    tq = float(np.clip(t_query, t[0], t[-1]))
    i = int(np.clip(np.searchsorted(t, tq, side="right") - 1, 0, len(t) - 2)) if len(t) > 1 else 0
    if len(t) == 1:
        return position[0].copy(), quat_xyzw[0].copy()
    s = (tq - t[i]) / max(t[i + 1] - t[i], 1e-12)
    p = (1 - s) * position[i] + s * position[i + 1]
    return p, quat_normalize((1 - s) * quat_xyzw[i] + s * quat_xyzw[i + 1])


class TrajectoryController:
    """A time-indexed equilibrium trajectory under the impedance law (base of the replay and DMP baselines).

    ``compliance=True`` tracks it with the policy phase's own (learned) stiffness and damping, else with
    :func:`stiffen_phase` of it. Subclasses implement ``_plan(position, quat_xyzw) -> (t, position (n, 3), quat_xyzw (n, 4))`` with ``t``
    from 0, called by :meth:`reset`. The API is that of :class:`~lmc_control.lmc_controller.LMCController`.
    """

    def __init__(self, policy_phase, compliance=False, **overrides):
        self.phase = policy_phase
        self.params = execution_params(policy_phase, **overrides)
        gains = policy_phase if compliance else stiffen_phase(policy_phase)
        self.trans = motion_gains(gains["translation"], "translation")
        self.rot = motion_gains(gains["rotation"], "rotation")
        self.done, self.reason, self.saturated, self.phase_time = False, None, False, 0.0
        self.position_d = self.quat_d_xyzw = None

    def _plan(self, position, quat_xyzw):
        raise NotImplementedError

    def reset(self, position, quat_xyzw, t):
        """Plan the trajectory from the TCP pose (world, m, xyzw) and start it at time ``t`` (s)."""
        self.traj_t, self.traj_position, self.traj_quat = self._plan(np.asarray(position, float),
                                                                      quat_normalize(quat_xyzw))
        self.t0 = float(t)
        self.phase_time = 0.0
        self.position_d, self.quat_d_xyzw = self.traj_position[0].copy(), self.traj_quat[0].copy()
        self.done, self.reason, self.saturated = False, None, False
        self._still_since = None

    def update(self, t, position, quat_xyzw, linear_velocity, angular_velocity, force, torque,
               force_ff=None, torque_ff=None):
        """As :meth:`LMCController.update`: returns the saturated wrench, shape (6,), world, at the TCP."""
        if self.position_d is None:
            raise RuntimeError(f"{type(self).__name__}.update() before reset()")
        p = self.params
        self.phase_time = float(t) - self.t0
        if not self.done:
            self.position_d, self.quat_d_xyzw = interpolate_pose(self.phase_time, self.traj_t, self.traj_position,
                                                                 self.traj_quat)
            finished = self.phase_time >= self.traj_t[-1]
            fn, tn = np.linalg.norm(force), np.linalg.norm(torque)
            still = is_stall_sample(np.linalg.norm(linear_velocity), np.linalg.norm(angular_velocity),
                                    np.inf if finished else fn, np.inf if finished else tn, True, p)
            self._still_since = (self._still_since if self._still_since is not None else t) if still else None
            if still and t - self._still_since >= p["stall_time"]:
                self.done, self.reason = True, "goal" if finished else "stalled"
            elif self.phase_time >= p["timeout"]:
                self.done, self.reason = True, "timeout"
        w = impedance_wrench(position, quat_xyzw, linear_velocity, angular_velocity, self.position_d,
                             self.quat_d_xyzw, self.trans["stiffness"], self.trans["damping"],
                             self.rot["stiffness"], self.rot["damping"], force_ff, torque_ff)
        w, self.saturated = saturate_wrench(w, p["force_limit"], p["torque_limit"])
        return w


class ReplayController(TrajectoryController):
    """Record-and-replay: demo ``demo_index``'s pose trajectory relative to its start, from the new start.

    ``x_d(s) = x_0 + (p(s) - p(0))``, ``q_d(s) = (q(s) q(0)^-1) q_0`` (the demonstrated world-frame rotation
    applied to the new start orientation), ``s`` the time since :meth:`reset`.

    Parameters
    ----------
    demos : list of lmc_msgs_py.demo.Demo
    policy_phase : dict
        Gains and limits (see the module doc).
    demo_index : int
        Which demonstration to replay.
    **overrides
        Execution settings (``lmc_control.execution.DEFAULT_EXECUTION`` keys).
    """

    def __init__(self, demos, policy_phase, demo_index=0, compliance=False, **overrides):
        super().__init__(policy_phase, compliance, **overrides)
        d = demos[demo_index]
        self.demo_t = d.t - d.t[0]
        self.demo_dp = d.position_world - d.position_world[0]
        q = continuous_quaternions(d.quat_xyzw)
        q0_inv = quat_conjugate(q[0])
        self.demo_dq = continuous_quaternions([quat_multiply(x, q0_inv) for x in q])

    def _plan(self, position, quat_xyzw):
        quats = continuous_quaternions([quat_multiply(dq, quat_xyzw) for dq in self.demo_dq])
        return self.demo_t, position + self.demo_dp, quats


def _xyzw_to_wxyz(q):
    return np.asarray(q)[..., [3, 0, 1, 2]]


def _wxyz_to_xyzw(q):
    return np.asarray(q)[..., [1, 2, 3, 0]]


class DMPController(TrajectoryController):
    """A Cartesian DMP imitating the demonstrations, goal = the demonstrated end pose.

    Parameters
    ----------
    demos : list of lmc_msgs_py.demo.Demo
    policy_phase : dict
        Gains and limits (see the module doc).
    n_weights_per_dim : int
        Forcing-term weights per dimension.
    dt : float
        s, step of the open-loop rollout (the equilibrium is interpolated between steps).
    goal_position, goal_quat_xyzw : array, optional
        Override the goal (default: mean end position of the demos; end orientation of the first demo).
    compliance : bool
        Track with the policy phase's learned gains (see :class:`TrajectoryController`).
    **overrides
        Execution settings (``lmc_control.execution.DEFAULT_EXECUTION`` keys).

    Attributes
    ----------
    execution_time_ : float
        Mean demonstration duration, s.
    """

    def __init__(self, demos, policy_phase, n_weights_per_dim=10, dt=0.01, goal_position=None,
                 goal_quat_xyzw=None, compliance=False, **overrides):
        try:
            from movement_primitives.dmp import CartesianDMP
        except ImportError as exc:  # movement-primitives declares pytransform3d only under its "all" extra
            raise ImportError(f"the dmp baseline needs movement-primitives and pytransform3d ({exc}); "
                              "pip install movement-primitives pytransform3d") from exc

        super().__init__(policy_phase, compliance, **overrides)
        self.execution_time_ = float(np.mean([d.t[-1] - d.t[0] for d in demos]))
        self.dmp = CartesianDMP(execution_time=self.execution_time_, dt=dt, n_weights_per_dim=n_weights_per_dim)
        weights = []
        grid = np.linspace(0.0, self.execution_time_, max(int(round(self.execution_time_ / dt)) + 1, 2))
        for d in demos:  # time-normalised to the mean duration, resampled on the rollout grid
            s = (d.t - d.t[0]) * (self.execution_time_ / max(d.t[-1] - d.t[0], 1e-9))
            q = continuous_quaternions(d.quat_xyzw)
            poses = [interpolate_pose(g, s, d.position_world, q) for g in grid]
            y = np.array([np.hstack([pp, _xyzw_to_wxyz(qq)]) for pp, qq in poses])
            self.dmp.imitate(grid, y)
            weights.append(self.dmp.get_weights())
        self.dmp.set_weights(np.mean(weights, axis=0))
        self.goal_position = (np.mean([d.position_world[-1] for d in demos], axis=0) if goal_position is None
                              else np.asarray(goal_position, float))
        self.goal_quat_xyzw = quat_normalize(demos[0].quat_xyzw[-1] if goal_quat_xyzw is None else goal_quat_xyzw)

    def _plan(self, position, quat_xyzw):
        goal_q = self.goal_quat_xyzw if self.goal_quat_xyzw @ quat_xyzw >= 0 else -self.goal_quat_xyzw
        self.dmp.configure(start_y=np.hstack([position, _xyzw_to_wxyz(quat_xyzw)]),
                           goal_y=np.hstack([self.goal_position, _xyzw_to_wxyz(goal_q)]))
        t, y = self.dmp.open_loop()
        return np.asarray(t, float), y[:, :3], continuous_quaternions(_wxyz_to_xyzw(y[:, 3:]))


METHODS = ("lmc", "replay", "dmp", "stiff", "replay+compliance", "dmp+compliance")
"""Methods of the convergence benchmark (its default set)."""

ORACLES = ("dmp-oracle",)
"""Methods that know what no real method knows (the trial's object perturbation): ceilings, not baselines."""

ALL_METHODS = METHODS + ORACLES


def moved_with_object(position, quat_xyzw, object_offset, pivot):
    """A pose carried along with the task object: turned by ``dyaw`` about world z through ``pivot``, then
    shifted by ``(dx, dy)`` (and ``dz`` when given).

    Parameters
    ----------
    position : array, shape (3,)
        World, m.
    quat_xyzw : array, shape (4,)
        World orientation.
    object_offset : (dx, dy, dyaw) or (dx, dy, dyaw, dz)
        m, m, rad, m (as :func:`lmc_sim_bridge.worlds.perturbed`).
    pivot : array, shape (3,)
        World, m.

    Returns
    -------
    position : array, shape (3,)
    quat_xyzw : array, shape (4,)
    """
    dx, dy, dyaw, dz = (float(v) for v in (*object_offset, 0.0)[:4])
    c, s = np.cos(dyaw), np.sin(dyaw)
    rel = np.asarray(position, float) - np.asarray(pivot, float)
    out = np.asarray(pivot, float) + np.array([c * rel[0] - s * rel[1], s * rel[0] + c * rel[1], rel[2]])
    out += (dx, dy, dz)
    qz = np.array([0.0, 0.0, np.sin(0.5 * dyaw), np.cos(0.5 * dyaw)])
    return out, quat_normalize(quat_multiply(qz, quat_xyzw))


def make_controller(method, policy_phase, demos=None, object_offset=None, pivot=None, **overrides):
    """A controller for one benchmark method (:data:`ALL_METHODS`).

    ``demos`` (list of Demo) is needed by the trajectory methods; ``object_offset`` (dx, dy, dyaw) and
    ``pivot`` (world, m) of the trial's perturbed object by ``dmp-oracle`` only (every other method ignores
    them). ValueError lists the valid methods.
    """
    if method == "lmc":
        return LMCController(policy_phase, **overrides)
    if method == "stiff":
        return StiffController(policy_phase, **overrides)
    base, _, variant = method.partition("+")
    if method == "dmp-oracle":
        base, variant = "dmp", "compliance"
    if base in ("replay", "dmp") and variant in ("", "compliance"):
        if not demos:
            raise ValueError(f"method {method!r} needs the demonstrations")
        kw = dict(overrides, compliance=variant == "compliance")
        if base == "replay":
            return ReplayController(demos, policy_phase, **kw)
        if method == "dmp-oracle":
            if object_offset is None or pivot is None:
                raise ValueError("method 'dmp-oracle' needs the trial's object_offset and the world's pivot")
            goal = np.mean([d.position_world[-1] for d in demos], axis=0)
            kw["goal_position"], kw["goal_quat_xyzw"] = moved_with_object(goal, demos[0].quat_xyzw[-1],
                                                                          object_offset, pivot)
        return DMPController(demos, policy_phase, **kw)
    raise ValueError(f"unknown method {method!r}; valid: {', '.join(ALL_METHODS)}")
