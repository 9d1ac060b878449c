"""``lmc bench dual-arm``: dual-arm peg-in-hole with decentralised compliance (thesis §7.2-7.4).

Two iiwas face each other (world ``dual_arm``): the master holds a peg and moves along the insertion axis,
the slave holds the bore and is commanded to stay where it is. Each arm has its own
:class:`~lmc_control.executor_core.ExecutorCore` (one impedance controller per arm, no central controller),
driven in one process through the sim node's lockstep core (:class:`~lmc_sim_bridge.sim_core.SimCore`, the
world stepping once both arms answered the newest state), exactly as two ``lmc-executor`` processes would be.

Configurations (:data:`CONFIGS`): where each arm's centre of compliance sits and which axes are compliant

* A: master at the wrist, translation + rotation; slave stiff;
* B: master at the tooltip, translation + rotation; slave stiff;
* C: master stiff; slave at the tooltip, translation + rotation;
* D: both at the tooltip, rotation only;
* E: both at the tooltip, translation + rotation.

The compliant axes are world axes: translation along the lateral axis of the insertion plane, rotation about
its normal (the axis of the start tilt). Every trial starts the master tilted by theta about that normal,
its tip offset laterally (seeded); it succeeds when the tip is ``goal_depth`` inside the bore, < 2 mm off
its axis, both arms settled (< 5 mm/s for 0.3 s), with no contact between the arms other than peg on bore and
a peak |F| below 50 N at both sensors. Failures: ``rotation`` (the relative tilt grew past theta + 5 deg),
``jam`` (short of the goal, no progress in depth or tilt over 2 s, :data:`PROGRESS_JAM`; or, with
``jam_rule="stall"``, the master's run ended short of the goal by the executors' stall rule; or an executor
stopped on force, or the arms touched elsewhere), ``timeout`` (still progressing when the time ran out).
"""
from __future__ import annotations

import copy
import json
import math
import time
from pathlib import Path

import numpy as np

from lmc.bench.options import parse_list
from lmc.bench.stats import rate_with_ci
from lmc_control.executor_core import ExecutorCore
from lmc_learning.lmc.steps import stiffness_damping
from lmc_msgs_py.policy import new_policy, validate_policy
from lmc_msgs_py.robot_policy import check_policy_robots, policy_for_robot
from lmc_sim_bridge.worlds import get_world
from lmc_sim_bridge.worlds.dual_arm import (INSERTION_AXIS, LATERAL_AXIS, MASTER, SLAVE, TILT_AXIS,
                                            insertion_error, relative_tilt, tilted_master_quat)

ARMS = (MASTER, SLAVE)
CONFIG_NAMES = ("A", "B", "C", "D", "E")
CONFIGS = {
    "A": {MASTER: ("wrist", ("translation", "rotation")), SLAVE: None},
    "B": {MASTER: ("tooltip", ("translation", "rotation")), SLAVE: None},
    "C": {MASTER: None, SLAVE: ("tooltip", ("translation", "rotation"))},
    "D": {MASTER: ("tooltip", ("rotation",)), SLAVE: ("tooltip", ("rotation",))},
    "E": {MASTER: ("tooltip", ("translation", "rotation")), SLAVE: ("tooltip", ("translation", "rotation"))},
}
"""Per configuration and arm: (centre of compliance, compliant parts) or None (stiff on every axis)."""

THESIS_THETA_MAX = {"A": 4.0, "B": 12.0, "C": None, "D": 8.0, "E": 12.0}
"""Table 7.1: the largest start orientation error (deg) that still aligned; C failed at 4 deg."""
THESIS_AT_8 = {"B": {"time": 26.5, "master": 1.45, "slave": None}, "D": {"time": 13.0, "master": 0.64, "slave": 0.35},
               "E": {"time": 5.0, "master": 0.41, "slave": 0.18}}
"""Table 7.2 at 8 deg: time (s) and joint distance (rad) per arm."""

GAINS = {"stiffness": 500.0, "rot_stiffness": 20.0, "mass": 2.0, "inertia": 0.05, "compliant_damping": 20.0,
         "rot_compliant_damping": 0.5, "speed": 0.01}
"""The gains of every configuration: the LMC learner's defaults (:class:`lmc_learning.lmc.LMCLearner`:
N/m, N m/rad, kg, kg m^2 for critical damping on stiff axes, N s/m and N m s/rad on compliant ones) so the
hand-set configurations and the learned policy differ only in their axes; the master's speed m/s."""

PANDA_FRICTION_PHI = ((0.54615, 0.87224, 0.64068, 1.2794, 0.83904, 0.30301, 0.56489),
                      (5.1181, 9.0657, 10.136, 5.5903, 8.3469, 17.133, 10.336),
                      (0.039533, 0.025882, -0.04607, 0.036194, 0.026226, -0.021047, 0.0035526))
"""(phi_1 N m, phi_2 s/rad, phi_3 rad/s) per joint of the Franka Emika Panda's joint friction identified from
its joint-torque sensors under torque control (Gaz, Cognetti, Oliva, Robuffo Giordano, De Luca, IEEE RA-L
2019): ``tau_f = phi_1 / (1 + exp(-phi_2 (qdot + phi_3))) - phi_1 / (1 + exp(-phi_2 phi_3))``. The thesis'
dual-arm experiments ran on two Pandas."""


def sigmoid_friction_slope(phi):
    """d tau_f / d qdot at rest of the sigmoid friction model (:data:`PANDA_FRICTION_PHI`), N m s/rad.

    Parameters
    ----------
    phi : array, shape (3, n)
        phi_1 (N m), phi_2 (s/rad), phi_3 (rad/s) per joint.

    Returns
    -------
    array, shape (n,)
        ``phi_1 phi_2 e / (1 + e)^2`` with ``e = exp(-phi_2 phi_3)``.
    """
    p1, p2, p3 = (np.asarray(v, float) for v in phi)
    e = np.exp(-p2 * p3)
    return p1 * p2 * e / (1.0 + e) ** 2


FRICTION_MODELS = {
    "identified": {"joint_static_friction": 0.0,
                   "joint_viscous_friction": tuple(round(float(v), 3)
                                                   for v in sigmoid_friction_slope(PANDA_FRICTION_PHI))},
    "stick": {"joint_static_friction": (1.0, 1.0, 0.8, 0.8, 0.5, 0.3, 0.3), "joint_viscous_friction": 0.3},
}
"""``--friction on`` of both arms (RobotSpec fields), by ``--friction-model``:

* ``identified`` (default): the joint friction measured on the thesis' robot (:data:`PANDA_FRICTION_PHI`),
  linearised at rest: viscous, 0.7-2.0 N m s/rad per joint, no static friction (the identification, from
  motion, shows no breakaway torque). At the joint speeds of this task (measured: <= 0.14 rad/s) the slope
  stays within 20 % of the sigmoid.
* ``stick``: static friction as a stick constraint, (1.0, 1.0, 0.8, 0.8, 0.5, 0.3, 0.3) N m (0.3-0.75 % of
  the iiwa 14's torque limits; 1.1-3.7 times the Panda's identified Coulomb level phi_1 / 2),
  plus 0.3 N m s/rad viscous: the thesis' own explanation of C's failure, static joint friction, taken
  literally. Both chosen before any result, neither fitted to one."""

FRICTION = FRICTION_MODELS["stick"]
"""The ``stick`` model (:data:`FRICTION_MODELS`); a number ``friction`` of :func:`arm_specs` scales it."""

SUCCESS = {"radial": 0.002, "speed": 0.005, "settle": 0.3, "max_force": 50.0, "tilt_margin_deg": 5.0}
"""Success and failure thresholds: radial error m, settled speed m/s held for ``settle`` s, peak |F| N, the
tilt growth (deg) beyond the start tilt that counts as a ``rotation`` failure."""

LATERAL_OFFSET = 0.001
"""m: the tip's start offset from the bore axis is uniform within +-this along both lateral axes (inside what
the 2 mm chamfer catches)."""

MAX_TIME = 40.0
"""Sim seconds per trial (the thesis' slowest configuration took 26.5 s at 8 deg)."""

PROGRESS_JAM = {"window": 2.0, "depth": 1e-4, "tilt_deg": 0.05}
"""The bench's jam rule (``jam_rule="progress"``): short of the goal, the parts made no progress over the
last ``window`` s: the tip got less than ``depth`` m deeper and the relative tilt fell by less than
``tilt_deg`` deg. It asks whether the parts still move toward the goal, not how fast; the executors' own
stall rule (a speed rule) is then held off for the trial (``stall_time`` = the trial's time)."""

JAM_RULES = ("progress", "stall")
"""``progress``: :data:`PROGRESS_JAM` (the default); ``stall``: the executors' stall rule ends the master's
phase (slower than 3 mm/s and 0.03 rad/s for ``stall_time``, 0.5 s by default)."""


# ------------------------------------------------------------------------------------------- metrics
def link_weights(lengths):
    """Link-length weights normalised to mean 1.

    Parameters
    ----------
    lengths : array, shape (n,)
        m, the length of the link each joint moves (to the next joint, the last one to the TCP).

    Returns
    -------
    array, shape (n,)
    """
    w = np.asarray(lengths, dtype=float)
    return w / w.mean()


def joint_distances(q_path, weights):
    """Distances travelled in joint space along a path.

    Parameters
    ----------
    q_path : array, shape (T, n)
        Joint angles, rad, in time order.
    weights : array, shape (n,)
        Per-joint weights (:func:`link_weights`).

    Returns
    -------
    dict
        ``joint_dist`` = sum of ||dq||_2, ``weighted_joint_dist`` = sum of ||w * dq||_2, ``max_joint_dist``
        = sum of ||dq||_inf, all rad.
    """
    q = np.asarray(q_path, dtype=float)
    if len(q) < 2:
        return {"joint_dist": 0.0, "weighted_joint_dist": 0.0, "max_joint_dist": 0.0}
    dq = np.diff(q, axis=0)
    w = np.asarray(weights, dtype=float)
    return {"joint_dist": float(np.linalg.norm(dq, axis=1).sum()),
            "weighted_joint_dist": float(np.linalg.norm(dq * w, axis=1).sum()),
            "max_joint_dist": float(np.abs(dq).max(axis=1).sum())}


def theta_max(cells, min_fraction=0.9):
    """The largest theta whose cell and every cell of a smaller theta had at least ``min_fraction`` successes
    (9/10 for ten trials); None when even the smallest did not.

    Parameters
    ----------
    cells : list of dict
        ``theta_deg``, ``trials``, ``successes``.
    """
    best = None
    for c in sorted(cells, key=lambda c: c["theta_deg"]):
        if c["trials"] == 0 or c["successes"] < min_fraction * c["trials"] - 1e-9:
            break
        best = c["theta_deg"]
    return best


# ------------------------------------------------------------------------------------------- policies
def _stiffness_damping(compliant, k, m, d_c):
    """``K = k (I - P)``, ``D = 2 sqrt(k m) (I - P) + d_c P`` (the learner's rule, lmc_learning.lmc.steps)."""
    K, D = stiffness_damping(np.asarray(compliant, float).reshape(-1, 3), k, m, d_c)
    return K.tolist(), D.tolist()


def config_phase(arm, setting, gains=GAINS, max_time=MAX_TIME):
    """The phase one arm runs in a configuration.

    Parameters
    ----------
    arm : str
        ``master`` (moves along :data:`INSERTION_AXIS` at ``gains["speed"]``) or ``slave`` (stays).
    setting : tuple or None
        (centre of compliance, compliant parts) of :data:`CONFIGS`; None = stiff on every axis at the tooltip.
    """
    centre, parts = setting if setting is not None else ("tooltip", ())
    t_axes = [list(LATERAL_AXIS)] if "translation" in parts else []
    r_axes = [list(TILT_AXIS)] if "rotation" in parts else []
    Kt, Dt = _stiffness_damping(t_axes, gains["stiffness"], gains["mass"], gains["compliant_damping"])
    Kr, Dr = _stiffness_damping(r_axes, gains["rot_stiffness"], gains["inertia"], gains["rot_compliant_damping"])
    moving = arm == MASTER
    return {"name": f"{arm} {'insert' if moving else 'hold'}", "robot": arm,
            "translation": {"desired_direction": list(INSERTION_AXIS) if moving else None,
                            "speed": gains["speed"] if moving else 0.0, "compliant_axes": t_axes,
                            "stiffness": Kt, "damping": Dt},
            "rotation": {"desired_direction": None, "speed": 0.0, "compliant_axes": r_axes, "stiffness": Kr,
                         "damping": Dr},
            "pitch": None, "centre_of_compliance": centre, "execution": {"timeout": max_time}}


def config_policy(name, gains=GAINS, max_time=MAX_TIME):
    """The two-arm policy (phases naming their robot) of configuration ``name`` (:data:`CONFIGS`)."""
    if name not in CONFIGS:
        raise ValueError(f"--configs: unknown configuration {name!r}; expected some of {', '.join(CONFIGS)}")
    return validate_policy(new_policy([config_phase(arm, CONFIGS[name][arm], gains, max_time) for arm in ARMS],
                                      configuration=name))


def split_policy(policy):
    """``{arm: single-robot policy}`` of a two-arm policy; PolicyError naming a robot the world does not have."""
    check_policy_robots(policy, ARMS)
    return {arm: policy_for_robot(policy, arm, ARMS) for arm in ARMS}


# ------------------------------------------------------------------------------------------- one trial
def start_offsets(n, seed):
    """``n`` seeded lateral offsets of the master's tip (m, along world y and z), uniform in
    +-:data:`LATERAL_OFFSET`; the same for every configuration and angle."""
    rng = np.random.default_rng(seed)
    return [tuple(float(v) for v in rng.uniform(-LATERAL_OFFSET, LATERAL_OFFSET, 2)) for _ in range(n)]


def friction_options(scale=1.0, model="stick"):
    """:data:`FRICTION_MODELS` ``[model]`` times ``scale`` (RobotSpec fields)."""
    if model not in FRICTION_MODELS:
        raise ValueError(f"--friction-model: unknown model {model!r}; expected one of {', '.join(FRICTION_MODELS)}")
    return {k: (tuple(scale * v for v in val) if isinstance(val, tuple) else scale * val)
            for k, val in FRICTION_MODELS[model].items()}


def arm_specs(spec, friction=False):
    """The two arms' :class:`RobotSpec` in world ``spec`` (base, rest posture, tool mass, joint friction:
    False, True = the ``stick`` model, a model name of :data:`FRICTION_MODELS`, or a number = the ``stick``
    model times it)."""
    from lmc_sim_bridge.physics import RobotSpec  # PyBullet: loaded when a trial runs, not for `lmc --help`

    g = spec.geometry
    if isinstance(friction, str):
        extra = friction_options(1.0, friction)
    else:
        scale = float(friction) if not isinstance(friction, bool) else (1.0 if friction else 0.0)
        extra = friction_options(scale) if scale > 0 else {}
    return [RobotSpec(namespace=arm, tool_mass=g["peg_mass"] if arm == MASTER else g["bore_mass"],
                      **spec.arms[arm].robot_options(), **extra) for arm in ARMS]


IIWA_LINK_LENGTHS = (0.2025, 0.2045, 0.2155, 0.1845, 0.2155, 0.081, 0.045)
"""m: per joint of the iiwa URDF (pybullet_data kuka_iiwa), the offset of the next joint's origin (the last:
joint 7 -> flange, :data:`lmc_sim_bridge.physics.FLANGE_Z`); the tool length is added to the last
(:func:`arm_link_lengths`)."""


def arm_link_lengths(tcp_offset):
    """m: the length of the link each joint moves (to the next joint; the last to the TCP)."""
    return IIWA_LINK_LENGTHS[:-1] + (IIWA_LINK_LENGTHS[-1] + float(tcp_offset),)


def arms_touch(world, master, slave):
    """True when the two arms touch anywhere but peg on bore (PyBullet contact points; not in the hot loop)."""
    for cp in world.client.getContactPoints(bodyA=master.body, bodyB=slave.body):
        if not (cp[3] == master.tool_link and cp[4] == slave.tool_link):
            return True
    return False


def made_progress(times, depths, tilts, window, depth_step, tilt_step):
    """Whether the parts progressed toward the goal during the last ``window`` s of a trial.

    Parameters
    ----------
    times : array, shape (n,)
        Sample times, s, ascending.
    depths : array, shape (n,)
        The tip's depth inside the bore, m (negative in front of the mouth).
    tilts : array, shape (n,)
        The relative tilt of the peg and bore axes, deg.
    window : float
        s looked back from the last sample.
    depth_step, tilt_step : float
        The least gain in depth (m) or fall of the tilt (deg) that counts as progress.

    Returns
    -------
    bool
        True while the samples span less than ``window`` s, or the deepest depth in the window exceeds the
        depth at its start by ``depth_step``, or the smallest tilt in it is ``tilt_step`` below the tilt at its
        start (a tilt that first grows and then falls back counts only below where it started).
    """
    t = np.asarray(times, float)
    if t.size == 0 or t[-1] - t[0] < window:
        return True
    i0 = int(np.searchsorted(t, t[-1] - window, side="right")) - 1
    d, a = np.asarray(depths, float)[i0:], np.asarray(tilts, float)[i0:]
    return bool(d.max() - d[0] >= depth_step or a[0] - a.min() >= tilt_step)


def run_dual_trial(policies, theta_deg, offset, *, friction=False, max_time=MAX_TIME, steps_per_command=2,
                   path_every=25, contact_every=10, probe=None, world_params=None, jam_rule=None):
    """One dual-arm trial in lockstep, in process.

    Parameters
    ----------
    policies : dict
        ``{"master": policy, "slave": policy}``, single-robot lmc-policy/1 dicts.
    theta_deg : float
        Start tilt of the master about :data:`TILT_AXIS`, deg.
    offset : (float, float)
        The tip's start offset along world y and z, m.
    friction : bool, str or float
        Joint friction of both arms (:func:`arm_specs`): False, True (``stick``), a model of
        :data:`FRICTION_MODELS`, or a scale of the ``stick`` model.
    max_time : float
        Sim seconds before a ``timeout``.
    probe : callable, optional
        ``probe(t, master, slave)`` after the commands of every control cycle (the robots'
        :class:`~lmc_sim_bridge.physics.Robot`), e.g. :class:`FrictionProbe`; it must not change the world.
    world_params : dict, optional
        Parameters of the ``dual_arm`` world (:func:`lmc_sim_bridge.worlds.dual_arm.make_dual_arm`), e.g.
        ``{"peg_end": "flat"}``.
    jam_rule : dict, optional
        :data:`PROGRESS_JAM`-like ``{"window", "depth", "tilt_deg"}``: a trial short of the goal that made no
        progress over the window (:func:`made_progress`, on samples every ``path_every`` cycles) is a
        ``jam``. None: only the executors' stall rule (the master's phase ending) finds a jam.

    Returns
    -------
    dict
        ``success``, ``time`` (s from the master's start to the start of the settled insertion, or of the end),
        ``joint_dist`` / ``weighted_joint_dist`` / ``max_joint_dist`` (``{"master": rad, "slave": rad}``),
        ``time_inserted`` (s to the first cycle with the tip at ``goal_depth`` and < 2 mm off the axis, None
        if never) and ``joint_dist_inserted`` (``joint_dist`` up to then: before the bottomed peg pushes the
        slave back), ``failure`` (None, ``jam``, ``rotation`` or ``timeout``), ``reason`` (why, in words),
        ``peak_force``
        (N per arm), ``max_tilt_deg`` and, every ``path_every`` cycles, ``path`` (``t``, master and slave TCP
        positions, relative tilt deg).
    """
    from lmc.bench.trials import feed_state
    from lmc_sim_bridge.physics import World
    from lmc_sim_bridge.sim_core import SimCore

    spec = get_world("dual_arm", **(world_params or {}))
    g = spec.geometry
    theta = math.radians(theta_deg)
    with World(spec, robots=arm_specs(spec, friction)) as world:
        master, slave = world.robots
        p0, _ = master.default_start_pose()
        p0 = p0 + offset[0] * np.asarray(LATERAL_AXIS) + offset[1] * np.asarray(TILT_AXIS)
        master.reset(p0, np.asarray(tilted_master_quat(theta)))
        slave.reset(*slave.default_start_pose())
        cores = {}
        for arm, robot in ((MASTER, master), (SLAVE, slave)):
            cores[arm] = ExecutorCore(policies[arm], lockstep=True, max_force=SUCCESS["max_force"],
                                      wrist_offset=(0.0, 0.0, -robot.tcp_offset))
        lock = SimCore(world, lockstep=True, steps_per_command=steps_per_command, lockstep_wait=(0, 1))
        weights = {arm: link_weights(arm_link_lengths(r.tcp_offset)) for arm, r in ((MASTER, master), (SLAVE, slave))}
        t0 = world.t
        for core in cores.values():
            core.start(t0)
        lock.start()
        q_path = {MASTER: [], SLAVE: []}
        path, k = [], 0
        ok_since, failure, reason, end_t, max_tilt = None, None, None, None, 0.0
        limit_tilt = theta_deg + SUCCESS["tilt_margin_deg"]
        done_since, inserted_t = None, None
        prog = ([], [], [])  # t, depth, tilt every path_every cycles, for the progress rule
        while True:
            sm, ss = master.state(), slave.state()
            t = world.t
            q_path[MASTER].append(sm.q)
            q_path[SLAVE].append(ss.q)
            depth, radial = insertion_error(sm.position_world, ss.position_world, ss.quat_xyzw)
            tilt = math.degrees(relative_tilt(sm.quat_xyzw, ss.quat_xyzw))
            max_tilt = max(max_tilt, tilt)
            if k % path_every == 0:
                for lst, v in zip(prog, (t, depth, tilt)):
                    lst.append(v)
                path.append([round(t - t0, 3), *[round(float(v), 5) for v in sm.position_world],
                             *[round(float(v), 5) for v in ss.position_world], round(tilt, 3)])
            settled = (np.linalg.norm(sm.linear_velocity_world) < SUCCESS["speed"]
                       and np.linalg.norm(ss.linear_velocity_world) < SUCCESS["speed"])
            inside = depth >= g["goal_depth"] and radial < SUCCESS["radial"]
            if inside and inserted_t is None:
                inserted_t = t
            if inside and settled:
                ok_since = t if ok_since is None else ok_since
            else:
                ok_since = None
            mc = cores[MASTER]
            if ok_since is not None and t - ok_since >= SUCCESS["settle"]:
                end_t = ok_since
            elif tilt > limit_tilt:
                failure, reason = "rotation", f"relative tilt {tilt:.1f} deg > {limit_tilt:g} deg"
            elif k % contact_every == 0 and arms_touch(world, master, slave):
                failure, reason = "jam", "the arms touch beside peg and bore"
            elif any(c.state in ("stopped", "fault") for c in cores.values()):
                arm = next(a for a, c in cores.items() if c.state in ("stopped", "fault"))
                failure, reason = "jam", f"{arm} executor {cores[arm].state}: {cores[arm].last_fault}"
            elif (jam_rule is not None and k % path_every == 0 and not inside
                  and not made_progress(*prog, jam_rule["window"], jam_rule["depth"], jam_rule["tilt_deg"])):
                failure, reason = "jam", (f"no progress for {jam_rule['window']:g} s at depth {1e3 * depth:.1f} mm, "
                                          f"tilt {tilt:.2f} deg")
            elif mc.state == "done":
                done_since = t if done_since is None else done_since
                if t - done_since >= SUCCESS["settle"] + 0.2 and ok_since is None:
                    failure = "timeout" if mc.runner.current.reason == "timeout" else "jam"
                    reason = f"master phase ended ({mc.runner.current.reason}) at depth {1e3 * depth:.1f} mm"
            if failure is None and end_t is None and t - t0 >= max_time:
                failure, reason = "timeout", f"{max_time:g} s at depth {1e3 * depth:.1f} mm"
            stop = failure is not None or end_t is not None
            for arm, robot, s in ((MASTER, master, sm), (SLAVE, slave, ss)):
                feed_state(cores[arm], s, t)
                lock.command(robot.index, cores[arm].step(t), None if stop else lock.last_pub_ns)
            if probe is not None:
                probe(t - t0, master, slave)
            if stop:
                break
            k += 1
        peak = {arm: round(float(lock.channels[i].peak_force), 3) for i, arm in enumerate(ARMS)}
        if end_t is not None and max(peak.values()) >= SUCCESS["max_force"]:
            failure, reason, end_t = "jam", f"peak |F| {max(peak.values()):.1f} N >= {SUCCESS['max_force']:g} N", None
        t_end = end_t if end_t is not None else world.t
        # the joint path up to the success (the settling window is not part of the motion)
        n_keep = max(2, int(round((t_end - t0) / (world.dt * steps_per_command))) + 1)
        dists = {arm: joint_distances(np.asarray(q_path[arm][:n_keep]), weights[arm]) for arm in ARMS}
        # the same up to the first cycle at goal depth (before the bottomed pair pushes the slave back)
        n_in = n_keep if inserted_t is None else \
            max(2, int(round((inserted_t - t0) / (world.dt * steps_per_command))) + 1)
        dist_in = {arm: joint_distances(np.asarray(q_path[arm][:n_in]), weights[arm])["joint_dist"] for arm in ARMS}
        return {"success": end_t is not None and failure is None, "time": round(float(t_end - t0), 4),
                "time_inserted": None if inserted_t is None else round(float(inserted_t - t0), 4),
                "joint_dist_inserted": {a: round(dist_in[a], 5) for a in ARMS},
                "joint_dist": {a: round(dists[a]["joint_dist"], 5) for a in ARMS},
                "weighted_joint_dist": {a: round(dists[a]["weighted_joint_dist"], 5) for a in ARMS},
                "max_joint_dist": {a: round(dists[a]["max_joint_dist"], 5) for a in ARMS},
                "failure": failure, "reason": reason or "inserted", "peak_force": peak,
                "max_tilt_deg": round(max_tilt, 3), "path": path}


def contact_joint_torques(jac_linear, jac_angular, force, torque):
    """The joint torques a contact wrench at the TCP exerts: ``J^T w``.

    Parameters
    ----------
    jac_linear, jac_angular : array, shape (3, n)
        The TCP's world-frame Jacobian rows, m/rad and 1.
    force, torque : array, shape (3,)
        Environment -> tool at the TCP, world frame, N and N m.

    Returns
    -------
    array, shape (n,)
        N m per joint.
    """
    return np.asarray(jac_linear, float).T @ np.asarray(force, float) + \
        np.asarray(jac_angular, float).T @ np.asarray(torque, float)


def pivot_damping(jacobian, viscous, axis):
    """The rotational damping that viscous joint friction puts on a turn of the TCP about ``axis``.

    Quasi-static, friction only: a joint velocity ``qdot`` costs ``qdot^T B qdot`` (W) with ``B = diag(viscous)``;
    the cheapest ``qdot`` giving the twist ``xi`` costs ``xi^T (J B^-1 J^T)^-1 xi``.

    Parameters
    ----------
    jacobian : array, shape (6, n)
        TCP Jacobian (linear rows first, then angular), world frame.
    viscous : array, shape (n,)
        Viscous friction per joint, N m s/rad (all > 0).
    axis : array, shape (3,)
        Unit axis of the turn, world frame.

    Returns
    -------
    held : float
        N m s/rad for a turn about ``axis`` with the TCP held in place (a centre of compliance at the tooltip
        pivoting about the contact): ``z^T [(J B^-1 J^T)^-1]_rot z``.
    free : float
        N m s/rad for a pure moment about ``axis`` with the TCP free to move: ``1 / (z^T [J B^-1 J^T]_rot z)``.
    """
    J = np.asarray(jacobian, float)
    z = np.asarray(axis, float)
    mobility = J @ np.diag(1.0 / np.asarray(viscous, float)) @ J.T
    held = float(z @ np.linalg.inv(mobility)[3:, 3:] @ z)
    free = float(1.0 / (z @ mobility[3:, 3:] @ z))
    return held, free


class FrictionProbe:
    """Records, every ``every`` control cycles of :func:`run_dual_trial`, each arm's joint velocities and the
    joint torques of its contact wrench (:func:`contact_joint_torques`), to see which joints stick."""

    def __init__(self, every=5):
        self.every, self._k = int(every), 0
        self.t, self.qdot, self.tau_contact = [], {MASTER: [], SLAVE: []}, {MASTER: [], SLAVE: []}
        self.force = {MASTER: [], SLAVE: []}

    def __call__(self, t, master, slave):
        self._k += 1
        if (self._k - 1) % self.every:
            return
        self.t.append(t)
        for arm, robot in ((MASTER, master), (SLAVE, slave)):
            s = robot.state()
            self.qdot[arm].append(np.asarray(s.qdot, float))
            J = robot.jacobian()
            self.tau_contact[arm].append(contact_joint_torques(J[:3], J[3:], s.force_world, s.torque_world))
            self.force[arm].append(float(np.linalg.norm(s.force_world)))


def sticking_summary(probe, static_friction, still=1e-3, in_contact=0.5):
    """Per arm and joint, over the cycles in contact: how often the joint stood still and the largest joint
    torque the contact exerted on it, beside its static friction.

    Parameters
    ----------
    probe : FrictionProbe
    static_friction : array, shape (7,)
        N m per joint (0 = none).
    still : float
        rad/s below which a joint counts as standing still.
    in_contact : float
        N of |F| at the arm's sensor from which a cycle counts as in contact.

    Returns
    -------
    dict
        ``{arm: {"contact_cycles": n, "still_fraction": [7], "max_contact_torque": [7] (N m),
        "static_friction": [7] (N m)}}``.
    """
    out = {}
    for arm in ARMS:
        f = np.asarray(probe.force[arm])
        mask = f > in_contact
        qd = np.abs(np.asarray(probe.qdot[arm]).reshape(-1, 7))[mask]
        tau = np.abs(np.asarray(probe.tau_contact[arm]).reshape(-1, 7))[mask]
        out[arm] = {"contact_cycles": int(mask.sum()),
                    "still_fraction": [round(float(v), 3) for v in (qd < still).mean(axis=0)] if len(qd) else None,
                    "max_contact_torque": [round(float(v), 3) for v in tau.max(axis=0)] if len(tau) else None,
                    "static_friction": [round(float(v), 3) for v in np.asarray(static_friction, float)]}
    return out


# ------------------------------------------------------------------------------------------- learning
DEMO_TO_DUAL = np.array([[0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
"""Rotation from the single-arm ``peg_hole`` world (insertion along -z, demonstrations tilted about y, tip
offsets along x) to the dual-arm world (insertion along +x = :data:`INSERTION_AXIS`, tilt about
:data:`TILT_AXIS`, lateral :data:`LATERAL_AXIS`): columns = where x, y, z go (x -> +y, y -> -z, z -> -x)."""


def _angle_deg(a, b, sign_free=False):
    a, b = np.asarray(a, float), np.asarray(b, float)
    c = float(a @ b / (np.linalg.norm(a) * np.linalg.norm(b)))
    c = abs(c) if sign_free else c
    return round(math.degrees(math.acos(max(-1.0, min(1.0, c)))), 3)


def learning_report(policy):
    """What the learned single-arm policy says, against the thesis' (direction along z, one translational
    compliant axis along x, rotational compliance about y), in the demonstrations' world: angles in deg."""
    ph = policy["phases"][0]
    tr, rot = ph["translation"], ph["rotation"]
    d = tr.get("desired_direction")
    t_axes, r_axes = tr.get("compliant_axes") or [], rot.get("compliant_axes") or []
    return {"direction": d, "direction_deg_from_z": None if d is None else _angle_deg(d, (0, 0, 1), True),
            "translational_axes": t_axes,
            "translational_axes_deg_from_x": [_angle_deg(a, (1, 0, 0), True) for a in t_axes],
            "rotational_axes": r_axes,
            "rotational_axes_deg_from_y": [_angle_deg(a, (0, 1, 0), True) for a in r_axes],
            "rotation_3dof": len(r_axes) == 3,
            "translation_determined": (tr.get("confidence") or {}).get("determined"),
            "rotation_determined": (rot.get("confidence") or {}).get("determined")}


def learn_transfer(seed=0, n_demos=2, say=print):
    """Learn from ``n_demos`` single-arm demonstrations tilted +-8 deg, map the policy into the dual-arm world
    and give the slave its compliance (:func:`lmc_learning.transfer.transfer_to_slave`).

    Returns
    -------
    policies : dict
        ``{"L": two-arm policy as learned}``, plus ``"L1"`` (rotation restricted to the demonstrations'
        dominant axis, :func:`lmc_learning.transfer.restrict_rotation`) when the learner found rotation 3-DoF
        compliant.
    report : dict
        :func:`learning_report`, the demonstrations' dominant rotation axis and angles.
    """
    from lmc_learning.lmc import LMCLearner
    from lmc_learning.transfer import dominant_rotation_axis, restrict_rotation, rotate_policy, transfer_to_slave
    from lmc_sim_bridge.tilted_peg_teacher import tilted_peg_demo

    demos = [tilted_peg_demo(i, seed) for i in range(n_demos)]
    learner = LMCLearner(when_unsure="bic").fit(demos)
    single = learner.to_policy(name="insert")
    say(learner.summary())
    report = learning_report(single)
    axis, angles = dominant_rotation_axis([d.quat_xyzw for d in demos])
    report.update({"demo_rotation_axis": [round(float(v), 5) for v in axis],
                   "demo_rotation_deg": [round(math.degrees(a), 3) for a in angles],
                   "demos_done": [bool(d.meta["done"]) for d in demos]})
    variants = {"L": single}
    if report["rotation_3dof"]:
        variants["L1"] = restrict_rotation(single, axis, GAINS["rot_stiffness"])
    out = {}
    for name, pol in variants.items():
        mapped = rotate_policy(pol, DEMO_TO_DUAL)
        for ph in mapped["phases"]:
            ph["execution"] = {**(ph.get("execution") or {}), "timeout": MAX_TIME}
        out[name] = transfer_to_slave(mapped, to=SLAVE, source=MASTER)
    return out, report


# ------------------------------------------------------------------------------------------- the bench
def _job(args):
    (label, theta, i), policies, offset, friction, max_time, jam_rule = args
    r = run_dual_trial(policies, theta, offset, friction=friction, max_time=max_time, jam_rule=jam_rule)
    return (label, theta), {**r, "index": i}


def bench_dual_arm(configs=CONFIG_NAMES, angles=(0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20), trials=10,
                   friction=True, seed=0, workers=1, say=print, policies=None, max_time=MAX_TIME,
                   all_angles=False, extra_friction_off=(), on_angle=None, execution=None, jam_rule="progress",
                   by_config=False):
    """Every configuration at every start tilt, ``trials`` seeded lateral offsets each (the same for all).

    Parameters
    ----------
    configs : sequence of str
        Names of :data:`CONFIGS`, or of ``policies``.
    angles : sequence of float
        Start tilts, deg, ascending.
    friction : bool or str
        Joint friction of both arms: False, True (``stick``) or a model of :data:`FRICTION_MODELS`.
    policies : dict, optional
        ``{name: two-arm policy}`` for names not in :data:`CONFIGS` (the learned ones).
    all_angles : bool
        Run every angle; otherwise a configuration stops after its first angle below 9/10 (its theta_max is
        known then).
    extra_friction_off : sequence of str
        Configurations also run without joint friction (reported as ``<name>_friction_off``).
    execution : dict, optional
        Execution settings given to every phase of every policy (e.g. ``{"stall_time": 10.0}``).
    jam_rule : str
        A name of :data:`JAM_RULES`: ``progress`` (:data:`PROGRESS_JAM`; every phase's ``stall_time`` is then
        ``max_time``, so the executors' speed rule does not end a trial) or ``stall``.
    by_config : bool
        Sweep one configuration's angles after the other, in the order of ``configs`` (default: every
        configuration at one angle, then the next angle); a partial result then holds only the
        configurations begun.
    on_angle : callable, optional
        ``on_angle(result)`` after every angle with the result so far (``partial_up_to_deg`` = that angle),
        e.g. to write it (a long sweep cut short keeps its finished angles).

    Returns
    -------
    dict
        ``{"configs": {name: {"theta_max_deg", "stopped_after_deg", "cells": [{"theta_deg", "trials",
        "successes", "results": [...]}]}}, "friction": "on"|"off"}`` (``stopped_after_deg``: the angle after
        which the sweep stopped, None when it ran every angle) and, with a leading underscore (left out of the
        JSON), the paths of the first trial at 8 deg per configuration (``_paths``) and each result's reason
        (``_reasons``).
    """
    if jam_rule not in JAM_RULES:
        raise ValueError(f"jam_rule: expected one of {', '.join(JAM_RULES)}, got {jam_rule!r}")
    policies = dict(policies or {})
    rule = PROGRESS_JAM if jam_rule == "progress" else None
    held_off = {"stall_time": max_time} if rule is not None else {}

    def policy(name):
        pol = copy.deepcopy(policies[name]) if name in policies else config_policy(name, max_time=max_time)
        for ph in pol["phases"]:
            ph["execution"] = {**(ph.get("execution") or {}), **(execution or {}), **held_off}
        return split_policy(validate_policy(pol))

    runs = []  # (label, split policies, friction)
    for name in configs:
        runs.append((name, policy(name), friction))
    for name in extra_friction_off:
        runs.append((f"{name}_friction_off", policy(name), False))
    offsets = start_offsets(trials, seed)
    cells = {label: [] for label, _, _ in runs}
    active = {label for label, _, _ in runs}
    paths, reasons = {}, {}
    stopped = {}  # label -> the angle of its first cell below 9/10, after which it ran no larger angle
    t0 = time.perf_counter()
    # one configuration's whole sweep after the other: a run cut short has its first configurations complete
    groups = [[r] for r in runs] if by_config else [runs]
    for group in groups:
        _sweep_group(group, angles, offsets, max_time, rule, workers, say, all_angles, active, cells, stopped,
                     paths, reasons, lambda up_to: None if on_angle is None else on_angle(
                         _sweep_result(cells, stopped, friction, paths, reasons, t0, up_to=up_to,
                                       jam_rule=jam_rule, skip_empty=by_config)))
    return _sweep_result(cells, stopped, friction, paths, reasons, t0, jam_rule=jam_rule)


def _sweep_group(runs, angles, offsets, max_time, rule, workers, say, all_angles, active, cells, stopped, paths,
                 reasons, after_angle):
    """The angle loop of :func:`bench_dual_arm` over ``runs`` (filling ``cells``, ``stopped``, ``paths`` and
    ``reasons`` in place; ``after_angle(theta)`` after each angle)."""
    from lmc.bench.trials import run_jobs

    for theta in sorted(float(a) for a in angles):
        jobs = [((label, theta, i), pols, off, fr, max_time, rule) for label, pols, fr in runs if label in active
                for i, off in enumerate(offsets)]
        if not jobs:
            break
        out = run_jobs(_job, jobs, workers, say, f"dual-arm {theta:g} deg")
        for label, _, _ in runs:
            res = out.get((label, theta))
            if res is None:
                continue
            res = sorted(res, key=lambda r: r["index"])
            if abs(theta - 8.0) < 1e-9:
                paths[label] = res[0]["path"]
            reasons[(label, theta)] = [r["reason"] for r in res]
            keep = ("success", "time", "joint_dist", "weighted_joint_dist", "max_joint_dist", "failure",
                    "time_inserted", "joint_dist_inserted")
            cell = {"theta_deg": theta, "trials": len(res), "successes": int(sum(r["success"] for r in res)),
                    "results": [{k: r[k] for k in keep} for r in res]}
            cells[label].append(cell)
            if not all_angles and cell["successes"] < 0.9 * cell["trials"] - 1e-9:
                active.discard(label)
                stopped[label] = theta
        after_angle(theta)


def _sweep_result(cells, stopped, friction, paths, reasons, t0, up_to=None, jam_rule="progress", skip_empty=False):
    """The result dict of :func:`bench_dual_arm` (``up_to``: the last angle done, for a partial result;
    ``skip_empty``: leave out the configurations not yet begun)."""
    result = {"configs": {label: {"theta_max_deg": theta_max(c), "stopped_after_deg": stopped.get(label),
                                  "cells": list(c)} for label, c in cells.items() if c or not skip_empty},
              "friction": "on" if friction else "off",
              "friction_model": (friction if isinstance(friction, str) else "stick") if friction else None,
              "jam_rule": {"progress": dict(PROGRESS_JAM)} if jam_rule == "progress" else "stall"}
    if up_to is not None:
        result["partial_up_to_deg"] = up_to
    result["_paths"], result["_reasons"] = dict(paths), dict(reasons)
    result["_wall_time"] = round(time.perf_counter() - t0, 1)
    return result


def cell_summary(cell):
    """Success rate with its Wilson interval and the medians of time and joint distances of the successes."""
    ok = [r for r in cell["results"] if r["success"]]

    def med(f):
        return round(float(np.median([f(r) for r in ok])), 4) if ok else None
    out = rate_with_ci(cell["successes"], cell["trials"])
    out.update({"time": med(lambda r: r["time"]), "time_inserted": med(lambda r: r.get("time_inserted"))
                if all(r.get("time_inserted") is not None for r in ok) else None})
    for key in ("joint_dist", "weighted_joint_dist", "max_joint_dist", "joint_dist_inserted"):
        for arm in ARMS:
            out[f"{key}_{arm}"] = med(lambda r, k=key, a=arm: r[k][a]) if all(key in r for r in ok) else None
    fails = [r["failure"] for r in cell["results"] if not r["success"]]
    out["failures"] = {f: fails.count(f) for f in sorted(set(fails))}
    return out


def format_table(result):
    """Table 7.1 (theta_max per configuration, the thesis' beside it) and Table 7.2 (8 deg: time and joint
    distance per arm) as text."""
    model = result.get("friction_model")
    lines = [f"joint friction {result['friction']}" + (f" ({model})" if model else ""), "",
             "config  theta_max  thesis  | per theta: successes/trials (failures)"]
    for name, c in result["configs"].items():
        tm = c["theta_max_deg"]
        base = name.split("_")[0]
        th = THESIS_THETA_MAX.get(base, "-") if base in THESIS_THETA_MAX else "-"
        cells = "  ".join(f"{cl['theta_deg']:g}:{cl['successes']}/{cl['trials']}"
                          + (f"({','.join(f'{k[0]}{v}' for k, v in cell_summary(cl)['failures'].items())})"
                             if cl['successes'] < cl['trials'] else "") for cl in c["cells"])
        lines.append(f"{name:<7} {'none' if tm is None else f'{tm:g}':>9}  {'none' if th is None else th!s:>6}  | "
                     f"{cells}")
    lines += ["", "at 8 deg (medians of the successes): time s, joint distance master / slave rad "
                  "(weighted; max), success rate [95% CI]"]
    for name, c in result["configs"].items():
        cell = next((cl for cl in c["cells"] if abs(cl["theta_deg"] - 8.0) < 1e-9), None)
        if cell is None:
            continue
        s = cell_summary(cell)
        thesis = THESIS_AT_8.get(name)
        tt = f"  thesis {thesis['time']} s, {thesis['master']} / {thesis['slave'] or '-'}" if thesis else ""
        lines.append(f"{name:<7} t {s['time']} s (inserted {s['time_inserted']} s)  "
                     f"JD {s['joint_dist_master']} / {s['joint_dist_slave']}  "
                     f"(w {s['weighted_joint_dist_master']} / {s['weighted_joint_dist_slave']}; max "
                     f"{s['max_joint_dist_master']} / {s['max_joint_dist_slave']})  "
                     f"{s['success_rate']} [{s['ci95'][0]}, {s['ci95'][1]}]{tt}")
    return "\n".join(lines)


def ratios_at_8(result):
    """t_B / t_E, t_D / t_E and JD_E / JD_B (master) at 8 deg from the medians, beside the thesis' (5.3, 2.6,
    0.41), and the time ratios to the first cycle at goal depth (``inserted``); None where a configuration has
    no success there."""
    med = {}
    for name in ("B", "D", "E"):
        c = result["configs"].get(name)
        cell = next((cl for cl in (c or {}).get("cells", []) if abs(cl["theta_deg"] - 8.0) < 1e-9), None)
        med[name] = cell_summary(cell) if cell else None

    def ratio(a, b):
        return round(a / b, 3) if a is not None and b else None
    get = (lambda n, k: med[n][k] if med[n] else None)
    return {"t_B/t_E": ratio(get("B", "time"), get("E", "time")), "thesis t_B/t_E": 5.3,
            "t_D/t_E": ratio(get("D", "time"), get("E", "time")), "thesis t_D/t_E": 2.6,
            "JD_E/JD_B": ratio(get("E", "joint_dist_master"), get("B", "joint_dist_master")),
            "thesis JD_E/JD_B": 0.41,
            "inserted t_B/t_E": ratio(get("B", "time_inserted"), get("E", "time_inserted")),
            "inserted t_D/t_E": ratio(get("D", "time_inserted"), get("E", "time_inserted"))}


def plot_result(result, path):
    """Left: success rate per theta per configuration (Wilson 95 % bars); middle: the master's tip path at
    8 deg (lateral offset vs depth); right: the relative tilt over time at 8 deg."""
    import matplotlib.pyplot as plt

    from lmc.bench.stats import wilson_interval

    fig, axes = plt.subplots(1, 3, figsize=(16, 4.8))
    ax = axes[0]
    names = sorted(result["configs"])  # the same colour per configuration whatever order the sweep ran in
    for k, name in enumerate(names):
        cells = result["configs"][name]["cells"]
        x = np.array([c["theta_deg"] for c in cells]) + 0.15 * (k - len(names) / 2)
        y = np.array([c["successes"] / c["trials"] for c in cells])
        ci = np.array([wilson_interval(c["successes"], c["trials"]) for c in cells]).reshape(-1, 2)
        ax.errorbar(x, y, yerr=[y - ci[:, 0], ci[:, 1] - y], marker="o", capsize=2, label=name)
    ax.axhline(0.9, color="0.6", lw=0.8, ls=":")
    ax.set_xlabel("start tilt theta (deg)")
    ax.set_ylabel("success rate (95% Wilson)")
    ax.set_ylim(-0.05, 1.05)
    model = result.get("friction_model")
    ax.set_title(f"success per start tilt (joint friction {result['friction']}" + (f", {model})" if model else ")"))
    ax.legend(fontsize=8, ncol=2)
    lat, ins = np.asarray(LATERAL_AXIS), np.asarray(INSERTION_AXIS)
    for name, trace in sorted(result.get("_paths", {}).items()):
        P = np.asarray(trace, float)
        if not len(P):
            continue
        m, s = P[:, 1:4], P[:, 4:7]
        axes[1].plot(1e3 * ((m - s) @ ins), 1e3 * ((m - s) @ lat), label=name)
        axes[2].plot(P[:, 0], P[:, 7], label=name)
    axes[1].axvline(0.0, color="0.5", lw=0.8)
    axes[1].set_xlabel("tip along the insertion axis from the bore mouth (mm)")
    axes[1].set_ylabel("tip lateral offset from the mouth (mm)")
    axes[1].set_title("8 deg: master tip relative to the slave's bore")
    if result.get("_paths"):
        axes[1].legend(fontsize=8)
        axes[2].legend(fontsize=8)
    else:
        for ax in axes[1:]:
            ax.text(0.5, 0.5, "no trial at 8 deg in this run", ha="center", va="center", transform=ax.transAxes)
    axes[2].set_xlabel("time (s)")
    axes[2].set_ylabel("relative tilt peg / bore (deg)")
    axes[2].set_title("8 deg: tilt over time")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_json(result, path):
    """The result without its ``_`` keys, as JSON."""
    Path(path).write_text(json.dumps({k: v for k, v in result.items() if not str(k).startswith("_")}, indent=1))


# ------------------------------------------------------------------------------------------- CLI
def add_parser(bench_subparsers):
    """Add ``dual-arm`` to the ``lmc bench`` subparsers."""
    from lmc_msgs_py.json_output import add_json_option

    c = bench_subparsers.add_parser(
        "dual-arm", help="dual-arm peg-in-hole, configurations A-E of decentralised compliance (thesis 7.2-7.4)",
        description="Two iiwas, one executor core per arm in lockstep (no central controller): the master "
                    "inserts a peg into the bore the slave holds, from start tilts theta; where each arm's "
                    "centre of compliance sits and which axes are compliant (A-E) decides how far theta can "
                    "go. --learn adds the policy learned from two single-arm demonstrations (+-8 deg) and "
                    "transferred to the slave.")
    c.add_argument("--configs", default=",".join(CONFIG_NAMES), help="comma-separated subset of A,B,C,D,E")
    c.add_argument("--angles", default="0,2,4,6,8,10,12,14,16,18,20", help="start tilts, deg (comma-separated)")
    c.add_argument("--trials", type=int, default=10, help="seeded lateral offsets per angle (default 10)")
    c.add_argument("--friction", choices=("on", "off"), default="on", help="joint friction of both arms")
    c.add_argument("--friction-model", choices=tuple(FRICTION_MODELS), default="identified",
                   help="with --friction on: 'identified' (the thesis robot's measured joint friction, viscous "
                        "near rest) or 'stick' (static friction as a stick constraint); default identified")
    c.add_argument("--friction-off-too", default="", metavar="CONFIGS",
                   help="these configurations also without joint friction (e.g. C)")
    c.add_argument("--policy", default=None, metavar="POLICY.yaml",
                   help="also run this two-arm policy (phases naming robots master and slave), as 'P'")
    c.add_argument("--learn", action="store_true",
                   help="also learn from two single-arm demonstrations and run the transferred policy ('L'; "
                        "'L1' too when the learner finds rotation 3-DoF compliant)")
    c.add_argument("--all-angles", action="store_true",
                   help="run every angle (default: a configuration stops after its first angle below 9/10)")
    c.add_argument("--by-config", action="store_true",
                   help="sweep one configuration after the other, in the order of --configs (a run cut short "
                        "then has its first configurations complete)")
    c.add_argument("--seed", type=int, default=0)
    c.add_argument("--workers", type=int, default=1, help="parallel trials (default 1)")
    c.add_argument("--max-time", type=float, default=MAX_TIME, help=f"sim seconds per trial (default {MAX_TIME:g})")
    c.add_argument("--jam-rule", choices=JAM_RULES, default="progress",
                   help="what ends a trial short of the goal as a jam: 'progress' (default: no progress in depth "
                        f"or tilt over {PROGRESS_JAM['window']:g} s) or 'stall' (the executors' stall rule)")
    c.add_argument("--stall-time", type=float, default=None, metavar="S",
                   help="with --jam-rule stall: the executors' stall rule lasts S s (default: the executor's, 0.5 s)")
    add_json_option(c, "the results")
    c.add_argument("--plot", default=None, metavar="FILE.png", help="success per angle and the 8 deg paths")
    c.set_defaults(func=_cmd)
    return c


def _cmd(a):
    from lmc_msgs_py.json_output import STDOUT, emit_json, human_stream
    from lmc_msgs_py.policy import load_policy

    configs = parse_list(a.configs, "--configs", str)
    bad = [c for c in configs if c not in CONFIGS]
    if bad:
        raise ValueError(f"--configs: unknown configuration {bad[0]!r}; expected some of {', '.join(CONFIGS)}")
    off = parse_list(a.friction_off_too, "--friction-off-too", str) if a.friction_off_too else []
    bad = [c for c in off if c not in CONFIGS]
    if bad:
        raise ValueError(f"--friction-off-too: unknown configuration {bad[0]!r}; expected some of "
                         f"{', '.join(CONFIGS)}")
    angles = parse_list(a.angles, "--angles")
    if any(not (0.0 <= v <= 30.0) for v in angles):
        raise ValueError(f"--angles: expected tilts in [0, 30] deg, got {a.angles!r}")
    for flag, v, lo in (("--trials", a.trials, 1), ("--workers", a.workers, 1)):
        if v < lo:
            raise ValueError(f"{flag}: expected at least {lo}, got {v}")
    if not (0 < a.max_time <= 600):
        raise ValueError(f"--max-time: expected sim seconds in (0, 600], got {a.max_time}")
    if a.stall_time is not None and not (0 < a.stall_time <= 600):
        raise ValueError(f"--stall-time: expected seconds in (0, 600], got {a.stall_time}")
    if a.stall_time is not None and a.jam_rule != "stall":
        raise ValueError("--stall-time: only with --jam-rule stall (the progress rule holds the stall rule off)")
    out = human_stream(a.json)
    say = (lambda s: print(s, file=out, flush=True))
    policies = {}
    if a.policy:
        pol = load_policy(a.policy)
        split_policy(pol)  # a robot the world does not have: refused here, in one line
        policies["P"] = pol
        configs.append("P")
    report = None
    if a.learn:
        learned, report = learn_transfer(seed=a.seed, say=say)
        policies.update(learned)
        configs.extend(learned)
    friction = a.friction_model if a.friction == "on" else False
    partial = None
    if a.json and a.json != STDOUT:
        def partial(res_so_far):
            write_json({**res_so_far, **({"learning": report} if report is not None else {})}, a.json)
    res = bench_dual_arm(configs, angles, a.trials, friction=friction, seed=a.seed, workers=a.workers,
                         say=say, policies=policies, max_time=a.max_time, all_angles=a.all_angles,
                         extra_friction_off=off, on_angle=partial, jam_rule=a.jam_rule, by_config=a.by_config,
                         execution=None if a.stall_time is None else {"stall_time": a.stall_time})
    if a.stall_time is not None:
        res["stall_time"] = a.stall_time
    if report is not None:
        res["learning"] = report
    res["ratios_at_8"] = ratios_at_8(res)
    print(format_table(res), file=out)
    print(json.dumps(res["ratios_at_8"]), file=out)
    if a.json == STDOUT:
        emit_json({k: v for k, v in res.items() if not str(k).startswith("_")}, STDOUT, indent=1)
    elif a.json:
        write_json(res, a.json)
        print(f"wrote {a.json}", file=out)
    if a.plot:
        plot_result(res, a.plot)
        print(f"wrote {a.plot}", file=out)
    return 0
