"""The teacher node as a real process over loopback DDS: a step uses the pose and twist of the wrench
sample's own stamp, whatever order the topics arrive in (a wrench 50 ms ahead of its pose was answered with
the previous pose's push, up to 7.5 N off, before the node waited for it), and a state sent twice (the
simulator's idle re-publish) is answered twice with the same wrench. Checked against the same scenario
stepped in process on the same states."""
import time
import types

import numpy as np
import pytest

pytestmark = [pytest.mark.ros]


def _states(position, n):
    """``n`` states 2 ms apart, the tool moving and pressing harder: (stamp ns, position, velocity,
    force)."""
    out = []
    for k in range(n):
        p = np.asarray(position) + np.array([1e-3, -4e-4, -5e-4]) * k
        v = np.array([0.5, -0.2, -0.25]) + 0.05 * k
        f = np.array([0.3 * k, 0.0, -1.0 - 0.5 * k])
        out.append((1_000_000_000 + k * 2_000_000, p, v, f))
    return out


def test_a_step_waits_for_its_own_pose_and_a_repeated_state_is_not_stepped_twice(tmp_path):
    from geometry_msgs.msg import PoseStamped, TwistStamped, WrenchStamped

    from _helpers import wait_until
    from lmc.procs import NodeGroup
    from lmc.ros_client import RosClient
    from lmc_msgs_py import convert
    from lmc_sim_bridge.teacher import make_teacher
    from lmc_sim_bridge.teaching import demo_rng

    position, quat = make_teacher("valley", 0, demo_rng(0, 0)).start_pose
    states = _states(position, 8)
    repeat = 4  # this state is sent twice
    answers = []
    client = RosClient("teacher_node_test")
    try:
        client.node.create_subscription(WrenchStamped, "/teacher_wrench", lambda m: answers.append(
            (convert.stamp_to_ns(m.header.stamp), convert.wrench_to_numpy(m))), 100)
        pubs = {"tcp_pose": client.node.create_publisher(PoseStamped, "/tcp_pose", 50),
                "tcp_twist": client.node.create_publisher(TwistStamped, "/tcp_twist", 50),
                "ft_wrench": client.node.create_publisher(WrenchStamped, "/ft_wrench", 50)}
        with NodeGroup(log_dir=tmp_path) as group:
            group.start("teacher", "teacher", {"world": "valley"})
            for pub in pubs.values():
                wait_until(lambda: pub.get_subscription_count() >= 1, 30.0, "the teacher subscribing")
            ok, msg = client.trigger("/lmc_teacher/start", 30)
            assert ok, msg
            sent = []
            for k, (stamp, p, v, f) in enumerate(states):
                pose = convert.new_pose_stamped()
                convert.fill_pose(pose, p, quat, stamp_ns=stamp)
                twist = convert.new_twist_stamped()
                convert.fill_twist(twist, v, np.zeros(3), stamp_ns=stamp)
                wrench = convert.new_wrench_stamped()
                convert.fill_wrench(wrench, f, np.zeros(3), stamp_ns=stamp)
                # odd samples: the wrench first, so the teacher holds it until its pose and twist come
                order = (["ft_wrench", "tcp_twist", "tcp_pose"] if k % 2 else
                         ["tcp_pose", "tcp_twist", "ft_wrench"])
                for topic in order:
                    pubs[topic].publish({"tcp_pose": pose, "tcp_twist": twist, "ft_wrench": wrench}[topic])
                    if k % 2 and topic == "ft_wrench":
                        time.sleep(0.05)  # the stimulus, not a wait: the wrench is in well before its pose
                sent.append(stamp)
                if k == repeat:  # the same state again, once answered
                    wait_until(lambda: len(answers) >= len(sent), 20,
                               lambda: f"answer {len(sent)}; {answers}")
                    for topic, m in (("tcp_pose", pose), ("tcp_twist", twist), ("ft_wrench", wrench)):
                        pubs[topic].publish(m)
                    sent.append(stamp)
                wait_until(lambda: len(answers) >= len(sent), 20, lambda: f"answer {len(sent)}; {answers}")
            group.check_alive()
            got = list(answers)  # before the node's zero wrench on the way out
    finally:
        client.close()
    assert [a[0] for a in got] == sent  # every sample answered once, in order

    ref = make_teacher("valley", 0, demo_rng(0, 0))  # the node's defaults: seed 0, demo_index 0
    expected = []
    for stamp, p, v, f in states:
        state = types.SimpleNamespace(position_world=p, quat_xyzw=np.asarray(quat), linear_velocity_world=v,
                                      angular_velocity_world=np.zeros(3), force_world=f,
                                      torque_world=np.zeros(3))
        expected.append(ref.step((stamp - states[0][0]) / 1e9, state).wrench6)
    expected.insert(repeat + 1, expected[repeat])  # the repeat: the same answer again
    np.testing.assert_allclose(np.array([a[1] for a in got]), np.array(expected), rtol=1e-9, atol=1e-12)
