"""coupler world: a multi-phase task with a rotational phase -- push the lugged peg down, then twist it to lock.

Demonstrations reach the lock with teacher phases 0 -> 1; ``learn_multiphase(demos, 2)`` with rotation and
torque features gives one translational phase (-z) and one rotational phase (+z); the learned policy locks
from an unseen start (3 mm off the axis, 10 deg of yaw) through ``run_trial``.
"""
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from lmc_msgs_py.rotations import yaw_of
from lmc_sim_bridge.worlds import get_world, goal_test

from lmc.bench.convergence import COUPLER_SEGMENTATION as SEG  # noqa: E402


@pytest.fixture(scope="module")
def demos():
    from lmc_sim_bridge.teacher import run_demo_inprocess

    return [run_demo_inprocess("coupler", i, 0) for i in range(2)]


@pytest.fixture(scope="module")
def learned(demos):
    from lmc_learning.multiphase import learn_multiphase

    return learn_multiphase(demos, 2, seg_params=dict(SEG))


def test_world_success_needs_orientation():
    spec = get_world("coupler")
    g = spec.geometry
    inserted = np.array(g["hole_center"]) - [0, 0, g["depth"]]
    q_slot = spec.start.quat_xyzw
    q_lock = (Rotation.from_euler("z", g["lock_yaw"]) * Rotation.from_quat(q_slot)).as_quat()
    assert not goal_test(spec, inserted, 0.0, q_slot)
    assert goal_test(spec, inserted, 0.0, q_lock)
    assert not goal_test(spec, inserted + [0, 0, 0.01], 0.0, q_lock)  # locked yaw but not inserted
    with pytest.raises(ValueError, match="orientation"):
        spec.goal_reached(inserted)
    # the socket turned by 5 deg: the lock is 5 deg further
    moved = get_world("coupler", object_offset=(0.0, 0.0, math.radians(5)))
    assert not goal_test(moved, inserted, 0.0, (Rotation.from_euler("z", g["lock_yaw"] - g["lock_tol"] + 0.02)
                                                 * Rotation.from_quat(q_slot)).as_quat())


def test_demo_reaches_lock_with_phases_0_then_1(demos):
    g = get_world("coupler").geometry
    for d in demos:
        assert d.meta["done"], d.name
        ph = np.asarray(d.phase)
        assert ph[0] == 0 and ph[-1] == 1 and np.all(np.diff(ph) >= 0)
        yaw = math.degrees(yaw_of(d.quat_xyzw[-1]) - g["slot_yaw"])
        yaw = (yaw + 180) % 360 - 180
        assert yaw > math.degrees(g["lock_yaw"] - g["lock_tol"])
        assert g["hole_center"][2] - d.position_world[-1, 2] > g["goal_depth"]


def test_segmentation_two_phases_one_rotational(demos, learned):
    policy, summary, model = learned
    assert len(policy["phases"]) == 2
    p0, p1 = policy["phases"]
    d0 = np.asarray(p0["translation"]["desired_direction"])
    assert d0 @ [0, 0, -1] > math.cos(math.radians(10))
    assert p0["rotation"]["desired_direction"] is None
    r1 = np.asarray(p1["rotation"]["desired_direction"])
    assert r1 @ [0, 0, 1] > math.cos(math.radians(10))
    assert p1["translation"]["desired_direction"] is None
    assert policy["hmm"]["online"]["state_features"] == ["position", "rotation"]
    # boundaries near the teacher's switch (measured 0.01-0.13 s late: the twist starts once the tip is down)
    for d, seg in zip(demos, p1["diagnostics"]["segments"]):
        t_true = d.t[np.flatnonzero(np.diff(d.phase))[0] + 1]
        assert abs(seg["t_start"] - t_true) < 0.2, (d.name, seg, t_true)


def test_execution_locks_from_unseen_start(learned):
    from lmc.bench.trials import run_trial

    policy = learned[0]
    spec = get_world("coupler")
    q = (Rotation.from_euler("z", -10, degrees=True) * Rotation.from_quat(spec.start.quat_xyzw)).as_quat()
    # two demonstrations leave the lock phase's rotational axis count undetermined (p(0) ~ 0.86), which the
    # executor refuses unless allowed; this test is about the motion, so it allows it
    r = run_trial("coupler", policy, np.asarray(spec.start.center) + [0.003, -0.001, 0.0], q,
                  object_offset=(0.0005, -0.0005, math.radians(3)), max_time=15.0,
                  execution={"allow_undetermined": 1})
    assert r.success, r.as_dict()
    assert r.state == "done" and r.peak_force < 30
