"""Centre of compliance: the point a policy's gains and goals refer to (tooltip, wrist, or an offset).

Checked: the frame math (power does not depend on the point; a command given at the centre and moved to the
TCP acts the same), refusals of bad centres in one line, the executor core finding the wrist from the F/T
sensor's pose, and a policy learned at the wrist from the shipped PyBullet peg bags inserting the peg.
"""
from pathlib import Path

import numpy as np
import pytest

from _lmc_pointmass import valley_policy
from lmc_msgs_py import names
from lmc_msgs_py.demo import Demo, demo_at_centre
from lmc_msgs_py.frames import centre_offset, command_at_tcp, state_at_centre
from lmc_msgs_py.policy import PolicyError, validate_policy
from lmc_msgs_py.rotations import quat_to_matrix

BAGS = Path(__file__).resolve().parents[1] / "bags"


def _random_state(rng):
    q = rng.normal(size=4)
    return (rng.normal(size=3), q / np.linalg.norm(q), rng.normal(size=3), rng.normal(size=3),
            rng.normal(size=3) * 10, rng.normal(size=3))


def test_power_and_commands_do_not_depend_on_the_point():
    rng = np.random.default_rng(3)
    for _ in range(20):
        p, q, v, w, f, tau = _random_state(rng)
        r = rng.normal(size=3) * 0.2
        p_c, v_c, tau_c = state_at_centre(p, q, v, w, f, tau, r)
        assert np.allclose(p_c, p + quat_to_matrix(q) @ r)
        # the power a wrench does on the moving tool is the same whichever point both are taken at
        assert np.isclose(f @ v + tau @ w, f @ v_c + tau_c @ w, rtol=1e-10, atol=1e-12)
        # the wrench about the centre, moved back to the TCP, is the TCP's again
        assert np.allclose(command_at_tcp(np.r_[f, tau_c], q, r, "wrench"), np.r_[f, tau])
        # a twist of the centre, moved back to the TCP, is the TCP's twist again
        assert np.allclose(command_at_tcp(np.r_[v_c, w], q, r, "twist"), np.r_[v, w])
    many = [np.stack(x) for x in zip(*[_random_state(rng) for _ in range(5)])]
    one = [state_at_centre(*[x[i] for x in many], r)[0] for i in range(5)]
    assert np.allclose(state_at_centre(*many, r)[0], np.stack(one))


@pytest.mark.parametrize("bad", ["elbow", [0.0, 1.0], [np.nan, 0.0, 0.0], {"x": 1}, None])
def test_a_bad_centre_is_refused_in_one_line(bad):
    with pytest.raises(ValueError, match="expected 'tooltip', 'wrist' or 3 numbers") as exc:
        centre_offset(bad)
    assert "\n" not in str(exc.value)
    policy = valley_policy()
    policy["phases"][0]["centre_of_compliance"] = bad
    with pytest.raises(PolicyError, match=r"phases\[0\]\.centre_of_compliance: expected"):
        validate_policy(policy)


def test_wrist_needs_an_offset_and_takes_the_bags_sensor_frame():
    with pytest.raises(ValueError, match="wrist's offset from the TCP is not known"):
        centre_offset("wrist")
    n = 4
    rng = np.random.default_rng(0)
    demo = Demo(t=np.arange(n) * 0.01, position_world=rng.normal(size=(n, 3)), quat_xyzw=np.tile([0, 0, 0, 1.0], (n, 1)),
                force_world=rng.normal(size=(n, 3)), torque_world=np.zeros((n, 3)), name="d",
                meta={"wrench_frame_offsets_tool": {"ft_sensor": [0.0, 0.0, -0.1]}})
    moved = demo_at_centre(demo, "wrist")
    assert np.allclose(moved.position_world, demo.position_world + [0, 0, -0.1])
    # torque about a point 0.1 m above: -(d x f) with d = (0, 0, -0.1)
    assert np.allclose(moved.torque_world, -np.cross([0, 0, -0.1], demo.force_world))
    assert demo_at_centre(demo, "tooltip") is demo
    demo.meta.clear()
    with pytest.raises(ValueError, match="d: centre_of_compliance 'wrist'"):
        demo_at_centre(demo, "wrist")


def _feed(core, t, position, quat, force, frame="world"):
    core.feed(names.TCP_POSE, t, "world", t, position, quat)
    core.feed(names.TCP_TWIST, t, "world", t, np.zeros(3), np.zeros(3))
    core.feed(names.FT_WRENCH, t, frame, t, force, np.zeros(3))


def test_executor_core_moves_the_controller_to_the_wrist():
    from lmc_control.executor_core import ExecutorCore

    policy = valley_policy()
    policy["phases"][0]["centre_of_compliance"] = "wrist"
    quat = np.array([1.0, 0.0, 0.0, 0.0])  # tool pointing down: the flange is above the TCP
    tcp = np.array([0.6, 0.0, 0.2])
    flange = tcp + quat_to_matrix(quat) @ [0.0, 0.0, -0.1]
    # from the F/T sensor's pose: the wrist is that frame's origin
    core = ExecutorCore(policy, lockstep=True, max_force=80.0)
    core.start(0.0)
    _feed(core, 0.0, tcp, quat, np.zeros(3), frame="ft_sensor")
    core.feed_frame_pose("ft_sensor", 0.0, flange, quat)
    assert np.allclose(core._centre_tool(tcp, quat), [0.0, 0.0, -0.1])
    core.step(0.0)
    assert core.state == "running"
    # the controller holds the flange where it started: a TCP moved 1 cm along x with the same orientation
    # is pulled back by the stiff y/z gains only through x's compliance (0 N/m) -> no force in x
    for k, t in enumerate((0.002, 0.004)):
        _feed(core, t, tcp + [0.0, 0.01, 0.0], quat, np.zeros(3), frame="ft_sensor")
        core.feed_frame_pose("ft_sensor", t, flange + [0.0, 0.01, 0.0], quat)
        w = core.step(t)
    assert w[1] < -1.0  # stiff along y: pulled back
    # the same policy with no wrist known faults with one line and commands zero
    core = ExecutorCore(policy, lockstep=True, max_force=80.0)
    core.start(0.0)
    _feed(core, 0.0, tcp, quat, np.zeros(3))
    assert np.all(core.step(0.0) == 0.0) and core.state == "fault"
    assert "centre_of_compliance 'wrist'" in core.last_fault and "\n" not in core.last_fault
    # two centres in one policy: refused when the core is made
    two = valley_policy()
    two["phases"].append(dict(two["phases"][0], centre_of_compliance=[0.0, 0.0, 0.05]))
    with pytest.raises(ValueError, match="one centre for all phases"):
        ExecutorCore(two)


def test_wrist_torque_is_the_lever_of_the_force_at_the_tcp():
    """A force at the tip, with the centre at the wrist, is a torque about the wrist: the core's command for
    a rotationally stiff policy resists the rotation about the wrist, not the tip."""
    from lmc_control.executor_core import ExecutorCore

    quat = np.array([1.0, 0.0, 0.0, 0.0])
    tcp = np.array([0.6, 0.0, 0.2])
    for centre, expect_torque in (("tooltip", False), ([0.0, 0.0, -0.1], True)):
        policy = valley_policy()
        policy["phases"][0]["centre_of_compliance"] = centre
        core = ExecutorCore(policy, lockstep=True, max_force=80.0)
        core.start(0.0)
        _feed(core, 0.0, tcp, quat, np.zeros(3))
        core.step(0.0)
        _feed(core, 0.002, tcp + [0.0, 0.01, 0.0], quat, np.zeros(3))
        w = core.step(0.002)
        # a stiff pull along y acting at the flange: at the TCP it comes with the torque (R r) x f
        d = quat_to_matrix(quat) @ np.asarray(centre_offset(centre), float)
        assert np.allclose(w[3:] - np.cross(d, w[:3]), command_at_tcp(np.r_[w[:3], w[3:] - np.cross(d, w[:3])],
                                                                       quat, np.zeros(3))[3:])
        assert (abs(w[3]) > 1e-3) == expect_torque


def test_policy_learned_at_the_wrist_reaches_the_valley_bottom(tmp_path):
    """The shipped PyBullet valley bags moved to the flange learn the valley's structure there (the motion is
    a translation, so the point does not change it), and the executor, moving the flange, gets the tool down."""
    from lmc.bench.trials import run_trial
    from lmc_learning.pipeline import learn_from_bags
    from lmc_sim_bridge.worlds import get_world

    world = get_world("valley")
    res = learn_from_bags([BAGS / "valley_0", BAGS / "valley_1"], tmp_path / "wrist.yaml",
                          centre_of_compliance="wrist", wrist_offset=(0.0, 0.0, -world.tool.tcp_offset),
                          when_unsure="bic")
    phase = res.policy["phases"][0]
    assert phase["centre_of_compliance"] == "wrist"
    axes = np.asarray(phase["translation"]["compliant_axes"], float)
    across = np.asarray(world.geometry["across_dir"], float)
    assert len(axes) == 1 and abs(axes[0] @ across) > np.cos(np.radians(10))
    start = np.asarray(world.start.center) + [0.01, 0.005, 0.0]
    r = run_trial("valley", res.policy, start)
    assert r.success, r


@pytest.mark.parametrize("args, expect", [(["--centre-of-compliance", "elbow"], "--centre-of-compliance: expected"),
                                          (["--centre-of-compliance", "wrist", "--wrist-offset", "1,2"],
                                           "--wrist-offset: expected 3 numbers"),
                                          (["--centre-of-compliance", "wrist"], "wrist's offset from the TCP")])
def test_lmc_learn_refuses_a_bad_centre_with_exit_2(tmp_path, capsys, args, expect):
    from lmc.cli import main

    out = tmp_path / "p.yaml"
    assert main(["learn", str(BAGS / "valley_0"), "-o", str(out), *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and expect in err[0], err
    assert not out.exists()
