"""Execution settings of an LMC phase: the defaults, how a phase and overrides combine, and why a phase ends.

Every phase controller reads them (:mod:`lmc_control.lmc_controller`, the baselines), and the search
controller and the runner need the key set to tell the LMC's overrides from their own; so they live below
all of them. A phase's optional ``execution:`` mapping overrides the defaults, and keyword overrides (node
parameters) override both.
"""
from __future__ import annotations

import numpy as np
import yaml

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
}
"""Execution settings and their defaults (units in the comments)."""

REASONS = ("goal", "stalled", "timeout")
"""Why a phase ended; ``goal`` and ``stalled`` end it normally, ``timeout`` is a failure."""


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
        ValueError on an unknown key or a non-numeric value, naming it.
    """
    params = dict(DEFAULT_EXECUTION)
    for where, source in (("execution", phase.get("execution") or {}), ("override", overrides)):
        for key, value in source.items():
            if key not in DEFAULT_EXECUTION:
                raise ValueError(f"{where}.{key}: unknown execution setting; valid: {sorted(DEFAULT_EXECUTION)}")
            if value is None:
                continue
            if key == "goal_along":
                if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
                    raise ValueError(f"{where}.goal_along: expected a finite number (m), got {value!r}")
                value = float(value)
            elif key == "goal_position":
                value = np.asarray(value, dtype=float)
                if value.shape != (3,) or not np.all(np.isfinite(value)):
                    raise ValueError(f"{where}.goal_position: expected 3 finite numbers, got {value.tolist()}")
            else:
                if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value) \
                        or value < 0:
                    raise ValueError(f"{where}.{key}: expected a finite number >= 0, got {value!r}")
                value = float(value)
            params[key] = value
    return params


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
        Not a mapping, or a key that is not in :data:`DEFAULT_EXECUTION` (the message lists the valid ones).
    yaml.YAMLError
        Not YAML.
    """
    overrides = yaml.safe_load(text) if text else {}
    if not isinstance(overrides, dict) or set(overrides) - set(DEFAULT_EXECUTION):
        raise ValueError(f"execution: expected a YAML mapping of {sorted(DEFAULT_EXECUTION)}, got {text!r}")
    return overrides
