"""``lmc export POLICY --to fzi|franka [--phase N] -o FILE``: one phase's learned impedance as the
parameters of a real arm's Cartesian impedance controller.

Both targets take diagonal gains in one compliance frame. The frame is the eigenframe of the phase's
translational stiffness (``lmc_control.compliance_frame``); the gains are the diagonals of the stiffness
(and damping) blocks in it. What the target cannot hold is listed under ``dropped`` with its size: the
part of a block that is not diagonal in the common frame (its eigenframe differs from the translational
stiffness's), a gain clipped to the target's range, damping the target takes no gains for, and the
translation-rotation coupling (``pitch``).

- ``fzi``: a ROS 2 parameter file for FZI's ``cartesian_compliance_controller``: ``stiffness.{trans_x,
  trans_y, trans_z, rot_x, rot_y, rot_z}`` and ``compliance_ref_link`` under the controller's
  ``ros__parameters``; the compliance frame ``{name, parent, xyz, quat_xyzw}`` (a fixed link to add to the
  robot description: rotation of the eigenframe relative to the policy frame, ``world``) with the damping
  gains and ``dropped`` under ``lmc_export`` (a node no controller reads, so the file stays a valid
  ``--params-file``).
- ``franka``: the values of libfranka's ``set_stiffness_frame`` (``EE_T_K``, 4x4 column-major) and
  ``set_cartesian_stiffness`` (x, y, z in N/m, roll, pitch, yaw in N m/rad, in the K frame; clipped to
  the hardware's [10, 3000] and [1, 300]). The K frame moves with the end effector while the learned
  stiffness is fixed in the world, so ``EE_T_K`` holds at one end-effector orientation
  (``--ee-quat``, default 1 0 0 0: the tool pointing down), written beside it.
"""
from __future__ import annotations

import datetime
from pathlib import Path

import numpy as np
import yaml

from lmc_control.compliance_frame import (common_compliance_frame, compose, from_column_major,
                                          homogeneous_column_major)
from lmc_msgs_py.policy import PolicyError, load_policy
from lmc_msgs_py.rotations import matrix_to_quat, quat_normalize, quat_to_matrix

TARGETS = ("fzi", "franka")
EXACT_RTOL = 1e-9
"""A block whose diagonal leaves out more than this (relative Frobenius norm) is reported as dropped."""
FRANKA_RANGES = {"translation": (10.0, 3000.0), "rotation": (1.0, 300.0)}
"""libfranka's accepted Cartesian stiffness: N/m for x, y, z; N m/rad for roll, pitch, yaw."""
BLOCKS = (("translation", "stiffness"), ("translation", "damping"), ("rotation", "stiffness"),
          ("rotation", "damping"))
AXES = {"translation": ("trans_x", "trans_y", "trans_z"), "rotation": ("rot_x", "rot_y", "rot_z")}


def _floats(a):
    return [float(v) for v in np.asarray(a, float).ravel()]


def _phase(policy, index):
    phases = policy["phases"]
    if not 0 <= index < len(phases):
        raise ValueError(f"--phase: expected 0 to {len(phases) - 1} (the policy has {len(phases)} phase(s)), "
                         f"got {index}")
    phase = phases[index]
    if phase.get("kind", "lmc") != "lmc":
        raise ValueError(f"--phase {index}: a {phase.get('kind')} phase has no stiffness to export; choose "
                         f"an lmc phase")
    return phase


def export_phase(policy, phase=0, target="fzi", *, controller="cartesian_compliance_controller",
                 frame_name=None, ee_quat_xyzw=(1.0, 0.0, 0.0, 0.0), source=""):
    """The export document of one phase of a validated lmc-policy/1 dict.

    Parameters
    ----------
    policy : dict
        As :func:`lmc_msgs_py.policy.load_policy` returns it (gains in the policy frame, ``world``).
    phase : int
    target : {"fzi", "franka"}
    controller : str
        FZI: the controller's node name (the top key of its parameters).
    frame_name : str, optional
        FZI: name of the compliance link (default ``lmc_compliance_<phase>``).
    ee_quat_xyzw : array, shape (4,)
        Franka: end-effector orientation in the policy frame at which ``EE_T_K`` holds.
    source : str
        The policy file's name, written down.

    Returns
    -------
    dict
        Plain types, ready for ``yaml.safe_dump`` (see the module docstring for the layout).
    """
    if target not in TARGETS:
        raise ValueError(f"--to: expected one of {', '.join(TARGETS)}, got {target!r}")
    ph = _phase(policy, phase)
    blocks = {f"{part}.{kind}": np.asarray(ph[part][kind], float) for part, kind in BLOCKS}
    R, gains, residuals = common_compliance_frame(blocks)
    frame = policy.get("frame", "world")
    dropped = []
    for name, r in residuals.items():
        if r > EXACT_RTOL:
            dropped.append(f"{name}: {r:.3g} of it (relative Frobenius norm) is off-diagonal in the "
                           f"compliance frame (its eigenframe differs from translation.stiffness's)")
    if ph.get("pitch"):
        dropped.append(f"pitch: {float(ph['pitch']):.6g} m/rad of translation-rotation coupling (a diagonal "
                       f"stiffness has none)")
    info = {"target": target, "policy": str(source), "phase": int(phase),
            "phase_name": str(ph.get("name", "")),
            "created": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
            "policy_frame": frame,
            "damping": {a: float(g) for part in AXES for a, g in zip(AXES[part], gains[f"{part}.damping"])},
            "residual": {k: float(v) for k, v in residuals.items()}}
    if target == "fzi":
        dropped.append("damping: the compliance controller takes no damping gains (its damping comes from "
                       "solver.forward_dynamics); the diagonal damping in the compliance frame is under "
                       "lmc_export.damping")
        name = frame_name or f"lmc_compliance_{phase}"
        stiff = {a: float(g) for part in AXES for a, g in zip(AXES[part], gains[f"{part}.stiffness"])}
        info["compliance_frame"] = {"name": name, "parent": frame, "xyz": [0.0, 0.0, 0.0],
                                    "quat_xyzw": _floats(matrix_to_quat(R))}
        info["dropped"] = dropped
        return {controller: {"ros__parameters": {"compliance_ref_link": name, "stiffness": stiff}},
                "lmc_export": {"ros__parameters": info}}
    q_ee = quat_normalize(np.asarray(ee_quat_xyzw, float))
    EE_R_K = quat_to_matrix(q_ee).T @ R
    values = []
    for part in ("translation", "rotation"):
        lo, hi = FRANKA_RANGES[part]
        g = gains[f"{part}.stiffness"]
        clipped = np.clip(g, lo, hi)
        for axis, a, b in zip(AXES[part], g, clipped):
            if a != b:
                dropped.append(f"{part}.stiffness {axis}: {a:.6g} clipped to {b:g} (franka accepts {lo:g} to "
                               f"{hi:g})")
        values += _floats(clipped)
    dropped.append("damping: set_cartesian_stiffness takes no damping (libfranka damps critically itself); "
                   "the diagonal damping in the K frame is under lmc_export.damping")
    info["dropped"] = dropped
    return {"set_stiffness_frame": {"EE_T_K": homogeneous_column_major(EE_R_K)},
            "set_cartesian_stiffness": {"cartesian_stiffness": values},
            "valid_at": {"ee_quat_xyzw": _floats(q_ee), "frame": frame},
            "lmc_export": info}


def recompose(doc):
    """The four gain blocks in the policy frame, from an export document (what the target will apply).

    Returns
    -------
    dict of str -> array, shape (3, 3)
        ``translation.stiffness``, ``translation.damping``, ``rotation.stiffness``, ``rotation.damping``
        (damping from ``lmc_export.damping``, which neither target applies).
    """
    if "set_stiffness_frame" in doc:
        info = doc["lmc_export"]
        EE_R_K, _ = from_column_major(doc["set_stiffness_frame"]["EE_T_K"])
        R = quat_to_matrix(doc["valid_at"]["ee_quat_xyzw"]) @ EE_R_K
        k = doc["set_cartesian_stiffness"]["cartesian_stiffness"]
        stiff = dict(zip(AXES["translation"] + AXES["rotation"], k))
    else:
        info = doc["lmc_export"]["ros__parameters"]
        controller = next(key for key in doc if key != "lmc_export")
        stiff = doc[controller]["ros__parameters"]["stiffness"]
        R = quat_to_matrix(info["compliance_frame"]["quat_xyzw"])
    out = {}
    for part in AXES:
        out[f"{part}.stiffness"] = compose(R, [stiff[a] for a in AXES[part]])
        out[f"{part}.damping"] = compose(R, [info["damping"][a] for a in AXES[part]])
    return out


def render(doc, target):
    """The YAML text of an export document, with a header saying how to use it."""
    if target == "fzi":
        head = ("# FZI cartesian_compliance_controller parameters (lmc export). Add the fixed link "
                "lmc_export.compliance_frame\n# (name, parent, xyz, quat_xyzw) to the robot description, "
                "then load this file as the controller's\n# --params-file; `ros2 param set` of stiffness.* "
                "works live. lmc_export: what the export left out, and why.\n")
    else:
        head = ("# franka (libfranka / franka_ros2) Cartesian stiffness (lmc export): call "
                "set_stiffness_frame with EE_T_K\n# (column-major 4x4), then set_cartesian_stiffness (x, y, z "
                "N/m; roll, pitch, yaw N m/rad) while the\n# robot is idle. EE_T_K holds at "
                "valid_at.ee_quat_xyzw. lmc_export: what the export left out, and why.\n")
    return head + yaml.safe_dump(doc, sort_keys=False, default_flow_style=None, width=110)


def export_policy(policy_path, target, output, phase=0, **kw):
    """Load ``policy_path``, export ``phase`` for ``target`` into ``output``; returns the document.

    Raises
    ------
    PolicyError, ValueError, OSError
        A bad policy file, phase or target (one line naming it), or an unwritable output.
    """
    policy = load_policy(policy_path)
    doc = export_phase(policy, phase, target, source=Path(policy_path).name, **kw)
    Path(output).write_text(render(doc, target))
    return doc


__all__ = ["PolicyError", "TARGETS", "export_phase", "export_policy", "recompose", "render"]
