"""The policy file: YAML of plain types, ``schema: lmc-policy/1``, checked field by field on load.

Layout (see docs/POLICY.md)::

    schema: lmc-policy/1
    frame: world
    source: {bags: [...], created: ISO-8601, version: ...}
    phases:
      - name: ...
        kind: lmc            # optional, default "lmc"; later: "search"
        translation: {desired_direction: [x, y, z] or null, speed: m/s, compliant_axes: [[x, y, z], ...],
                      stiffness: 3x3 N/m, damping: 3x3 N s/m}
        rotation:    {desired_direction: [...] or null, speed: rad/s, compliant_axes: [...],
                      stiffness: 3x3 N m/rad, damping: 3x3 N m s/rad}
        pitch: m/rad or null
        diagnostics: {...}   # free-form plain types
        execution: {...}     # optional executor settings (leash, timeout, ...), plain numbers
    hmm: {...}               # optional, multi-phase policies (segmentation issue)
    search: {...}            # optional, search phases (search issue)
"""
from __future__ import annotations

import datetime as _dt
from pathlib import Path

import numpy as np
import yaml

SCHEMA = "lmc-policy/1"
PHASE_KINDS = ("lmc", "search")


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
    except (TypeError, ValueError):
        return False


def _describe(value):
    if _is_numeric_list(value):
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


def _number(value, where, minimum=None, allow_null=False):
    if value is None and allow_null:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
        raise PolicyError(f"{where}: expected a finite number, got {_describe(value)}")
    if minimum is not None and value < minimum:
        raise PolicyError(f"{where}: expected a number >= {minimum}, got {value}")
    return float(value)


def _check_motion(block, where):
    if not isinstance(block, dict):
        raise PolicyError(f"{where}: expected a mapping, got {_describe(block)}")
    for key in ("desired_direction", "speed", "compliant_axes", "stiffness", "damping"):
        if key not in block:
            raise PolicyError(f"{where}.{key}: missing")
    d = _vec3(block["desired_direction"], f"{where}.desired_direction", allow_null=True)
    if d is not None and abs(np.linalg.norm(d) - 1.0) > 1e-3:
        raise PolicyError(f"{where}.desired_direction: expected a unit vector, got norm {np.linalg.norm(d):.4g}")
    _number(block["speed"], f"{where}.speed", minimum=0.0)
    axes = block["compliant_axes"]
    if not isinstance(axes, list) or len(axes) > 3:
        raise PolicyError(f"{where}.compliant_axes: expected a list of 0-3 unit vectors, got {_describe(axes)}")
    axes_arr = [_vec3(a, f"{where}.compliant_axes[{i}]") for i, a in enumerate(axes)]
    K = _psd3(block["stiffness"], f"{where}.stiffness")
    _psd3(block["damping"], f"{where}.damping")
    for i, a in enumerate(axes_arr):
        a = a / np.linalg.norm(a)
        if np.linalg.norm(K @ a) > 1e-6 * max(1.0, np.abs(K).max()):
            raise PolicyError(f"{where}.stiffness: must be zero along compliant_axes[{i}] = {a.tolist()}")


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
        if kind == "lmc":
            for part in ("translation", "rotation"):
                if part not in ph:
                    raise PolicyError(f"{where}.{part}: missing")
                _check_motion(ph[part], f"{where}.{part}")
            _number(ph.get("pitch"), f"{where}.pitch", allow_null=True)
        ex = ph.get("execution", {})
        if not isinstance(ex, dict):
            raise PolicyError(f"{where}.execution: expected a mapping")
    if "hmm" in policy and not isinstance(policy["hmm"], dict):
        raise PolicyError("hmm: expected a mapping")
    return policy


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


def save_policy(policy, path) -> Path:
    """Validate and write a policy as YAML; returns the path."""
    policy = to_plain(policy)
    validate_policy(policy)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(policy, sort_keys=False, default_flow_style=None))
    return path


def load_policy(path) -> dict:
    """Read and validate a policy file; :class:`PolicyError` names what is wrong."""
    path = Path(path)
    if not path.is_file():
        raise PolicyError(f"{path}: no such policy file")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise PolicyError(f"{path}: not valid YAML ({exc})") from None
    try:
        return validate_policy(data)
    except PolicyError as exc:
        raise PolicyError(f"{path}: {exc}") from None
