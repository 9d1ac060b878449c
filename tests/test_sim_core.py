"""The simulator's core without ROS: the peak-force filter, lockstep stamp gating, start poses, reset."""
import numpy as np
import pytest

from lmc_msgs_py import names
from lmc_sim_bridge.physics import World
from lmc_sim_bridge.sim_core import PeakForce, SimCore, parse_start_pose


def test_peak_force_ignores_one_sample_spikes():
    f = PeakForce()
    assert f.update([30.0, 0.0, 0.0]) == 0.0  # a single-sample impact
    assert f.update([0.0, 0.0, 0.0]) == 0.0
    f.update([0.0, 3.0, 4.0])
    assert f.update([0.0, 0.0, 6.0]) == pytest.approx(5.0)  # held for two samples: the smaller one counts
    f.reset()
    assert f.peak == 0.0


def test_parse_start_pose():
    assert parse_start_pose([0.0] * 7) is None
    pose = parse_start_pose([0.6, 0.0, 0.2, 0.0, 0.0, 0.0, 2.0])
    assert pose == [0.6, 0.0, 0.2, 0.0, 0.0, 0.0, 1.0]
    with pytest.raises(ValueError, match="quaternion"):
        parse_start_pose([0.6, 0.0, 0.2, 0.0, 0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="finite"):
        parse_start_pose([float("nan"), 0.0, 0.2, 0.0, 0.0, 0.0, 1.0])


def test_lockstep_steps_only_on_answers_to_the_newest_state():
    stamps = []
    core = SimCore(World("free"), lockstep=True, steps_per_command=2,
                   on_publish=lambda sec, nsec: stamps.append(sec * 1_000_000_000 + nsec))
    try:
        core.start()
        assert stamps == [core.last_pub_ns] and core.world.t == 0.0
        newest = core.last_pub_ns
        core.command(0, [0.0] * 6, newest)
        assert core.world.steps == 2 and len(stamps) == 2 and core.last_pub_ns == 2_000_000
        core.command(0, [0.0] * 6, newest)  # an answer to an older state: commanded, no step
        core.command(0, [0.0] * 6, None)
        core.teacher(0, [0.0] * 6, core.last_pub_ns)  # not the lockstep topic
        assert core.world.steps == 2 and len(stamps) == 2
        core.publish_if_idle(idle=0.0)  # a re-publish of the same state: one answer to it steps once
        core.command(0, [0.0] * 6, core.last_pub_ns)
        core.command(0, [0.0] * 6, stamps[-2])
        assert core.world.steps == 4
        st = core.status()["robots"]["/"]
        assert st["controller_active"] and not st["holding"] and len(st["tcp_position"]) == 3
    finally:
        core.close()


def test_lockstep_on_the_teacher_and_reset():
    core = SimCore(World("free"), lockstep=True, lockstep_topic=names.TEACHER_WRENCH)
    try:
        core.start()
        core.command(0, [0.0] * 6, core.last_pub_ns)  # a controller's answer does not step
        assert core.world.steps == 0
        core.teacher(0, [0.0, 0.0, 1.0, 0.0, 0.0, 0.0], core.last_pub_ns)
        assert core.world.steps == 2
        ch = core.channels[0]
        ch.peak.peak = 7.0
        start = np.array(core.world.spec.start.center) + [0.01, 0.0, 0.0]
        t = core.reset([*start, 1.0, 0.0, 0.0, 0.0])
        assert t == core.world.t and ch.peak_force == 0.0 and not ch.active
        assert np.allclose(ch.last_position, start, atol=1e-4)
    finally:
        core.close()
