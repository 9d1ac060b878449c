"""The arm models the simulator can load: the KUKA iiwa and the Franka Panda of ``pybullet_data``.

A model is data (:class:`ArmModel`): where its URDF is, the link the wrist F/T sensor joint is attached to and
its flange offset, the posture the IK starts from and pulls toward, the joint torque limits, and how its URDF
is cut to seven revolute joints followed by the sensor joint and the tool (so that every robot has joints
0-6 for the arm, joint 7 the sensor, link 7 the tool, and :class:`lmc_sim_bridge.physics.Robot` drives them
all the same way: ``tau = J^T w + ID(q, qdot, 0) + N^T(-D_null qdot)``).

* ``iiwa``: ``kuka_iiwa/model.urdf``, joint damping zeroed (PYBULLET_NOTES trap 4), flange 45 mm above
  ``lbr_iiwa_link_7``'s frame.
* ``panda``: ``franka_panda/panda.urdf`` without its hand, fingers and the massless ``panda_link8`` (the
  flange frame, 107 mm along ``panda_link7``'s z): the sensor joint takes ``panda_joint8``'s place, so
  the tool sits where a Panda's flange is. Torque limits 87 N m (joints 1-4) and 12 N m (5-7), the data
  sheet's and the URDF's. The URDF's inertias are a placeholder (0.1 kg m^2 on every link), which makes its
  wrist heavier than a real Panda's: a transferred policy meets a robot whose dynamics differ from the iiwa's.
"""
from __future__ import annotations

import os
from dataclasses import dataclass

import pybullet_data

__all__ = ["ArmModel", "ARM_MODELS", "ROBOT_NAMES", "get_arm_model", "arm_urdf_text"]


@dataclass(frozen=True)
class ArmModel:
    """One arm: its URDF and what the simulator needs to know about it.

    name : "iiwa" or "panda".
    urdf : path below ``pybullet_data.getDataPath()``.
    joint_names : the 7 revolute joints, base to wrist.
    flange_link : the link the F/T sensor joint is attached to.
    flange_z : m, from ``flange_link``'s frame to the flange face along its z.
    rest_q : rad, the IK's seed and null-space target (tool pointing down in front of the base).
    torque_limits : N m per joint.
    cut_from : the URDF text from this string to ``</robot>`` is dropped (hand, fingers), or None.
    mesh_prefix : the mesh filename prefix made absolute (``meshes/`` or ``package://meshes/``).
    """

    name: str
    urdf: str
    joint_names: tuple
    flange_link: str
    flange_z: float
    rest_q: tuple
    torque_limits: tuple
    cut_from: str | None
    mesh_prefix: str


ARM_MODELS = {
    "iiwa": ArmModel("iiwa", "kuka_iiwa/model.urdf", tuple(f"lbr_iiwa_joint_{i}" for i in range(1, 8)),
                     "lbr_iiwa_link_7", 0.045, (0.0, 0.55, 0.0, -1.65, 0.0, 0.95, 0.0),
                     (320.0, 320.0, 176.0, 176.0, 110.0, 40.0, 40.0), None, "meshes/"),  # iiwa 14 R820 data sheet
    # rest: elbow up, the wrist over the task 0.6 m in front; joint 4 and 6 inside their URDF limits
    # ([-3.07, -0.07], [-0.02, 3.75] rad)
    "panda": ArmModel("panda", "franka_panda/panda.urdf", tuple(f"panda_joint{i}" for i in range(1, 8)),
                      "panda_link7", 0.107, (0.0, 0.45, 0.0, -1.75, 0.0, 2.2, 0.785),
                      (87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0), '<link name="panda_link8">',
                      "package://meshes/"),
}
ROBOT_NAMES = tuple(ARM_MODELS)


def get_arm_model(name) -> ArmModel:
    """The :class:`ArmModel` called ``name``; ValueError listing the models for anything else."""
    if isinstance(name, ArmModel):
        return name
    if name not in ARM_MODELS:
        raise ValueError(f"robot: expected one of {', '.join(ROBOT_NAMES)}, got {name!r}")
    return ARM_MODELS[name]


def arm_urdf_text(model: ArmModel) -> str:
    """The model's URDF as text, mesh paths absolute, joint damping zeroed, cut after the arm (no
    ``</robot>``: the caller appends the sensor joint, the tool and the closing tag)."""
    path = os.path.join(pybullet_data.getDataPath(), model.urdf)
    src_dir = os.path.dirname(path)
    with open(path) as f:
        text = f.read()
    text = text.replace(f'filename="{model.mesh_prefix}', f'filename="{src_dir}/meshes/')
    text = text.replace('damping="0.5"', 'damping="0.0"')
    end = text.index(model.cut_from) if model.cut_from else text.rindex("</robot>")
    return text[:end]
