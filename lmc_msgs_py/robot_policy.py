"""Policies for several robots: phases that name the robot (namespace) that runs them.

An ``lmc-policy/1`` file may give every phase a key ``robot`` (a namespace, e.g. ``master``, ``slave``); each
robot's executor then runs only its own phases, in file order, and no central controller exists::

    phases:
      - {name: insert, robot: master, translation: {...}, rotation: {...}, centre_of_compliance: tooltip}
      - {name: comply, robot: slave, translation: {desired_direction: null, speed: 0, ...}, ...}

Either every phase names its robot or none does (a single-robot policy, which any one robot may run). The
file as a whole is still checked by :func:`lmc_msgs_py.policy.validate_policy`; this module checks the
``robot`` keys against the robots a world or launch has.
"""
from __future__ import annotations

from lmc_msgs_py.policy import PolicyError, validate_policy

ROBOT_KEY = "robot"
"""The phase key naming the robot (namespace) that runs the phase."""


def policy_robots(policy):
    """The robots a policy's phases name, in the order they first appear; [] for a single-robot policy.

    Parameters
    ----------
    policy : dict
        A validated ``lmc-policy/1`` dict.

    Raises
    ------
    PolicyError
        Some phases name a robot and others do not, or a ``robot`` is not a non-empty string without spaces
        (the message names the phase).
    """
    phases = policy["phases"]
    named = [ROBOT_KEY in ph for ph in phases]
    if any(named) and not all(named):
        i = named.index(False)
        raise PolicyError(f"phases[{i}].robot: missing; a policy that names the robot of one phase names it for "
                          f"every phase")
    out = []
    for i, ph in enumerate(phases):
        if ROBOT_KEY not in ph:
            continue
        ns = ph[ROBOT_KEY]
        if not isinstance(ns, str) or not ns.strip("/") or any(c.isspace() for c in ns):
            raise PolicyError(f"phases[{i}].robot: expected a robot namespace (a non-empty string without "
                              f"spaces), got {ns!r}"[:160])
        ns = ns.strip("/")
        if ns not in out:
            out.append(ns)
    return out


def check_policy_robots(policy, namespaces):
    """Raise :class:`PolicyError` when a phase names a robot that is not in ``namespaces``; returns the robots
    the policy names ([] for a single-robot policy)."""
    namespaces = [str(n).strip("/") for n in namespaces]
    named = policy_robots(policy)
    for i, ph in enumerate(policy["phases"]):
        ns = ph.get(ROBOT_KEY, "").strip("/") if ROBOT_KEY in ph else None
        if ns is not None and ns not in namespaces:
            raise PolicyError(f"phases[{i}].robot: no robot has namespace {ns!r}; the robots: "
                              f"{', '.join(namespaces) or '(none)'}")
    return named


def policy_for_robot(policy, namespace, namespaces=None):
    """The single-robot policy of one robot: its phases, in file order, without the ``robot`` key.

    Parameters
    ----------
    policy : dict
        An ``lmc-policy/1`` dict (validated here).
    namespace : str
        The robot's namespace (leading/trailing ``/`` ignored).
    namespaces : sequence of str, optional
        Every robot there is; a phase naming another one is refused.

    Returns
    -------
    dict
        A validated ``lmc-policy/1`` dict; a single-robot policy comes back unchanged.

    Raises
    ------
    PolicyError
        As :func:`policy_robots` and :func:`check_policy_robots`, or no phase names ``namespace``.
    """
    validate_policy(policy)
    ns = str(namespace).strip("/")
    named = check_policy_robots(policy, namespaces) if namespaces is not None else policy_robots(policy)
    if not named:
        return policy
    if ns not in named:
        raise PolicyError(f"phases: no phase for robot {ns!r}; the policy's robots: {', '.join(named)}")
    if "hmm" in policy:
        raise PolicyError("hmm: a segmented policy switches among all its phases; give each robot its own "
                          "policy instead of naming robots in one")
    mine = [{k: v for k, v in ph.items() if k != ROBOT_KEY} for ph in policy["phases"]
            if ph[ROBOT_KEY].strip("/") == ns]
    return validate_policy({**policy, "phases": mine})
