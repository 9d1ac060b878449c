"""The hand on the handle (lmc_sim_bridge.handle_teacher): its spring-damper and limits, and a dragged handle
teaching the valley in PyBullet without ROS (the browser test drives the same hand through the page)."""
import numpy as np
import pytest

from lmc_msgs_py.rotations import cross, quat_from_rotvec
from lmc_sim_bridge.handle_teacher import HandGains, HandleTeacher, hand_wrench, handle_point, saturate

DOWN = np.array([1.0, 0.0, 0.0, 0.0])  # tool pointing down (quat_xyzw)


def _wrench(p_target, p_tcp, v=np.zeros(3), w=np.zeros(3), q=DOWN, **kw):
    g = {**HandGains().__dict__, **kw}
    return hand_wrench(p_target, DOWN, p_tcp, q, v, w, tcp_offset=0.2, **g)


def test_saturate_keeps_direction_and_limits_norm():
    rng = np.random.default_rng(3)
    for _ in range(200):
        v = rng.normal(size=3) * rng.uniform(0.01, 100)
        lim = rng.uniform(0.1, 20)
        s = saturate(v, lim)
        assert np.linalg.norm(s) <= lim * (1 + 1e-12)
        assert np.allclose(s / np.linalg.norm(s), v / np.linalg.norm(v))
        if np.linalg.norm(v) <= lim:
            assert np.array_equal(s, v)


def test_the_spring_pulls_the_handle_toward_the_target_with_a_bounded_force():
    rng = np.random.default_rng(7)
    p_tcp = np.array([0.6, 0.0, 0.2])
    h = handle_point(p_tcp, np.diag([1.0, -1.0, -1.0]), 0.2)  # tool down: handle 0.2 m above the TCP
    assert np.allclose(h, [0.6, 0.0, 0.4])
    g = HandGains()
    for _ in range(100):
        off = rng.normal(size=3) * rng.uniform(1e-3, 1.0)
        w6 = _wrench(h + off, p_tcp)
        f = w6[:3]
        assert np.linalg.norm(f) <= g.f_spring_max * (1 + 1e-9)  # at rest only the spring acts
        assert f @ off > 0  # toward the target
        if np.linalg.norm(off) * g.k_p < g.f_spring_max:  # the linear range: K times the offset
            assert np.allclose(f, g.k_p * off)
    # moving fast: the damping adds, the total stays within f_max
    w6 = _wrench(h + [0, 0, -1.0], p_tcp, v=np.array([0.0, 0.0, -5.0]))
    assert np.linalg.norm(w6[:3]) <= g.f_max * (1 + 1e-9)


def test_the_push_acts_through_the_tool_point():
    """Force at the handle plus the hand's torque = the same force at the TCP plus the orientation spring:
    with the tool at its target orientation and at rest the torque about the TCP is zero."""
    p_tcp = np.array([0.6, 0.0, 0.2])
    for off in ([0.05, 0.0, -0.1], [0.0, 0.03, 0.0], [-0.02, 0.01, -0.2]):
        w6 = _wrench(handle_point(p_tcp, np.diag([1.0, -1.0, -1.0]), 0.2) + off, p_tcp)
        r = np.array([0.0, 0.0, 0.2])  # TCP -> handle
        assert np.allclose(w6[3:] + cross(r, w6[:3]), 0.0, atol=1e-12)
    # tilted 0.2 rad about x: the orientation spring turns it back (torque along -x about the TCP)
    q = quat_from_rotvec([0.2, 0.0, 0.0])
    from lmc_msgs_py.rotations import quat_multiply

    qt = quat_multiply(q, DOWN)
    w6 = hand_wrench(np.zeros(3), DOWN, p_tcp, qt, np.zeros(3), np.zeros(3), tcp_offset=0.2,
                     **{**HandGains().__dict__, "k_p": 0.0})
    assert w6[3] < 0 and abs(w6[4]) < 1e-9 and abs(w6[5]) < 1e-9


def test_hands_off_is_zero_and_bad_targets_are_refused_keeping_the_last():
    hand = HandleTeacher(0.2)
    state = ([0.6, 0.0, 0.2], DOWN, np.zeros(3), np.zeros(3))
    assert np.array_equal(hand.wrench(*state), np.zeros(6))
    hand.hold([0.6, 0.0, 0.3], DOWN)
    w_held = hand.wrench(*state)
    assert np.linalg.norm(w_held[:3]) > 1.0
    bad_targets = (([np.nan, 0, 0], DOWN), ([0, 0, 0], [0, 0, 0, 0]), ([0, 0], DOWN),
                   ([0, 0, 0], [np.inf, 0, 0, 1]))
    for bad in bad_targets:
        with pytest.raises(ValueError, match="handle target"):
            hand.hold(*bad)
    assert np.array_equal(hand.wrench(*state), w_held)
    hand.release()
    assert not hand.holding and np.array_equal(hand.wrench(*state), np.zeros(6))
    with pytest.raises(ValueError, match="k_p"):
        HandGains(k_p=-1.0)


class _Drag:
    """A person dragging the handle straight down by ``drop`` m over ``t_drag`` s from above one plate."""

    def __init__(self, spec, index, rng, drop=0.12, t_drag=2.0):
        from lmc_sim_bridge.worlds import TOOL_DOWN

        g = spec.geometry
        side = 1.0 if index % 2 == 0 else -1.0
        start = (np.array(g["bottom_point"]) + side * rng.uniform(0.045, 0.06) * np.array(g["across_dir"])
                 + rng.uniform(-0.02, 0.02) * np.array(g["bottom_dir"]) + [0.0, 0.0, 0.085])
        self.q = np.array(TOOL_DOWN, float)
        self.start_pose = (start, self.q)
        self.hand = HandleTeacher(spec.tool.tcp_offset)
        self.a = self.hand.handle_of(start, self.q)
        self.b = self.a + [0.0, 0.0, -drop]
        self.t_drag, self.done = t_drag, False

    def step(self, t, s):
        from lmc_sim_bridge.teaching import TeacherOutput

        u = min(1.0, t / self.t_drag)
        self.hand.hold(self.a + u * (self.b - self.a), self.q)
        w6 = self.hand.wrench(s.position_world, s.quat_xyzw, s.linear_velocity_world,
                              s.angular_velocity_world)
        return TeacherOutput(w6, np.array([0.0, 0.0, -1.0]), 0, False)


def test_a_dragged_handle_teaches_the_valley_in_pybullet():
    pytest.importorskip("pybullet")
    from lmc_learning.lmc import LMCLearner
    from lmc_sim_bridge.teaching import run_demo

    demos = [run_demo(_Drag, "valley", i, seed=11, max_time=3.0) for i in range(2)]
    across = np.asarray(demos[0].meta["geometry"]["across_dir"], float)
    for d in demos:
        in_contact = np.linalg.norm(d.force_world, axis=1) > 1.0
        assert in_contact.mean() > 0.2
        assert np.ptp(d.position_world @ across) > 0.010  # the plate turned the downward drag sideways
    tr = LMCLearner().fit(demos).translation_
    assert len(tr.compliant_axes_) == 1
    assert abs(tr.compliant_axes_[0] @ across) > np.cos(np.deg2rad(10.0))
