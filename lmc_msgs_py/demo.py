"""The in-memory form of one demonstration: time-aligned numpy arrays, world frame, SI units."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class Demo:
    """One demonstration, resampled on the pose stamps.

    Attributes
    ----------
    t : array, shape (n,)
        Seconds from the first pose message.
    position_world : array, shape (n, 3)
        TCP position in the world frame, m.
    quat_xyzw : array, shape (n, 4)
        TCP orientation, quaternion in (x, y, z, w) order (ROS and PyBullet order), world frame.
    force_world : array, shape (n, 3)
        Force the environment applies to the tool, world frame, N.
    torque_world : array, shape (n, 3)
        Torque the environment applies to the tool about the TCP, world frame, N m.
    intent_world : array, shape (n, 3) or None
        The teacher's true intention (unit vectors), when recorded; for scoring only.
    phase : array of int, shape (n,) or None
        The teacher's true phase id, when recorded; for scoring only.
    name : str
        Where it came from (bag path or a synthetic label).
    meta : dict
        Anything else worth carrying (topic names, dropped-sample counts ...).
    """

    t: np.ndarray
    position_world: np.ndarray
    quat_xyzw: np.ndarray
    force_world: np.ndarray
    torque_world: np.ndarray
    intent_world: np.ndarray | None = None
    phase: np.ndarray | None = None
    name: str = ""
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        n = len(self.t)
        for attr, width in (("position_world", 3), ("quat_xyzw", 4), ("force_world", 3), ("torque_world", 3)):
            arr = np.asarray(getattr(self, attr), dtype=float)
            if arr.shape != (n, width):
                raise ValueError(f"Demo {self.name!r}: {attr} must have shape ({n}, {width}), got {arr.shape}")
            setattr(self, attr, arr)
        self.t = np.asarray(self.t, dtype=float)

    def __len__(self):
        return len(self.t)

    @property
    def wrench_world(self) -> np.ndarray:
        """array, shape (n, 6): force then torque."""
        return np.hstack([self.force_world, self.torque_world])


def demo_at_centre(demo: Demo, centre="tooltip", wrist_offset=None) -> Demo:
    """The demonstration as seen at a centre of compliance rigidly attached to the tool.

    Parameters
    ----------
    demo : Demo
        TCP poses, wrench about the TCP (world axes).
    centre : str or sequence of 3 floats
        ``"tooltip"``, ``"wrist"`` or an offset from the TCP (m, tool frame), as a policy's
        ``centre_of_compliance`` (:func:`lmc_msgs_py.frames.centre_offset`).
    wrist_offset : array, shape (3,), optional
        TCP -> wrist, tool frame, m; default: where the bag's F/T frame sits (``meta['wrench_frame_offsets_tool']``
        of a bag recorded in the sensor frame), if it names exactly one frame.

    Returns
    -------
    Demo
        Positions of the centre and torques about it (orientation, force unchanged); ``meta['centre_offset_tool']``
        says which offset was applied. ``demo`` itself when the centre is the TCP.

    Raises
    ------
    ValueError
        A centre that is none of the above, or ``"wrist"`` with no offset given and none in the bag.
    """
    from dataclasses import replace

    from .frames import centre_offset, state_at_centre

    if wrist_offset is None and centre == "wrist":
        offsets = demo.meta.get("wrench_frame_offsets_tool") or {}
        if len(offsets) == 1:
            wrist_offset = next(iter(offsets.values()))
    try:
        r = centre_offset(centre, wrist_offset)
    except ValueError as exc:
        raise ValueError(f"{demo.name or 'demo'}: {exc} (the bag's wrench is not in an F/T sensor frame with a "
                         f"pose)" if centre == "wrist" and wrist_offset is None else str(exc)) from None
    if not np.any(r):
        return demo
    zeros = np.zeros_like(demo.position_world)
    p, _, tau = state_at_centre(demo.position_world, demo.quat_xyzw, zeros, zeros, demo.force_world,
                                demo.torque_world, r)
    return replace(demo, position_world=p, torque_world=tau, meta={**demo.meta, "centre_offset_tool": r.tolist()})
