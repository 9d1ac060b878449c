"""``lmc record-demos --teacher teleop``: teleoperated demonstrations (:mod:`lmc_sim_bridge.teleop`) written as
bags like any demonstration.

The wrench of a teleoperated demonstration is the robot's estimate from its joint torques, which only the
simulator's joint state gives; the demonstrations therefore run in-process (World + operator) and are written
with :func:`lmc_msgs_py.bags.write_demo_bag` (``tcp_pose``, ``ft_wrench`` = the estimate, ``teacher/intent``,
``teacher/phase``, world frame, 500 Hz), which ``lmc learn`` and the benchmarks read as they read a recorded bag.
"""
from __future__ import annotations

import sys

from lmc_msgs_py.bags import bag_info, summary_line, write_demo_bag
from lmc_sim_bridge.teleop import TELEOP_WORLDS, run_teleop_demo
from lmc_sim_bridge.worlds import get_world


def record_teleop_demos(world, count, out, seed=0, first=0, progress=True, robot_spec=None):
    """Write ``count`` teleoperated demonstrations of ``world`` to ``out/<world>_teleop_<i>/``; returns the paths.

    ValueError (one line) for a world the operator cannot drive, a count below 1 or an ``out`` that is a file;
    FileExistsError before anything runs when a target bag exists."""
    spec = get_world(world)
    if spec.geometry["kind"] not in TELEOP_WORLDS:
        raise ValueError(f"--teacher teleop: world {world!r} is not supported; teleop worlds: "
                         f"{', '.join(TELEOP_WORLDS)}")
    if count < 1:
        raise ValueError(f"--count: expected at least 1, got {count}")
    from lmc.record import new_bag_dirs

    targets = new_bag_dirs(out, [f"{world}_teleop_{i}" for i in range(first, first + count)])
    say = (lambda msg: print(msg, file=sys.stderr, flush=True)) if progress else (lambda msg: None)
    paths = []
    for k, (i, target) in enumerate(zip(range(first, first + count), targets)):
        demo = run_teleop_demo(world, i, seed, robot_spec=robot_spec)
        if not demo.meta["done"]:
            say(f"[record-demos] teleop demonstration {i} did not reach the goal in {demo.meta['duration']:.1f} s; "
                "written anyway")
        write_demo_bag(demo, target)
        paths.append(target)
        say(f"[record-demos] teleop demonstration {k + 1}/{count} ({demo.meta['duration']:.1f} sim s)")
        print(summary_line(bag_info(target)), flush=True)
    return paths
