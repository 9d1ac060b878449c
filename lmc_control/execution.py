"""Execution settings of an LMC phase: the defaults, how a phase and overrides combine, and why a phase ends.

Every phase controller reads them (:mod:`lmc_control.lmc_controller`, the baselines), and the search
controller and the runner need the key set to tell the LMC's overrides from their own; so they live below
all of them. A phase's optional ``execution:`` mapping overrides the defaults, and keyword overrides (node
parameters) override both. Both are held to the bounds the policy file is held to
(:data:`lmc_msgs_py.policy.EXECUTION_BOUNDS`), with the same messages: a bound on ``force_limit`` and
``torque_limit`` is what keeps an override from switching the saturation of the commanded wrench off.
"""
from __future__ import annotations

import numpy as np
import yaml

from lmc_msgs_py.policy import EXECUTION_BOUNDS

DEFAULT_EXECUTION = {
    "leash": 0.02,  # m, equilibrium at most this far ahead of the TCP along the desired direction
    "leash_angle": 0.2,  # rad, the same about the rotational desired direction
    "force_limit": 30.0,  # N, commanded force norm
    "torque_limit": 3.0,  # N m, commanded torque norm
    "timeout": 30.0,  # s in the phase -> reason "timeout"
    "goal_position": None,  # [x, y, z] world, m; None = off
    "goal_tolerance": 0.003,  # m
    "goal_distance": None,  # m of TCP progress along the desired direction; None = off
    "goal_along": None,  # m, world coordinate d . p along the desired direction d where the phase ends; None = off
    "contact_force": 2.0,  # N, |F_m| from here on counts as contact
    "contact_torque": 0.2,  # N m, |T_m| from here on counts as contact
    "stall_speed": 0.003,  # m/s
    "stall_angular_speed": 0.03,  # rad/s
    "stall_time": 0.5,  # s the stall must last
    "taut_fraction": 0.5,  # of the leash
    "max_dt": 0.05,  # s, longer steps (late ticks) are clipped so the equilibrium never jumps
    "allow_undetermined": 0.0,  # 1: run a phase whose compliant-axis count the learner marked undetermined
}
"""Execution settings and their defaults (units in the comments)."""

REASONS = ("goal", "stalled", "timeout")
"""Why a phase ended; ``goal`` and ``stalled`` end it normally, ``timeout`` is a failure."""


def check_execution_value(key, value, where):
    """One execution setting as the controllers take it (float, or an array for ``goal_position``).

    Parameters
    ----------
    key : str
        A key of :data:`DEFAULT_EXECUTION` (not None).
    value : object
    where : str
        Named in the message, e.g. ``"execution.force_limit"``.

    Raises
    ------
    ValueError
        Not a finite number, or outside :data:`~lmc_msgs_py.policy.EXECUTION_BOUNDS`; the message is the
        policy validator's (``<where>: expected a number <= 200, got 1e+300``).
    """
    if key == "goal_position":
        arr = np.asarray(value, dtype=float) if _numbers(value) else None
        if arr is None or arr.shape != (3,):
            raise ValueError(f"{where}: expected a list of 3 numbers, got {_describe(value)}")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{where}: expected finite numbers, got {value}")
        if np.abs(arr).max() > 10.0:
            raise ValueError(f"{where}: expected a point within 10 m of the world origin, got {arr.tolist()}")
        return arr
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
        raise ValueError(f"{where}: expected a finite number, got {_describe(value)}")
    lo, hi = EXECUTION_BOUNDS[key]
    if value < lo:
        raise ValueError(f"{where}: expected a number >= {lo}, got {value}")
    if value > hi:
        raise ValueError(f"{where}: expected a number <= {hi:.6g}, got {value:.6g}")
    return float(value)


def _numbers(value):
    try:
        np.asarray(value, dtype=float)
        return True
    except (TypeError, ValueError):
        return False


def _describe(value):
    """A value in a message, as the policy validator describes it."""
    if _numbers(value) and np.ndim(value) > 0:
        return f"shape {np.asarray(value, dtype=float).shape}"
    return f"{type(value).__name__} {value!r}"[:80]


def execution_params(phase, **overrides):
    """Execution settings of one phase: defaults < ``phase['execution']`` < ``overrides``.

    Parameters
    ----------
    phase : dict
        One entry of ``policy['phases']`` (lmc-policy/1).
    **overrides
        Any key of :data:`DEFAULT_EXECUTION`; ``None`` values are ignored (= "not set").

    Returns
    -------
    params : dict
        ValueError on an unknown key, a non-numeric value or one outside the bounds, naming it
        (:func:`check_execution_value`).
    """
    params = dict(DEFAULT_EXECUTION)
    for where, source in (("execution", phase.get("execution") or {}), ("override", overrides)):
        for key, value in source.items():
            if key not in DEFAULT_EXECUTION:
                raise ValueError(f"{where}.{key}: unknown execution setting; valid: {sorted(DEFAULT_EXECUTION)}")
            if value is not None:
                params[key] = check_execution_value(key, value, f"{where}.{key}")
    check_determined(phase, params["allow_undetermined"])
    return params


def check_determined(phase, allow_undetermined=0.0):
    """Refuse a phase whose compliant-axis count the learner marked undetermined (``confidence.determined``
    false in its translation or rotation block) unless ``allow_undetermined`` is set: the count written was
    the learner's ``--when-unsure`` choice, not what the demonstrations showed.

    Parameters
    ----------
    phase : dict
        One entry of ``policy['phases']``.
    allow_undetermined : float
        Nonzero: run it anyway.

    Raises
    ------
    ValueError
        Naming the part, the probabilities and how to run it anyway.
    """
    if allow_undetermined:
        return
    for part in ("translation", "rotation"):
        conf = (phase.get(part) or {}).get("confidence") if isinstance(phase.get(part), dict) else None
        if isinstance(conf, dict) and conf.get("determined") is False:
            p = conf.get("p_n_axes") if isinstance(conf.get("p_n_axes"), dict) else {}
            ps = ", ".join(f"{k}: {v:.2f}" for k, v in sorted(p.items(), key=lambda kv: str(kv[0]))
                           if isinstance(v, (int, float)) and not isinstance(v, bool) and v >= 0.005)
            raise ValueError(f"{part}.confidence: the compliant-axis count is undetermined (probability {ps}; the "
                             f"learner wrote {conf.get('n_axes')} with --when-unsure "
                             f"{conf.get('when_unsure', '?')}); refusing to execute. Record the suggested "
                             f"demonstration and learn again, or set the execution setting allow_undetermined: 1")


def lmc_overrides(overrides):
    """The entries of ``overrides`` that are LMC execution settings (keys of :data:`DEFAULT_EXECUTION`).

    A mixed policy passes one override set to every phase; an LMC phase takes these, a search phase the rest.
    """
    return {k: v for k, v in overrides.items() if k in DEFAULT_EXECUTION}


def parse_overrides(text):
    """Execution overrides from a YAML mapping (the executor node's ``execution`` parameter); ``""`` = none.

    Raises
    ------
    ValueError
        Not a mapping, a key that is not in :data:`DEFAULT_EXECUTION` (the message lists the valid ones), or
        a value outside the bounds (:func:`check_execution_value`, named ``execution.<key>``).
    yaml.YAMLError
        Not YAML.
    """
    overrides = yaml.safe_load(text) if text else {}
    if not isinstance(overrides, dict) or set(overrides) - set(DEFAULT_EXECUTION):
        raise ValueError(f"execution: expected a YAML mapping of {sorted(DEFAULT_EXECUTION)}, got {text!r}")
    for key, value in overrides.items():
        if value is not None:
            check_execution_value(key, value, f"execution.{key}")
    return overrides
