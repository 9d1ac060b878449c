"""Executes a ``kind: search`` phase (thesis ch. 5): follow a planned search path under impedance
control, pressing down, until the peg drops into the hole.

The phase dict::

    {"kind": "search", "name": "search",
     "search": SearchLearner.to_dict(),            # distribution + pose-invariant dynamics, search frame
     "plan": {"method": "tshix", "n_samples": 200, "n_shells": 4, "seed": 0, "duration": 30.0, ...},   # planner settings
     "path": [[dx, dy(, dyaw)], ...],              # optional: a precomputed path in the search frame
     "execution": {...}}                            # optional, keys of DEFAULT_SEARCH_EXECUTION

At :meth:`SearchController.reset` the path is planned (or the given one taken) in the **search frame** =
relative to the start pose (x, y of the TCP, and its yaw about world z in 3-D) and timed at ``speed``
(``lmc_learning.search.sample_path``). The path clock starts at the first contact with the surface
(``F_z >= contact_force``), as the search frame of the demonstrations does. The law (eq. 2.3 with the
feed-forward of eq. 5.3)::

    F_xy = K_xy (x_d(t) - x) - D_xy v + F_f,xy          x_d(t): the timed path, moving equilibrium
    F_z  = min(F_f,z, -min_press) - press - D_z v_z        no stiffness along z: a pure press
    T    = K_o e_R(q_d(t)) - D_o w + T_f                   q_d: start orientation (+ planned yaw in 3-D)

``F_f, T_f = E[a | Δs]`` from ``PoseInvariantDynamics`` for the planned Δs over its ``dt``
(:func:`lmc_learning.search.feedforward_along`). Once the TCP has sunk ``drop_depth`` below the contact
height the equilibrium stops (it takes the TCP's x, y) so the spring does not drag the peg out of the hole;
in 3-D (x, y, yaw) the path clock and the planned yaw go on meanwhile: the bore is found but a key/pin may
still stand on the top face (``plug_socket``), so the rotation search continues with x, y held.

**Staged 3-D search** (``plan.staged: true``, d = 3; "translation first, rotation after a pin touches", as
the thesis saw people do): the path is planned by the method over the x-y marginal of the distribution at
the start yaw; once the TCP sinks (the bore is found, a key stands on the top face) x, y are held and the yaw
follows :func:`lmc_learning.search.yaw_sweep` about the rotation components' yaw
(:func:`~lmc_learning.search.rotation_prior`) at ``yaw_speed``, back and forth between the outermost
amplitudes once the sweep is over. Without it (default) the planned 3-D path's yaw goes on while x, y are held.

Termination: ``goal`` -- the TCP is ``goal_depth`` below the contact height; ``timeout`` -- ``timeout`` s in
the phase, or the path is over (plus ``end_grace`` s) without a drop: a reported failure, never a hang.
After ``done`` the controller holds x, y and keeps pressing.
"""
from __future__ import annotations

import numpy as np

from lmc_control.execution import DEFAULT_EXECUTION, check_execution_value, lmc_overrides
from lmc_control.impedance import check_gain, impedance_torque, saturate
from lmc_control.lmc_controller import LMCController
from lmc_learning.search import (DEFAULT_SPEED, METHODS, SearchLearner, feedforward_along, plan,
                                 rotation_prior, sample_path, yaw_sweep)
from lmc_msgs_py.policy import EXECUTION_BOUNDS
from lmc_msgs_py.rotations import quat_multiply, quat_normalize, tool_yaw

DEFAULT_SEARCH_EXECUTION = {
    "speed": 0.01,  # m/s along the path (every method the same)
    "yaw_speed": 0.2,  # rad/s (3-D)
    "stiffness": 1000.0,  # N/m, K_xy (isotropic in x, y)
    "damping": 60.0,  # N s/m, D_xy
    "damping_z": 60.0,  # N s/m, D_z
    "rot_stiffness": 20.0,  # N m/rad, K_o (about the tool axis too, in 3-D the planned yaw)
    "rot_damping": 1.0,  # N m s/rad
    "min_press": 8.0,  # N, at least this much push down (the feed-forward's -F_z is usually ~10 N)
    "press": 0.0,  # N, extra push down on top of the feed-forward
    "use_feedforward": 1.0,  # 1 = add F_f, T_f of eq. 5.3; 0 = none (ablation)
    "contact_force": 2.0,  # N, F_z from here on is contact (starts the path clock)
    "drop_depth": 0.001,  # m below the contact height: the peg is dropping, the equilibrium stops
    "goal_depth": 0.005,  # m below the contact height: success ("goal")
    "timeout": 35.0,  # s in the phase -> "timeout"
    "end_grace": 1.0,  # s after the path ends -> "timeout"
    "force_limit": 30.0,  # N
    "torque_limit": 3.0,  # N m
    "max_dt": 0.05,  # s
}
"""Execution settings of a search phase and their defaults."""

REASONS = ("goal", "timeout")


def search_execution_params(phase, **overrides):
    """Defaults < ``phase['execution']`` < ``overrides`` (None = not set); ValueError on unknown keys."""
    params = dict(DEFAULT_SEARCH_EXECUTION)
    for where, source in (("execution", phase.get("execution") or {}), ("override", overrides)):
        for key, value in source.items():
            if value is None:
                continue
            if key not in DEFAULT_SEARCH_EXECUTION:
                raise ValueError(f"{where}.{key}: unknown search execution setting; valid: "
                                 f"{sorted(DEFAULT_SEARCH_EXECUTION)}")
            if key in EXECUTION_BOUNDS:  # the settings it shares with an LMC phase: the same bounds
                params[key] = check_execution_value(key, value, f"{where}.{key}")
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value) \
                    or value < 0:
                raise ValueError(f"{where}.{key}: expected a finite number >= 0, got {value!r}")
            params[key] = float(value)
    if params["speed"] <= 0:
        raise ValueError("execution.speed: expected a positive speed (m/s)")
    return params


def _yaw_quat(yaw):
    # lmc_msgs_py.rotations.yaw_quat gives the same bits (checked on 20,000 angles) but takes ~22 us on a
    # scalar against ~2 us here, and this runs every control tick of a 3-D search.
    return np.array([0.0, 0.0, np.sin(0.5 * yaw), np.cos(0.5 * yaw)])


class SearchController:
    """One search phase; the interface of :class:`lmc_control.lmc_controller.LMCController`.

    Parameters
    ----------
    policy_phase : dict
        ``kind: search`` phase (see the module doc).
    **overrides
        Keys of :data:`DEFAULT_SEARCH_EXECUTION`; ``None`` values ignored. Keys of the LMC's execution
        settings that a search has no use for (e.g. ``leash``) are ignored too, so one override set can be
        passed to a mixed policy.

    Attributes
    ----------
    done, reason, phase_time, saturated
        As LMCController.
    learner : lmc_learning.search.SearchLearner
    path_world : array, shape (m, d) or None
        The planned path in the world frame (after reset).
    t_path, states, force_ff, torque_ff : arrays
        The timed path (search clock, s; world states) and the feed-forward along it.
    position_d : array, shape (3,)
        Equilibrium (x, y of the path; z = the TCP's).
    contact_z : float or None
        TCP height at first contact, m.
    found_time : float or None
        Phase time of the success, s.
    """

    def __init__(self, policy_phase, **overrides):
        if policy_phase.get("kind") != "search":
            raise ValueError(f"phase kind {policy_phase.get('kind')!r} is not executable by SearchController")
        if "search" not in policy_phase:
            raise ValueError("search phase: missing its 'search' block (SearchLearner.to_dict())")
        self.phase = policy_phase
        own = {k: v for k, v in overrides.items() if k in DEFAULT_SEARCH_EXECUTION or k not in DEFAULT_EXECUTION}
        self.params = search_execution_params(policy_phase, **own)
        self.learner = SearchLearner.from_dict(policy_phase["search"], "search")
        self.dim = int(self.learner.dim)
        self.plan_params = dict(policy_phase.get("plan") or {})
        method = self.plan_params.get("method", "tshix")
        if method not in METHODS:
            raise ValueError(f"search phase: plan.method {method!r} unknown; expected one of {METHODS}")
        self.method = method
        self.staged = bool(self.plan_params.get("staged", False)) and self.dim == 3
        p = self.params
        self.K = check_gain(np.diag([p["stiffness"], p["stiffness"], 0.0]), "stiffness")
        self.D = np.diag([p["damping"], p["damping"], p["damping_z"]])
        self.K_o = p["rot_stiffness"] * np.eye(3)
        self.D_o = p["rot_damping"] * np.eye(3)
        self.done, self.reason, self.saturated = False, None, False
        self.position_d = self.quat_d_xyzw = None
        self.path_world = None
        self.phase_time = 0.0
        self.contact_z = self.found_time = None

    # ------------------------------------------------------------------------------------------ plan
    def _plan(self, start_state):
        """The path in the world frame, planned from ``start_state`` (x, y[, yaw])."""
        given = self.phase.get("path")
        if given is not None:
            rel = np.asarray(given, float)
            if rel.ndim != 2 or rel.shape[1] != self.dim or len(rel) < 1:
                raise ValueError(f"search phase: path must have shape (m, {self.dim}), got {rel.shape}")
            return rel + start_state
        kw = {k: v for k, v in self.plan_params.items() if k not in ("method", "seed", "n_samples", "staged")}
        rng = np.random.default_rng(self.plan_params.get("seed", 0))
        n = int(self.plan_params.get("n_samples", 300))
        if self.method in ("tshix", "ergodic", "random"):
            kw.setdefault("duration", self.params["timeout"])
        if self.method in ("ergodic", "random"):
            kw.setdefault("speed", self.params["speed"] if self.params["speed"] else DEFAULT_SPEED)
        if self.method == "tshix" and "duration" in kw:
            kw.setdefault("speed", self.params["speed"])
        if self.staged:  # translation first: the method over the x-y marginal, at the start yaw
            if self.method == "tshix":
                kw["n_samples"] = n
            xy = plan(self.method, self.learner.distribution_.marginal([0, 1]), start_state[:2], rng, **kw)
            return np.column_stack([xy, np.full(len(xy), start_state[2])])
        return self.learner.plan(self.method, n_samples=n, rng=rng, start_xy=start_state, **kw)

    def reset(self, position, quat_xyzw, t):
        """Start the phase at the TCP pose (world) at time ``t``; plans the path from there."""
        position = np.asarray(position, float)
        self.quat0 = quat_normalize(quat_xyzw)
        self.yaw0 = float(tool_yaw(self.quat0)[0])  # the yaw the demos' search frame is taken in
        start = position[:2] if self.dim == 2 else np.array([position[0], position[1], self.yaw0])
        self.path_world = self._plan(start)
        p = self.params
        dyn = self.learner.dynamics_
        # the path timed at the dynamics' dt: feed-forward per step; the equilibrium interpolates it
        if len(self.path_world) >= 2:
            self.t_path, self.states, self.force_ff, self.torque_ff = feedforward_along(
                self.path_world, dyn, p["speed"], p["yaw_speed"])
        else:
            self.t_path, self.states = sample_path(self.path_world, dyn.dt, p["speed"], p["yaw_speed"])
            self.force_ff, self.torque_ff = dyn.predict(np.zeros((len(self.t_path), self.dim)))
        if not p["use_feedforward"]:
            self.force_ff = np.zeros_like(self.force_ff)
            self.torque_ff = np.zeros_like(self.torque_ff)
        self.path_duration = float(self.t_path[-1])
        self.position_d = position.copy()
        self.quat_d_xyzw = self.quat0.copy()
        self.t0 = self._t_last = float(t)
        self.phase_time = 0.0
        self.search_time = 0.0  # path clock (advances in contact only, from the first contact on)
        self.contact_z = self.found_time = None
        self.sinking = False
        self.sweep = None  # staged 3-D: (t_knots, yaw_knots) of the yaw sweep, from the first sinking on
        self.sweep_time = 0.0
        self.done, self.reason, self.saturated = False, None, False
        self._k = 0

    # ------------------------------------------------------------------------------------------ step
    def _path_at(self, s):
        """(state (d,), F_f (3,), T_f (3,)) on the timed path at search time ``s``."""
        t = self.t_path
        if s <= t[0]:
            return self.states[0], self.force_ff[0], self.torque_ff[0]
        if s >= t[-1]:
            return self.states[-1], self.force_ff[-1], self.torque_ff[-1]
        i = int(np.searchsorted(t, s)) - 1
        a = (s - t[i]) / (t[i + 1] - t[i])
        st = (1 - a) * self.states[i] + a * self.states[i + 1]
        return st, self.force_ff[i], self.torque_ff[i]

    def _plan_sweep(self, quat_xyzw):
        """Knots (t from the first sinking, s; world yaw, rad) of the staged yaw sweep."""
        mean, std = rotation_prior(self.learner.distribution_)
        rel = float(tool_yaw(quat_xyzw)[0]) - self.yaw0
        now = self.yaw0 + (rel + np.pi) % (2 * np.pi) - np.pi  # unwrapped next to the start yaw
        yaws = yaw_sweep(now, self.yaw0 + mean, max(std, 1e-3))
        t = np.concatenate([[0.0], np.cumsum(np.abs(np.diff(yaws)) / self.params["yaw_speed"])])
        return t, yaws

    def _sweep_at(self, s):
        """Yaw target at sweep time ``s``; after the last knot, back and forth between the last two."""
        t, y = self.sweep
        if s > t[-1]:
            period = t[-1] - t[-2]
            k, r = divmod(s - t[-1], period)
            a, b = (y[-1], y[-2]) if int(k) % 2 == 0 else (y[-2], y[-1])
            return float(a + (b - a) * r / period)
        return float(np.interp(s, t, y))

    def update(self, t, position, quat_xyzw, linear_velocity, angular_velocity, force, torque,
               force_ff=None, torque_ff=None):
        """One control step (see LMCController.update); returns the saturated wrench (6,), world, at the TCP."""
        if self.position_d is None:
            raise RuntimeError("SearchController.update() before reset()")
        p = self.params
        t = float(t)
        dt = min(max(t - self._t_last, 0.0), p["max_dt"])
        self._t_last = t
        self.phase_time = t - self.t0
        x = np.asarray(position, float)
        v = np.asarray(linear_velocity, float)
        f_meas = np.asarray(force, float)
        if self.contact_z is None and f_meas[2] >= p["contact_force"]:
            self.contact_z = float(x[2])
        depth = 0.0 if self.contact_z is None else self.contact_z - float(x[2])
        if not self.done:
            self.sinking = depth > p["drop_depth"]
            if self.contact_z is not None and (not self.sinking or (self.dim == 3 and not self.staged)):
                self.search_time += dt  # 3-D: the path's yaw goes on while x, y are held (see below)
            if self.staged and self.sinking:
                if self.sweep is None:
                    self.sweep = self._plan_sweep(quat_xyzw)
                self.sweep_time += dt
            if depth > p["goal_depth"]:
                self.done, self.reason, self.found_time = True, "goal", self.phase_time
            elif self.phase_time >= p["timeout"] or self.search_time >= self.path_duration + p["end_grace"]:
                self.done, self.reason = True, "timeout"
        state, F_f, T_f = self._path_at(self.search_time)
        F_f = np.array(F_f, float)
        T_f = np.array(T_f, float)
        if self.sinking or self.done:
            self.position_d[:2] = x[:2]  # do not drag the peg out of the hole
            F_f[:2] = 0.0
        else:
            self.position_d[:2] = state[:2]
        self.position_d[2] = x[2]
        if self.dim == 3 and not self.done:  # sinking: x, y held, the yaw search goes on (a pin touches)
            yaw = self._sweep_at(self.sweep_time) if self.staged and self.sweep is not None else state[2]
            self.quat_d_xyzw = quat_multiply(_yaw_quat(yaw - self.yaw0), self.quat0)
        force_cmd = self.K @ (self.position_d - x) - self.D @ v
        force_cmd[:2] += F_f[:2]
        force_cmd[2] += min(F_f[2], -p["min_press"]) - p["press"]
        if force_ff is not None:
            force_cmd += np.asarray(force_ff, float)
        torque_cmd = impedance_torque(quat_xyzw, angular_velocity, self.quat_d_xyzw, self.K_o, self.D_o,
                                      None if self.sinking or self.done else T_f)
        if torque_ff is not None:
            torque_cmd += np.asarray(torque_ff, float)
        f, sf = saturate(force_cmd, p["force_limit"])
        tq, st = saturate(torque_cmd, p["torque_limit"])
        self.saturated = sf or st
        return np.concatenate([f, tq])


def search_controller_factory(phase, **overrides):
    """The controller of one phase by its kind, the ``controller_factory`` of a policy with a search phase
    (:func:`lmc_control.runner.default_controller_factory`): ``kind: search`` gets a :class:`SearchController`
    (with all overrides: it ignores the LMC's), every other phase an
    :class:`~lmc_control.lmc_controller.LMCController` with the LMC's own overrides only
    (:func:`lmc_control.execution.lmc_overrides`), so one override set serves a mixed policy."""
    if phase.get("kind", "lmc") == "search":
        return SearchController(phase, **overrides)
    return LMCController(phase, **lmc_overrides(overrides))
