"""``lmc``: one command line for the whole pipeline (record -> inspect -> learn -> execute -> benchmark).

Each subcommand's module is imported only when it runs, so ``lmc --help`` is fast and a missing optional
part cannot break the others. Known errors (bad bags, bad policies, bad arguments) are printed as one
clear line and exit with code 2; no traceback reaches the user.
"""
from __future__ import annotations

import argparse
import os
import sys


def _add_record(sub):
    p = sub.add_parser("record-demos", help="record demonstrations from the simulator into rosbag2 MCAP bags",
                       description="Start sim, teacher and recorder as separate processes over loopback DDS "
                                   "and record N demonstrations into DIR/<world>_<i>/.")
    p.add_argument("--world", default="valley", help="world to demonstrate (default: valley)")
    p.add_argument("--count", type=int, default=2, help="number of demonstrations (default: 2)")
    p.add_argument("--out", required=True, help="directory for the bags")
    p.add_argument("--seed", type=int, default=0, help="seed of the teacher (default: 0)")
    p.add_argument("--gui", action="store_true", help="open the PyBullet GUI")
    p.add_argument("--timeout", type=float, default=60.0, help="wall seconds allowed per demonstration")
    p.set_defaults(func=_cmd_record)


def _cmd_record(a):
    from lmc_sim_bridge.cli.record import record_demos

    record_demos(a.world, a.count, a.out, seed=a.seed, gui=a.gui, timeout=a.timeout)
    return 0


def _add_bag_info(sub):
    p = sub.add_parser("bag-info", help="topics, counts, rates, duration and contact fraction of a bag",
                       description="Summarise a rosbag2 bag; --repair rebuilds a bag whose writer was killed.")
    p.add_argument("bag", help="bag directory (or .mcap file)")
    p.add_argument("--repair", action="store_true", help="rebuild index and metadata.yaml after a crash")
    p.set_defaults(func=_cmd_bag_info)


def _cmd_bag_info(a):
    from lmc_msgs_py.bags import bag_info, format_bag_info, repair_bag

    if a.repair:
        report = repair_bag(a.bag)
        print(f"repaired {a.bag}: {report}")
    print(format_bag_info(bag_info(a.bag)))
    return 0


def _add_plot_demo(sub):
    p = sub.add_parser("plot-demo", help="plot a demonstration: tool path in 3-D with force arrows",
                       description="Write a PNG of the tool path in 3-D with the measured force as arrows.")
    p.add_argument("bag")
    p.add_argument("-o", "--output", required=True, help="PNG file to write")
    p.add_argument("--pose-topic", default=None)
    p.add_argument("--wrench-topic", default=None)
    p.set_defaults(func=_cmd_plot_demo)


def _cmd_plot_demo(a):
    from lmc_msgs_py.bags import read_demo
    from lmc_sim_bridge.cli.plots import plot_demo

    demo = read_demo(a.bag, pose_topic=a.pose_topic, wrench_topic=a.wrench_topic)
    plot_demo(demo, a.output)
    print(f"wrote {a.output}")
    return 0


SUBCOMMANDS = [_add_record, _add_bag_info, _add_plot_demo]


def build_parser():
    parser = argparse.ArgumentParser(prog="lmc", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for add in SUBCOMMANDS:
        add(sub)
    return parser


def known_errors():
    """Exception types whose message is the whole story for the user."""
    errors = [ValueError, FileNotFoundError, FileExistsError, TimeoutError, RuntimeError, KeyError]
    return tuple(errors)


def main(argv=None):
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.setdefault("MPLBACKEND", "Agg")
    parser = build_parser()
    a = parser.parse_args(argv)
    if not getattr(a, "func", None):
        parser.print_help()
        return 2
    try:
        return a.func(a)
    except KeyboardInterrupt:
        print(f"lmc {a.command}: interrupted; every node was stopped", file=sys.stderr)
        return 130
    except known_errors() as exc:
        msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        print(f"lmc {a.command}: error: {msg}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
