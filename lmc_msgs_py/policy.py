"""The policy file: YAML of plain types, ``schema: lmc-policy/1``, checked field by field on load.

Layout::

    schema: lmc-policy/1
    frame: world
    source: {bags: [...], created: ISO-8601, version: ...}
    phases:
      - name: ...
        kind: lmc            # optional, "lmc" (default) or "search"
        translation: {desired_direction: [x, y, z] or null, speed: m/s, compliant_axes: [[x, y, z], ...],
                      stiffness: 3x3 N/m, damping: 3x3 N s/m,
                      confidence: {...}}   # optional, see _check_confidence
        rotation:    {desired_direction: [...] or null, speed: rad/s, compliant_axes: [...],
                      stiffness: 3x3 N m/rad, damping: 3x3 N m s/rad}
        pitch: m/rad or null
        controller: impedance  # optional: impedance (the LMC, default), force (eq. 2.2), low_gravity (eq. 2.6)
        force_gains: {...}   # optional, force / low_gravity only: FORCE_GAIN_BOUNDS keys (plain numbers, or
                             # direction: [x, y, z], object_mass / contact_stiffness: null)
        diagnostics: {...}   # free-form plain types
        execution: {...}     # optional executor settings (leash, timeout, ...), plain numbers
        centre_of_compliance: tooltip  # optional, any kind: tooltip (default), wrist, or [x, y, z] m from
                             # the TCP in the tool frame; the point whose pose, velocity and torque the
                             # phase's gains and goals refer to (lmc_msgs_py.frames.centre_offset)
      - name: ...
        kind: search         # instead of translation / rotation / pitch:
        search:              # lmc_learning.search.SearchLearner.to_dict(); d = dim, K = len(weights)
          kind: search       # optional, if given "search"
          frame: start       # optional, if given "start" (world axes, origin at the search start)
          dim: 2 | 3         # state (x, y) m or (x, y, yaw) m, m, rad
          state: [x, y(, yaw)]                               # optional, if given as dim says
          distribution: {weights: (K,) >= 0 summing to 1, means: (K, d),
                         covariances: (K, d, d) symmetric positive definite}
          dynamics: {dt: s > 0, mean: (d + 6,), cov: (d + 6, d + 6) symmetric PSD with its Δs block
                     [:d, :d] positive definite, state: [...], order: [dx, dy(, dyaw), -F_x, ..., -T_z]}
          params: {...}      # optional, SearchLearner constructor arguments only
          diagnostics: {...} # optional; bic {K: number}, n_demos int, n_effective number are read back
        plan: {...}          # optional planner settings (not checked here)
        path: [[...], ...]   # optional precomputed path (checked by the search controller)
        fallback: false      # optional; true: entered only when the phase before it stalls short of its
                             # goal, then the sequence resumes (lmc_control.runner.PolicyRunner)
    hmm: {...}               # optional, multi-phase policies (segmentation issue)

See :func:`_check_search_block` for the checks of a search phase's ``search:`` block: everything
``SearchLearner.from_dict`` checks at execution time and more (written here: ``lmc_msgs_py`` must not import
``lmc_learning``; tests/test_policy_search_block.py guards the copied names against drift).
"""
from __future__ import annotations

import datetime as _dt
from pathlib import Path

import numpy as np
import yaml

from .frames import centre_offset

SCHEMA = "lmc-policy/1"
PHASE_KINDS = ("lmc", "search")

MAX_FILE_BYTES = 2 * 1024 * 1024
"""A policy file larger than this is refused before it is parsed (learned policies are a few kB; a search
phase with a precomputed path some 100 kB); parsing and checking 2 MiB takes a few seconds."""

MAX_ABS = 1e9
"""No number outside ``diagnostics``, ``source`` and ``hmm.selection`` may exceed this in magnitude: the
policy's numbers are metres, radians, seconds, newtons and their products, none of which comes near it."""

MOTION_BOUNDS = {
    "translation": {"speed": 1.0, "stiffness": 1e5, "damping": 1e4},
    "rotation": {"speed": 2 * np.pi, "stiffness": 1e4, "damping": 1e3},
}
"""Upper bounds of a motion block: speed (m/s, rad/s), the largest eigenvalue of the stiffness (N/m,
N m/rad) and of the damping (N s/m, N m s/rad). They are the limits of a robot arm with a human beside it,
a factor of ten or more above what demonstrations give; a value beyond them is a corrupted file."""

EXECUTION_BOUNDS = {
    "leash": (0.0, 0.5), "leash_angle": (0.0, np.pi), "force_limit": (0.0, 200.0),
    "torque_limit": (0.0, 30.0), "timeout": (0.0, 3600.0), "goal_tolerance": (0.0, 1.0),
    "goal_distance": (0.0, 10.0), "goal_along": (-10.0, 10.0), "contact_force": (0.0, 200.0),
    "contact_torque": (0.0, 30.0), "stall_speed": (0.0, 1.0), "stall_angular_speed": (0.0, 2 * np.pi),
    "stall_time": (0.0, 3600.0), "taut_fraction": (0.0, 1.0), "max_dt": (0.0, 1.0),
    "allow_undetermined": (0.0, 1.0),
}
"""The keys a phase's ``execution:`` block may hold (``goal_position`` besides: 3 numbers within 10 m of the
origin), each with its (low, high) bounds: m, rad, N, N m, s, m/s, rad/s, and fractions
(``allow_undetermined``: 1 runs a phase whose compliant-axis count the learner marked undetermined). The force and
torque limits are the saturation of the commanded wrench: a bound keeps a file from switching it off."""


CONTROLLER_TYPES = ("impedance", "force", "low_gravity")
"""The values of an ``lmc`` phase's optional ``controller:`` (lmc_control.runner picks the controller by it)."""

FORCE_GAIN_BOUNDS = {
    "force": (0.0, 200.0), "kp": (0.0, 100.0), "ki": (0.0, 1e4), "integral_limit": (0.0, 200.0),
    "damping": (0.0, 1e4), "k_ri": (0.0, 1e3), "damping_orthogonal": (0.0, 1e4), "engage_force": (0.0, 200.0),
    "loop_rate": (1.0, 1e5), "apparent_mass": (1e-3, 1e3), "object_mass": (1e-3, 1e4),
    "contact_stiffness": (1.0, 1e9), "contact_damping": (0.0, 1e7), "force_median": (1.0, 99.0),
    "reaction_excluded": (0.0, 1.0), "reaction_angle": (0.1, 180.0),
}
"""The numeric keys of a ``force_gains:`` block (besides ``direction``) with their (low, high) bounds: N,
N/N, 1/s, N s/m, Hz, kg, N/m, a fraction, degrees (see lmc_control.low_gravity.DEFAULT_FORCE_GAINS for their
meaning); the stability bound of ``k_ri`` at the loop rate is checked when the controller is built."""

NULLABLE_GAINS = ("object_mass", "contact_stiffness")
"""``force_gains`` keys where null means "a fixed environment" / "a rigid contact"."""


class PolicyError(ValueError):
    """A policy file (or dict) that does not follow ``lmc-policy/1``; the message names the field."""


def _vec3(value, where, allow_null=False):
    if value is None:
        if allow_null:
            return None
        raise PolicyError(f"{where}: expected a list of 3 numbers, got null")
    arr = np.asarray(value, dtype=float) if _is_numeric_list(value) else None
    if arr is None or arr.shape != (3,):
        raise PolicyError(f"{where}: expected a list of 3 numbers, got {_describe(value)}")
    if not np.all(np.isfinite(arr)):
        raise PolicyError(f"{where}: expected finite numbers, got {value}")
    return arr


def _is_numeric_list(value):
    try:
        np.asarray(value, dtype=float)
        return True
    except (TypeError, ValueError, OverflowError):  # OverflowError: an int beyond float range (10**400)
        return False


def _describe(value):
    if _is_numeric_list(value) and np.ndim(value) > 0:
        return f"shape {np.asarray(value, dtype=float).shape}"
    return f"{type(value).__name__} {value!r}"[:80]


def _psd3(value, where):
    arr = np.asarray(value, dtype=float) if _is_numeric_list(value) else None
    if arr is None or arr.shape != (3, 3):
        raise PolicyError(f"{where}: expected a 3x3 symmetric PSD matrix, got {_describe(value)}")
    if not np.all(np.isfinite(arr)):
        raise PolicyError(f"{where}: expected finite numbers")
    if not np.allclose(arr, arr.T, atol=1e-9 * max(1.0, np.abs(arr).max())):
        raise PolicyError(f"{where}: expected a symmetric matrix, got asymmetric {arr.tolist()}")
    eig = np.linalg.eigvalsh(arr)
    if eig.min() < -1e-9 * max(1.0, np.abs(eig).max()):
        raise PolicyError(f"{where}: expected a positive semi-definite matrix, smallest eigenvalue {eig.min():.4g}")
    return arr


def _number(value, where, minimum=None, allow_null=False, maximum=None):
    if value is None and allow_null:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not _finite_scalar(value):
        raise PolicyError(f"{where}: expected a finite number, got {_describe(value)}")
    if minimum is not None and value < minimum:
        raise PolicyError(f"{where}: expected a number >= {minimum}, got {value}")
    if maximum is not None and value > maximum:
        raise PolicyError(f"{where}: expected a number <= {maximum:.6g}, got {value:.6g}")
    return float(value)


def _finite_scalar(value):
    """True for a number that is finite as a float (a Python int beyond float range is not)."""
    try:
        return bool(np.isfinite(float(value)))
    except (OverflowError, TypeError, ValueError):
        return False


def _max_eig_at_most(arr, bound, where, unit):
    top = float(np.linalg.eigvalsh(arr).max())
    if top > bound:
        raise PolicyError(f"{where}: largest eigenvalue {top:.4g} {unit} exceeds the bound {bound:.4g} {unit}")


_UNITS = {"translation": ("m/s", "N/m", "N s/m"), "rotation": ("rad/s", "N m/rad", "N m s/rad")}


def _check_motion(block, where, part="translation"):
    if not isinstance(block, dict):
        raise PolicyError(f"{where}: expected a mapping, got {_describe(block)}")
    for key in ("desired_direction", "speed", "compliant_axes", "stiffness", "damping"):
        if key not in block:
            raise PolicyError(f"{where}.{key}: missing")
    d = _vec3(block["desired_direction"], f"{where}.desired_direction", allow_null=True)
    if d is not None and abs(np.linalg.norm(d) - 1.0) > 1e-3:
        raise PolicyError(f"{where}.desired_direction: expected a unit vector, got norm {np.linalg.norm(d):.4g}")
    bounds, units = MOTION_BOUNDS[part], _UNITS[part]
    _number(block["speed"], f"{where}.speed", minimum=0.0, maximum=bounds["speed"])
    axes = block["compliant_axes"]
    if not isinstance(axes, list) or len(axes) > 3:
        raise PolicyError(f"{where}.compliant_axes: expected a list of 0-3 unit vectors, got {_describe(axes)}")
    axes_arr = [_vec3(a, f"{where}.compliant_axes[{i}]") for i, a in enumerate(axes)]
    K = _psd3(block["stiffness"], f"{where}.stiffness")
    _max_eig_at_most(K, bounds["stiffness"], f"{where}.stiffness", units[1])
    _max_eig_at_most(_psd3(block["damping"], f"{where}.damping"), bounds["damping"], f"{where}.damping",
                     units[2])
    for i, a in enumerate(axes_arr):
        a = a / np.linalg.norm(a)
        if np.linalg.norm(K @ a) > 1e-6 * max(1.0, np.abs(K).max()):
            raise PolicyError(f"{where}.stiffness: must be zero along compliant_axes[{i}] = {a.tolist()}")
    if block.get("confidence") is not None:
        _check_confidence(block["confidence"], f"{where}.confidence", len(axes_arr))


CONFIDENCE_WHEN_UNSURE = ("stiff", "compliant", "likely", "bic", "fail")
"""What a learner writes for an undetermined compliant-axis count (= lmc_learning.lmc.WHEN_UNSURE)."""


def _check_confidence(block, where, n_axes):
    """A motion block's optional ``confidence:`` (the learner's ``confidence_dict``): a probability per
    compliant-axis count "0".."3" summing to 1, the count written (= the number of compliant axes), whether
    it was determined, 95 % cones in degrees (or null), and an optional next-demonstration suggestion."""
    _mapping(block, where)
    _require(block, ("n_axes", "p_n_axes", "determined"), where)
    n = _integer(block["n_axes"], f"{where}.n_axes", minimum=0)
    if n != n_axes:
        raise PolicyError(f"{where}.n_axes: expected {n_axes} (the number of compliant_axes), got {n}")
    p = _mapping(block["p_n_axes"], f"{where}.p_n_axes")
    if sorted(str(k) for k in p) != ["0", "1", "2", "3"]:
        raise PolicyError(f"{where}.p_n_axes: expected the counts '0', '1', '2', '3' as keys, got "
                          f"{_type_of(sorted(p, key=str))}")
    total = 0.0
    for k, v in p.items():
        total += _number(v, f"{where}.p_n_axes.{k}", minimum=0.0, maximum=1.0)
    if abs(total - 1.0) > 1e-4:
        raise PolicyError(f"{where}.p_n_axes: expected probabilities summing to 1, got sum {total:.6g}")
    if not isinstance(block["determined"], bool):
        raise PolicyError(f"{where}.determined: expected true or false, got {_type_of(block['determined'])}")
    if "p_threshold" in block:
        _number(block["p_threshold"], f"{where}.p_threshold", minimum=0.5, maximum=1.0)
    if "when_unsure" in block and block["when_unsure"] not in CONFIDENCE_WHEN_UNSURE:
        raise PolicyError(f"{where}.when_unsure: expected one of {list(CONFIDENCE_WHEN_UNSURE)}, got "
                          f"{_type_of(block['when_unsure'])}")
    for key in ("direction_cone_deg", "axes_cone_deg"):
        if key in block:
            _number(block[key], f"{where}.{key}", minimum=0.0, maximum=180.0, allow_null=True)
    if "n_effective" in block:
        _number(block["n_effective"], f"{where}.n_effective", minimum=0.0)
    if "plausible_counts" in block:
        pc = block["plausible_counts"]
        if not isinstance(pc, list) or not all(isinstance(v, int) and not isinstance(v, bool) and 0 <= v <= 3
                                               for v in pc):
            raise PolicyError(f"{where}.plausible_counts: expected a list of counts 0-3, got {_type_of(pc)}")
    if block.get("suggest") is not None:
        sug = _mapping(block["suggest"], f"{where}.suggest")
        _require(sug, ("start_position", "why"), f"{where}.suggest")
        p0 = _vec3(sug["start_position"], f"{where}.suggest.start_position")
        if np.abs(p0).max() > 10.0:
            raise PolicyError(f"{where}.suggest.start_position: expected a point within 10 m of the world origin, "
                              f"got {p0.tolist()}")
        if "push_axis" in sug:
            _vec3(sug["push_axis"], f"{where}.suggest.push_axis")
        if not isinstance(sug["why"], str):
            raise PolicyError(f"{where}.suggest.why: expected a string, got {_type_of(sug['why'])}")


def policy_undetermined(policy):
    """Where a policy's compliant-axis counts are marked undetermined by the learner.

    Parameters
    ----------
    policy : dict
        A validated lmc-policy/1 dict.

    Returns
    -------
    list of str
        ``"phases[i].translation"`` / ``"phases[i].rotation"`` whose ``confidence.determined`` is false.
    """
    out = []
    for i, ph in enumerate(policy.get("phases") or []):
        if ph.get("kind", "lmc") != "lmc":
            continue
        for part in ("translation", "rotation"):
            conf = (ph.get(part) or {}).get("confidence")
            if isinstance(conf, dict) and conf.get("determined") is False:
                out.append(f"phases[{i}].{part}")
    return out


# ----------------------------------------------------------------------------------------------------
# the search block of a ``kind: search`` phase (lmc_learning.search.SearchLearner.to_dict())
# ----------------------------------------------------------------------------------------------------

#: state names per search dimension (= lmc_learning.search.STATE_NAMES)
SEARCH_STATE_NAMES = {2: ("x", "y"), 3: ("x", "y", "yaw")}
#: the action part of the pose-invariant dynamics (= lmc_learning.search.WRENCH_NAMES)
SEARCH_WRENCH_NAMES = ("-F_x", "-F_y", "-F_z", "-T_x", "-T_y", "-T_z")
#: ``search.params``: the SearchLearner constructor arguments besides ``dim``, and their kind
SEARCH_PARAMS = {"max_components": "int>=1", "contact_force": ">=0", "drop_depth": ">=0",
                 "point_spacing": ">=0", "yaw_scale": ">=0", "dynamics_dt": ">0", "min_std": "min_std",
                 "random_state": "int>=0"}
#: tolerance of ``sum(weights) == 1``
WEIGHT_SUM_TOL = 1e-6


def _type_of(value):
    return f"{type(value).__name__} {value!r}"[:80]


def _all_numbers(value):
    """True for a number or (nested) lists of numbers; bools, strings and None are not numbers."""
    if isinstance(value, (list, tuple)):
        return all(_all_numbers(v) for v in value)
    if isinstance(value, np.ndarray):
        return value.dtype.kind in "iuf"
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))


def _number_array(value, where, shape=None, ndim=None):
    """Finite float array of exactly ``shape`` (or of ``ndim`` dimensions) from (nested) lists of numbers."""
    want = f"shape {shape}" if shape is not None else f"{ndim}-D"
    if not _all_numbers(value):
        raise PolicyError(f"{where}: expected a list of numbers ({want}), got {_type_of(value)}")
    try:
        arr = np.asarray(value, dtype=float)
    except ValueError:
        raise PolicyError(f"{where}: expected a list of numbers ({want}), got a ragged list") from None
    except OverflowError:
        raise PolicyError(f"{where}: expected finite numbers, got an integer beyond float range") from None
    if shape is not None and arr.shape != tuple(shape):
        raise PolicyError(f"{where}: expected shape {tuple(shape)}, got {arr.shape}")
    if ndim is not None and arr.ndim != ndim:
        raise PolicyError(f"{where}: expected a {ndim}-D list of numbers, got shape {arr.shape}")
    bad = np.argwhere(~np.isfinite(arr))
    if bad.size:
        idx = tuple(int(i) for i in bad[0])
        raise PolicyError(f"{where}: expected finite numbers, got {arr[idx]} at index {list(idx)}")
    return arr


def _integer(value, where, minimum=None):
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise PolicyError(f"{where}: expected an integer, got {_type_of(value)}")
    if minimum is not None and value < minimum:
        raise PolicyError(f"{where}: expected an integer >= {minimum}, got {value}")
    return int(value)


def _mapping(value, where):
    if not isinstance(value, dict):
        raise PolicyError(f"{where}: expected a mapping, got {_type_of(value)}")
    return value


def _require(block, keys, where):
    for key in keys:
        if key not in block:
            raise PolicyError(f"{where}.{key}: missing")


def _names(value, expected, where):
    if not isinstance(value, list) or [str(v) for v in value] != list(expected) \
            or not all(isinstance(v, str) for v in value):
        raise PolicyError(f"{where}: expected {list(expected)}, got {_type_of(value)}")


def _symmetric_matrix(arr, where):
    """Symmetric up to 1e-9 of ``sqrt(a_ii a_jj)`` per entry (scale-free: m², rad², N² mix in one matrix)."""
    d = np.abs(np.diag(arr))
    excess = np.abs(arr - arr.T) - 1e-9 * np.sqrt(np.outer(d, d))
    if np.any(excess > 0):
        i, j = (int(v) for v in np.unravel_index(np.argmax(excess), arr.shape))
        raise PolicyError(f"{where}: expected a symmetric matrix, got [{i}][{j}] = {arr[i, j]:.6g} but "
                          f"[{j}][{i}] = {arr[j, i]:.6g}")


def _positive_definite(arr, where, what="matrix"):
    eig = np.linalg.eigvalsh(arr)
    if not eig.min() > 0:
        raise PolicyError(f"{where}: expected a positive definite {what}, smallest eigenvalue {eig.min():.4g}")


def _check_search_distribution(block, where, dim):
    _mapping(block, where)
    _require(block, ("weights", "means", "covariances"), where)
    w = _number_array(block["weights"], f"{where}.weights", ndim=1)
    k = len(w)
    if k < 1:
        raise PolicyError(f"{where}.weights: expected at least one mixture component, got none")
    if np.any(w < 0):
        i = int(np.argmin(w))
        raise PolicyError(f"{where}.weights: expected non-negative weights, got {w[i]} at index [{i}]")
    if abs(w.sum() - 1.0) > WEIGHT_SUM_TOL:
        raise PolicyError(f"{where}.weights: expected weights summing to 1, got sum {w.sum():.9g}")
    _number_array(block["means"], f"{where}.means", shape=(k, dim))
    cov = _number_array(block["covariances"], f"{where}.covariances", shape=(k, dim, dim))
    for i, c in enumerate(cov):
        _symmetric_matrix(c, f"{where}.covariances[{i}]")
        _positive_definite(c, f"{where}.covariances[{i}]", "covariance")


def _check_search_dynamics(block, where, dim):
    _mapping(block, where)
    _require(block, ("dt", "mean", "cov"), where)
    dt = _number(block["dt"], f"{where}.dt")
    if not dt > 0:
        raise PolicyError(f"{where}.dt: expected a positive number of seconds, got {dt}")
    n = dim + 6
    _number_array(block["mean"], f"{where}.mean", shape=(n,))
    cov = _number_array(block["cov"], f"{where}.cov", shape=(n, n))
    _symmetric_matrix(cov, f"{where}.cov")
    var = np.diag(cov)
    if np.any(var <= 0):
        i = int(np.argmin(var))
        raise PolicyError(f"{where}.cov: expected positive variances on the diagonal, got {var[i]:.4g} at [{i}][{i}]")
    corr = cov / np.sqrt(np.outer(var, var))
    eig = np.linalg.eigvalsh(corr)
    if eig.min() < -1e-9:
        raise PolicyError(f"{where}.cov: expected a positive semi-definite matrix, smallest eigenvalue of its "
                          f"correlation matrix {eig.min():.4g}")
    # conditioning on the planned Δs inverts this block (lmc_learning.search.condition_gaussian): it must
    # not be singular, judged on the correlation scale (Δx, Δy in m, Δyaw in rad)
    eig_ds = np.linalg.eigvalsh(corr[:dim, :dim])
    if not eig_ds.min() > 1e-12:
        raise PolicyError(f"{where}.cov[:{dim}, :{dim}]: expected a positive definite Δs block (it is inverted to "
                          f"condition on the planned Δs), smallest eigenvalue of its correlation matrix "
                          f"{eig_ds.min():.4g}")
    if "state" in block:
        _names(block["state"], SEARCH_STATE_NAMES[dim], f"{where}.state")
    if "order" in block:
        _names(block["order"], [f"d{s}" for s in SEARCH_STATE_NAMES[dim]] + list(SEARCH_WRENCH_NAMES),
               f"{where}.order")


def _check_search_params(block, where, dim):
    _mapping(block, where)
    for key, value in block.items():
        at = f"{where}.{key}"
        rule = SEARCH_PARAMS.get(key)
        if rule is None:
            raise PolicyError(f"{at}: unknown search learner parameter; valid: {sorted(SEARCH_PARAMS)}")
        if rule.startswith("int>="):
            _integer(value, at, minimum=int(rule[5:]))
        elif rule == ">=0":
            _number(value, at, minimum=0.0)
        elif rule == ">0":
            if not _number(value, at) > 0:
                raise PolicyError(f"{at}: expected a positive number, got {value}")
        else:  # min_std: per-axis floors (m, m[, rad]), at least dim of them
            arr = _number_array(value, at, ndim=1)
            if not dim <= len(arr) <= 3 or np.any(arr < 0):
                count = "3" if dim == 3 else "2 or 3"
                raise PolicyError(f"{at}: expected {count} numbers >= 0 (m, m[, rad]), got {arr.tolist()}")


def _check_search_diagnostics(block, where):
    """Free-form, except what ``SearchLearner.from_dict`` reads back."""
    _mapping(block, where)
    if "bic" in block:
        bic = _mapping(block["bic"], f"{where}.bic")
        for key, value in bic.items():
            try:
                ok = not isinstance(key, bool) and int(key) >= 1 and float(key) == int(key)
            except (TypeError, ValueError):
                ok = False
            if not ok:
                raise PolicyError(f"{where}.bic: expected mixture sizes (integers >= 1) as keys, got {key!r}")
            _number(value, f"{where}.bic[{key}]")
    if "n_demos" in block:
        _integer(block["n_demos"], f"{where}.n_demos", minimum=0)
    if "n_effective" in block:
        _number(block["n_effective"], f"{where}.n_effective", minimum=0.0)


def _check_search_block(block, where):
    """Check a ``kind: search`` phase's ``search:`` block field by field (what ``SearchLearner.from_dict``
    and the search controller rely on); raise :class:`PolicyError` naming the field."""
    _mapping(block, where)
    _require(block, ("dim", "distribution", "dynamics"), where)
    if "kind" in block and block["kind"] != "search":
        raise PolicyError(f"{where}.kind: expected 'search', got {block['kind']!r}")
    if "frame" in block and block["frame"] != "start":
        raise PolicyError(f"{where}.frame: expected 'start' (world axes, origin at the search start), "
                          f"got {block['frame']!r}")
    dim = block["dim"]
    if isinstance(dim, (bool, np.bool_)) or not isinstance(dim, (int, np.integer)) or dim not in (2, 3):
        raise PolicyError(f"{where}.dim: expected 2 (x, y) or 3 (x, y, yaw), got {_type_of(dim)}")
    dim = int(dim)
    if "state" in block:
        _names(block["state"], SEARCH_STATE_NAMES[dim], f"{where}.state")
    _check_search_distribution(block["distribution"], f"{where}.distribution", dim)
    _check_search_dynamics(block["dynamics"], f"{where}.dynamics", dim)
    if "params" in block:
        _check_search_params(block["params"], f"{where}.params", dim)
    if "diagnostics" in block:
        _check_search_diagnostics(block["diagnostics"], f"{where}.diagnostics")


def validate_policy(policy) -> dict:
    """Check a policy dict against ``lmc-policy/1``; return it unchanged or raise :class:`PolicyError`."""
    if not isinstance(policy, dict):
        raise PolicyError(f"policy: expected a mapping at the top level, got {_describe(policy)}")
    schema = policy.get("schema")
    if schema != SCHEMA:
        raise PolicyError(f"schema: expected {SCHEMA!r}, got {schema!r}")
    if policy.get("frame") != "world":
        raise PolicyError(f"frame: expected 'world', got {policy.get('frame')!r}")
    phases = policy.get("phases")
    if not isinstance(phases, list) or not phases:
        raise PolicyError(f"phases: expected a non-empty list, got {_describe(phases)}")
    for i, ph in enumerate(phases):
        where = f"phases[{i}]"
        if not isinstance(ph, dict):
            raise PolicyError(f"{where}: expected a mapping, got {_describe(ph)}")
        kind = ph.get("kind", "lmc")
        if kind not in PHASE_KINDS:
            raise PolicyError(f"{where}.kind: expected one of {list(PHASE_KINDS)}, got {kind!r}")
        if not isinstance(ph.get("name", ""), str):
            raise PolicyError(f"{where}.name: expected a string")
        fallback = ph.get("fallback", False)
        if not isinstance(fallback, bool):
            raise PolicyError(f"{where}.fallback: expected true or false, got {_describe(fallback)}")
        if fallback and (kind != "search" or i == 0):
            raise PolicyError(f"{where}.fallback: only a kind: search phase after another phase can be a "
                              f"fallback, got kind {kind!r} at index {i}")
        if kind == "lmc":
            for part in ("translation", "rotation"):
                if part not in ph:
                    raise PolicyError(f"{where}.{part}: missing")
                _check_motion(ph[part], f"{where}.{part}", part)
            pitch = _number(ph.get("pitch"), f"{where}.pitch", allow_null=True)
            if pitch is not None and abs(pitch) > 1.0:
                raise PolicyError(f"{where}.pitch: expected |pitch| <= 1 m/rad, got {pitch:.6g}")
            _check_controller(ph, where)
        elif kind == "search":
            if "search" not in ph:
                raise PolicyError(f"{where}.search: missing (SearchLearner.to_dict())")
            _check_search_block(ph["search"], f"{where}.search")
            if ph.get("plan") is not None:
                _mapping(ph["plan"], f"{where}.plan")
            if ph.get("path") is not None:
                _number_array(ph["path"], f"{where}.path", ndim=2)
        if "centre_of_compliance" in ph:
            try:
                centre_offset(ph["centre_of_compliance"], wrist_offset=np.zeros(3))
            except ValueError as exc:
                raise PolicyError(f"{where}.{exc}") from None
        _check_execution(ph.get("execution", {}), f"{where}.execution")
    if "hmm" in policy:
        _check_hmm_block(policy["hmm"])
    _check_numbers(policy, "")
    return policy


def _check_controller(ph, where):
    """An ``lmc`` phase's optional ``controller:`` and ``force_gains:`` (absent: impedance, as before)."""
    kind = ph.get("controller", "impedance")
    if kind not in CONTROLLER_TYPES:
        raise PolicyError(f"{where}.controller: expected one of {list(CONTROLLER_TYPES)}, got {_describe(kind)}")
    gains = ph.get("force_gains")
    if gains is None:
        gains = {}
    elif kind == "impedance":
        raise PolicyError(f"{where}.force_gains: only for controller force or low_gravity, got controller "
                          f"{kind!r}")
    gains = _mapping(gains, f"{where}.force_gains")
    for key, value in gains.items():
        at = f"{where}.force_gains.{key}"
        if key == "direction":
            d = _vec3(value, at, allow_null=True)
            if d is not None and not np.linalg.norm(d) > 0:
                raise PolicyError(f"{at}: expected a non-zero direction, got {d.tolist()}")
        elif key in FORCE_GAIN_BOUNDS:
            lo, hi = FORCE_GAIN_BOUNDS[key]
            _number(value, at, minimum=lo, maximum=hi, allow_null=key in NULLABLE_GAINS)
        else:
            raise PolicyError(f"{at}: unknown gain; valid: {sorted([*FORCE_GAIN_BOUNDS, 'direction'])}")
    if kind != "impedance" and gains.get("direction") is None and (ph.get("translation") or {}).get(
            "desired_direction") is None:
        raise PolicyError(f"{where}.force_gains.direction: controller {kind} needs a force-controlled direction "
                          f"(W); expected force_gains.direction or a translation.desired_direction, got none")


def _check_hmm_block(block):
    """The ``hmm:`` block's structure: what the executor's phase filter reads (the shapes are checked
    against each other when the model is built, ``lmc_learning.hmm.InputDrivenARHMM.from_dict``)."""
    _mapping(block, "hmm")
    _require(block, ("n_phases", "transitions", "state", "inputs", "startprob", "transition_weights",
                     "dynamics"), "hmm")
    k = _integer(block["n_phases"], "hmm.n_phases", minimum=1)
    for key in ("state", "inputs"):
        value = block[key]
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise PolicyError(f"hmm.{key}: expected a list of feature names, got {_type_of(value)}")
    p = _number_array(block["startprob"], "hmm.startprob", shape=(k,))
    if np.any(p < 0) or abs(p.sum() - 1.0) > 1e-6:
        raise PolicyError(f"hmm.startprob: expected probabilities (>= 0, summing to 1), got {p.tolist()}")
    _number_array(block["transition_weights"], "hmm.transition_weights", ndim=3)
    dyn = block["dynamics"]
    if not isinstance(dyn, list) or len(dyn) != k:
        raise PolicyError(f"hmm.dynamics: expected a list of {k} mappings (one per phase), got {_type_of(dyn)}")
    for i, entry in enumerate(dyn):
        _mapping(entry, f"hmm.dynamics[{i}]")
        _require(entry, ("A", "B", "covar"), f"hmm.dynamics[{i}]")
        for key in ("A", "B", "covar"):
            _number_array(entry[key], f"hmm.dynamics[{i}].{key}", ndim=2)
    if "online" in block and block["online"] is not None:
        online = _mapping(block["online"], "hmm.online")
        mapping = online.get("phase_to_policy")
        if mapping is not None and (not isinstance(mapping, list) or len(mapping) != k or not all(
                isinstance(v, int) and not isinstance(v, bool) and v >= 0 for v in mapping)):
            raise PolicyError(f"hmm.online.phase_to_policy: expected {k} policy phase indices, got "
                              f"{_type_of(mapping)}")
        # the phase filter's choices (lmc_control.phase_switch.PhaseSwitcher)
        for key, valid in (("evidence", ("motion", "contact", "motion+contact")),
                           ("order", ("left_to_right", "free")), ("transitions", ("input", "mean"))):
            if key in online and online[key] not in valid:
                raise PolicyError(f"hmm.online.{key}: expected one of {list(valid)}, got {_describe(online[key])}")
        if online.get("transition_matrix") is not None:
            _number_array(online["transition_matrix"], "hmm.online.transition_matrix", shape=(k, k))
    if block.get("contact") is not None:
        contact = _mapping(block["contact"], "hmm.contact")
        _require(contact, ("threshold", "p_free", "mean", "var"), "hmm.contact")
        _number(contact["threshold"], "hmm.contact.threshold")
        for key, shape in (("p_free", (k,)), ("mean", (k, 6)), ("var", (k, 6)), ("novel", (k,)),
                           ("pool_mean", (6,)), ("pool_var", (6,))):
            if key in contact:
                _number_array(contact[key], f"hmm.contact.{key}", shape=shape)


def _check_execution(block, where):
    if block is None:
        return
    if not isinstance(block, dict):
        raise PolicyError(f"{where}: expected a mapping, got {_describe(block)}")
    for key, value in block.items():
        at = f"{where}.{key}"
        if value is None:
            continue
        if key == "goal_position":
            p = _vec3(value, at)
            if np.abs(p).max() > 10.0:
                raise PolicyError(f"{at}: expected a point within 10 m of the world origin, got {p.tolist()}")
            continue
        if key not in EXECUTION_BOUNDS:
            raise PolicyError(f"{at}: unknown execution setting; valid: {sorted([*EXECUTION_BOUNDS, 'goal_position'])}")
        lo, hi = EXECUTION_BOUNDS[key]
        _number(value, at, minimum=lo, maximum=hi)


_FREE_FORM = ("diagnostics", "source", "selection", "warnings", "log_likelihood")
"""Blocks of free-form plain types (reports for people): not held to :data:`MAX_ABS` or to finiteness."""


def _check_numbers(node, where):
    """Every number finite and within :data:`MAX_ABS`, outside the free-form blocks; no non-plain types."""
    if isinstance(node, dict):
        for key, value in node.items():
            if key in _FREE_FORM:
                continue
            _check_numbers(value, f"{where}.{key}" if where else str(key))
    elif isinstance(node, (list, tuple)):
        for i, value in enumerate(node):
            _check_numbers(value, f"{where}[{i}]")
    elif isinstance(node, (bool, str)) or node is None:
        return
    elif isinstance(node, (int, float, np.integer, np.floating)):
        if not _finite_scalar(node) or abs(node) > MAX_ABS:
            raise PolicyError(f"{where}: expected a finite number of magnitude <= {MAX_ABS:.0e}, got {node!r}")
    else:
        raise PolicyError(f"{where}: expected plain YAML types, got {type(node).__name__}")


_SAFE_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)  # libyaml where installed: ~30x faster


def _load_yaml_without_aliases(text):
    """``yaml.safe_load`` that refuses aliases (``*name``): policies never need them, and nested aliases let
    a 2 kB file expand to gigabytes (a "billion laughs" file). The events are scanned first, so an alias is
    refused before anything is built."""
    for event in yaml.parse(text, Loader=_SAFE_LOADER):
        if isinstance(event, yaml.AliasEvent):
            mark = event.start_mark
            where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark is not None else ""
            raise yaml.YAMLError(f"YAML aliases (*name) are not allowed in a policy file{where}")
    return yaml.load(text, Loader=_SAFE_LOADER)  # noqa: S506 -- a safe loader


def to_plain(obj):
    """numpy arrays / scalars -> lists / floats, recursively, so ``yaml.safe_dump`` accepts the result."""
    if isinstance(obj, dict):
        return {str(k): to_plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_plain(obj.tolist())
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating):
        return float(obj)
    return obj


def new_policy(phases, bags=(), hmm=None, **extra) -> dict:
    """Assemble a policy dict with the header filled in."""
    from lmc_msgs_py import __version__

    pol = {
        "schema": SCHEMA,
        "frame": "world",
        "source": {"bags": [str(b) for b in bags],
                   "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
                   "version": __version__},
        "phases": list(phases),
    }
    if hmm is not None:
        pol["hmm"] = hmm
    pol.update(extra)
    return to_plain(pol)


class _NoAliasDumper(yaml.SafeDumper):
    """Writes an object referenced twice out twice: :func:`load_policy` refuses aliases."""

    def ignore_aliases(self, data):
        return True


def dump_policy(policy) -> str:
    """A policy (or any plain-type dict) as YAML text without anchors or aliases, keys in their order."""
    return yaml.dump(to_plain(policy), Dumper=_NoAliasDumper, sort_keys=False, default_flow_style=None)


def save_policy(policy, path) -> Path:
    """Validate and write a policy as YAML; returns the path."""
    policy = to_plain(policy)
    validate_policy(policy)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(dump_policy(policy))
    return path


def load_policy(path) -> dict:
    """Read and validate a policy file; :class:`PolicyError` names what is wrong."""
    path = Path(path)
    if not path.is_file():
        raise PolicyError(f"{path}: no such policy file" + (" (it is a directory)" if path.is_dir() else ""))
    try:
        size = path.stat().st_size
        if size > MAX_FILE_BYTES:
            raise PolicyError(f"{path}: {size} bytes; a policy file holds at most {MAX_FILE_BYTES} bytes")
        data = _load_yaml_without_aliases(path.read_bytes().decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise PolicyError(f"{path}: not a UTF-8 text file ({exc.reason} at byte {exc.start})") from None
    except OSError as exc:
        raise PolicyError(f"{path}: cannot read ({exc.strerror})") from None
    except yaml.YAMLError as exc:
        raise PolicyError(f"{path}: not valid YAML ({' '.join(str(exc).split())})") from None
    except RecursionError:
        raise PolicyError(f"{path}: nested too deeply to be a policy") from None
    try:
        return validate_policy(data)
    except PolicyError as exc:
        raise PolicyError(f"{path}: {exc}") from None
