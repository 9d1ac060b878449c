"""Moving bodies of a world in PyBullet: a compound of primitive parts with a mass, and its pose.

A world spec with a ``moving`` tuple (:class:`lmc_sim_bridge.worlds.floating.MovingBody`) gets one PyBullet
multibody per entry; :func:`body_pose` reads the pose of its frame back (the frame of the spec, not the
centre of mass PyBullet keeps).
"""
from __future__ import annotations

import pybullet

from lmc_msgs_py.rotations import quat_to_matrix_tuple

_GEOM = {"box": pybullet.GEOM_BOX, "sphere": pybullet.GEOM_SPHERE, "cylinder": pybullet.GEOM_CYLINDER,
         "capsule": pybullet.GEOM_CAPSULE}


def add_moving_body(client, body, soft_contact=None):
    """Create ``body`` (a MovingBody) in ``client``; returns its PyBullet body id.

    The parts are placed relative to the centre of mass (PyBullet's base frame is the inertial frame), with
    zero linear and angular damping (Bullet's defaults of 0.04 would stop a free object on their own).
    """
    com = body.com
    types, half, radii, lengths, pos, orn = [], [], [], [], [], []
    for p in body.parts:
        types.append(_GEOM[p.shape])
        half.append(list(p.size) if p.shape == "box" else [0.0, 0.0, 0.0])
        radii.append(p.size[0] if p.shape != "box" else 0.0)
        lengths.append(p.size[1] if p.shape in ("cylinder", "capsule") else 0.0)
        pos.append([p.position[i] - com[i] for i in range(3)])
        orn.append(list(p.quat_xyzw))
    col = client.createCollisionShapeArray(types, radii=radii, halfExtents=half, lengths=lengths,
                                           collisionFramePositions=pos, collisionFrameOrientations=orn)
    R = quat_to_matrix_tuple(body.quat_xyzw)
    start = [body.position[i] + sum(R[i][j] * com[j] for j in range(3)) for i in range(3)]
    bid = client.createMultiBody(body.mass, col, -1, start, list(body.quat_xyzw))
    client.changeDynamics(bid, -1, lateralFriction=body.friction, spinningFriction=0.0, rollingFriction=0.0,
                          restitution=0.0, linearDamping=0.0, angularDamping=0.0,
                          localInertiaDiagonal=list(body.inertia))
    if soft_contact is not None:
        client.changeDynamics(bid, -1, contactStiffness=soft_contact[0], contactDamping=soft_contact[1])
    return bid


def body_pose(client, bid, body):
    """Pose of ``body``'s frame (``MovingBody.position`` at the start), world: (position (3,), quat_xyzw (4,))."""
    p, q = client.getBasePositionAndOrientation(bid)
    R = quat_to_matrix_tuple(q)
    com = body.com
    origin = tuple(p[i] - sum(R[i][j] * com[j] for j in range(3)) for i in range(3))
    return origin, tuple(q)
