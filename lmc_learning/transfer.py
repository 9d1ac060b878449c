"""Compliance transfer (thesis §7.3): the compliance a single-arm demonstration taught, given to a second arm.

The thesis learned one LMC from a single-arm peg-in-hole demonstration (desired direction along z,
translational compliance along x, rotational compliance about y) and reused its compliance for the arm that
holds the hole: that arm is commanded to stay where it is (no desired direction, speed 0) but yields along
the same world axes with the same stiffness. :func:`transfer_to_slave` writes that as a two-robot policy
(:mod:`lmc_msgs_py.robot_policy`): the source's phases for the master, one phase per source phase for the
slave.
"""
from __future__ import annotations

import copy

import numpy as np

from lmc_msgs_py.policy import PolicyError, validate_policy
from lmc_msgs_py.robot_policy import ROBOT_KEY, policy_for_robot, policy_robots

MOTION_GOALS = ("goal_position", "goal_distance", "goal_along")
"""Execution settings that describe where the source's motion ends: meaningless for an arm that stays still."""


def still_phase(phase, name=None):
    """A copy of an ``lmc`` phase that keeps its compliance and does not move.

    Parameters
    ----------
    phase : dict
        An ``lmc`` phase of a validated policy.
    name : str, optional
        The copy's name (default: the source's).

    Returns
    -------
    dict
        ``translation`` and ``rotation`` with ``desired_direction: null`` and ``speed: 0`` and the source's
        ``compliant_axes``, ``stiffness`` and ``damping`` (world frame, unchanged); ``pitch: null``; the
        source's ``centre_of_compliance`` and ``execution`` without its goals (:data:`MOTION_GOALS`). The
        confidence blocks and diagnostics are dropped: they describe the source's demonstrations.
    """
    out = {"name": name if name is not None else phase.get("name", "")}
    for part in ("translation", "rotation"):
        src = phase[part]
        out[part] = {"desired_direction": None, "speed": 0.0,
                     "compliant_axes": copy.deepcopy(src.get("compliant_axes") or []),
                     "stiffness": copy.deepcopy(src["stiffness"]), "damping": copy.deepcopy(src["damping"])}
    out["pitch"] = None
    if "centre_of_compliance" in phase:
        out["centre_of_compliance"] = copy.deepcopy(phase["centre_of_compliance"])
    execution = {k: v for k, v in (phase.get("execution") or {}).items() if k not in MOTION_GOALS}
    if execution:
        out["execution"] = execution
    return out


def transfer_to_slave(policy, to="slave", source="master"):
    """A two-robot policy: ``source`` runs the policy's phases, ``to`` gets their compliance standing still.

    Parameters
    ----------
    policy : dict
        A validated ``lmc-policy/1`` dict: a single-robot policy (its phases become ``source``'s), or one
        whose phases name robots (``source``'s phases are copied, every other robot's are kept, ``to``'s are
        replaced).
    to, source : str
        Robot namespaces, different.

    Returns
    -------
    dict
        A validated ``lmc-policy/1`` dict whose phases name their robot (``source``'s first).

    Raises
    ------
    PolicyError
        ``to`` equals ``source``, the source has no phase, or a phase is not an ``lmc`` phase (a search phase
        has no compliance to transfer) or the policy is segmented (``hmm``: its phase filter switches among
        all phases of one robot).
    """
    validate_policy(policy)
    to, source = str(to).strip("/"), str(source).strip("/")
    if not to or not source or to == source:
        raise PolicyError(f"transfer: expected two different robot namespaces, got source {source!r} and target "
                          f"{to!r}")
    if "hmm" in policy:
        raise PolicyError("transfer: a segmented policy (hmm) switches among all its phases; expected a policy "
                          "of lmc phases run in order")
    named = policy_robots(policy)
    src = policy_for_robot(policy, source) if named else policy
    for i, ph in enumerate(src["phases"]):
        if ph.get("kind", "lmc") != "lmc":
            raise PolicyError(f"phases[{i}].kind: {ph.get('kind')!r} has no compliance to transfer; expected "
                              f"lmc phases")
    phases = [{**copy.deepcopy(ph), ROBOT_KEY: source} for ph in src["phases"]]
    others = [copy.deepcopy(ph) for ph in policy["phases"]
              if named and ph[ROBOT_KEY].strip("/") not in (source, to)]
    slave = [{**still_phase(ph, f"{ph.get('name') or f'phase {i}'} (compliance of {source})"), ROBOT_KEY: to}
             for i, ph in enumerate(src["phases"])]
    out = {k: copy.deepcopy(v) for k, v in policy.items() if k != "phases"}
    out["phases"] = phases + slave + others
    src_info = dict(out.get("source") or {})
    src_info["transfer"] = {"from": source, "to": to}
    out["source"] = src_info
    return validate_policy(out)


def rotate_policy(policy, R):
    """A policy expressed in another world frame: every direction ``R d``, every gain ``R K R^T``.

    Maps a policy learned in one setup (e.g. the single-arm ``peg_hole``, insertion along world -z) onto
    another whose task axes are turned (e.g. the dual-arm world, insertion along world +x). Offsets of a
    ``centre_of_compliance`` are in the tool frame and stay as they are.

    Parameters
    ----------
    policy : dict
        A validated ``lmc-policy/1`` dict of ``lmc`` phases.
    R : array, shape (3, 3)
        Rotation (proper, orthonormal) taking the source world's coordinates to the target's.

    Returns
    -------
    dict
        The rotated policy, validated. ``goal_position`` settings are refused (a point needs a translation
        too); the phases' ``confidence`` blocks and ``diagnostics`` are dropped (they hold vectors of the
        demonstrations' frame), and a part the learner marked undetermined keeps running through
        ``execution.allow_undetermined: 1``.

    Raises
    ------
    ValueError
        ``R`` is not a proper rotation, or a phase is not an ``lmc`` phase or has a ``goal_position``.
    """
    from lmc_msgs_py.policy import policy_undetermined

    R = np.asarray(R, dtype=float)
    if R.shape != (3, 3) or not np.allclose(R @ R.T, np.eye(3), atol=1e-9) or np.linalg.det(R) < 0:
        raise ValueError(f"rotate_policy: expected a proper 3x3 rotation, got {np.round(R, 4).tolist()}")
    validate_policy(policy)
    unsure = {u.split(".")[0] for u in policy_undetermined(policy)}
    out = copy.deepcopy(policy)
    for i, ph in enumerate(out["phases"]):
        if ph.get("kind", "lmc") != "lmc":
            raise ValueError(f"phases[{i}].kind: expected lmc phases to rotate, got {ph.get('kind')!r}")
        if (ph.get("execution") or {}).get("goal_position") is not None:
            raise ValueError(f"phases[{i}].execution.goal_position: a point cannot be rotated alone; expected "
                             f"no goal_position")
        for part in ("translation", "rotation"):
            b = ph[part]
            if b.get("desired_direction") is not None:
                b["desired_direction"] = (R @ np.asarray(b["desired_direction"], float)).tolist()
            b["compliant_axes"] = [(R @ np.asarray(a, float)).tolist() for a in b.get("compliant_axes") or []]
            for key in ("stiffness", "damping"):
                b[key] = (R @ np.asarray(b[key], float) @ R.T).tolist()
            b.pop("confidence", None)
        ph.pop("diagnostics", None)
        if f"phases[{i}]" in unsure:
            ph.setdefault("execution", {})["allow_undetermined"] = 1
    return validate_policy(out)


def dominant_rotation_axis(quats_per_demo):
    """The axis the demonstrations turned about most: the first principal direction (uncentred, sign-free) of
    each demonstration's rotation from its first to its last orientation.

    Parameters
    ----------
    quats_per_demo : list of array, shape (T_j, 4)
        Orientations (quat_xyzw, world) of each demonstration in time order.

    Returns
    -------
    axis : array, shape (3,)
        Unit, world; its sign makes its largest component positive.
    angles : list of float
        Each demonstration's rotation angle, rad.
    """
    from lmc_msgs_py.rotations import quat_conjugate, quat_multiply, quat_to_rotvec

    vecs = []
    for q in quats_per_demo:
        q = np.asarray(q, dtype=float)
        vecs.append(quat_to_rotvec(quat_multiply(q[-1], quat_conjugate(q[0]))))
    V = np.asarray(vecs)
    axis = np.linalg.svd(V, full_matrices=False)[2][0]
    if axis[np.argmax(np.abs(axis))] < 0:
        axis = -axis
    return axis, [float(np.linalg.norm(v)) for v in V]


def restrict_rotation(policy, axis, stiffness):
    """The policy with its rotational compliance reduced to one axis: compliant about ``axis`` only, stiff
    (``stiffness`` N m/rad, the learner's default) about the two others; damping kept on the compliant axis,
    critical for the phase's own damping scale elsewhere (its largest eigenvalue). The variant run beside a
    3-DoF rotational compliance, to tell what the single axis of the thesis buys."""
    out = copy.deepcopy(policy)
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    P = np.outer(a, a)
    S = np.eye(3) - P
    for ph in out["phases"]:
        b = ph["rotation"]
        d = float(np.linalg.eigvalsh(np.asarray(b["damping"], float)).max())
        d_stiff = max(d, 2.0 * np.sqrt(stiffness * 0.05))
        b["compliant_axes"] = [a.tolist()]
        b["stiffness"] = (stiffness * S).tolist()
        b["damping"] = (d_stiff * S + d * P).tolist()
        b["desired_direction"], b["speed"] = None, 0.0
        b.pop("confidence", None)  # it weighed the learner's axis counts, not this one
    return validate_policy(out)
