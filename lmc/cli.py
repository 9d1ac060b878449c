"""lmc: one command line for the whole pipeline (record -> inspect -> learn -> execute -> benchmark).

Each subcommand's module is imported only when it runs, so ``lmc --help`` is fast and a missing optional
part cannot break the others. Known errors (bad bags, bad policies, bad arguments) are printed as one
clear line and exit with code 2; no traceback reaches the user.
"""
from __future__ import annotations

import argparse
import os
import sys

from lmc_msgs_py.ros_main import ensure_loopback_env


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
    p.add_argument("--topics", default=None,
                   help="comma-separated topics to record (default: pose, twist, wrench, joint states, "
                        "teacher wrench and ground truth)")
    p.add_argument("--compress", action="store_true",
                   help="zstd-compress the bags' MCAP chunks (1 s chunks; about 2.5x smaller, still read by "
                        "rosbags, mcap and lmc; a killed recorder loses up to the last second)")
    p.add_argument("--max-rate", type=float, default=0.0, metavar="HZ",
                   help="per topic, record at most one message per 1/HZ s of stamps (default 0: every "
                        "message; the sim still runs at 500 Hz)")
    p.set_defaults(func=_cmd_record)


def _cmd_record(a):
    from lmc.record import record_demos

    topics = [t for t in a.topics.split(",") if t] if a.topics else None
    record_demos(a.world, a.count, a.out, seed=a.seed, gui=a.gui, timeout=a.timeout, topics=topics,
                 compress=a.compress, max_rate=a.max_rate)
    return 0


def _add_bag_info(sub):
    p = sub.add_parser("bag-info", help="topics, counts, rates, duration and contact fraction of a bag",
                       add_help=False)  # its own parser (lmc_msgs_py.bag_cli.main) answers --help
    p.add_argument("args", nargs=argparse.REMAINDER, help="see `lmc bag-info --help`")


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
    from lmc.plots import plot_demo

    demo = read_demo(a.bag, pose_topic=a.pose_topic, wrench_topic=a.wrench_topic)
    plot_demo(demo, a.output)
    print(f"wrote {a.output}")
    return 0


def _add_learn(sub):
    p = sub.add_parser("learn", help="learn an LMC policy (directions, compliant axes, stiffness) from bags",
                       description="Learn desired directions, compliant axes and stiffness from pose + wrench "
                                   "bags and write an lmc-policy/1 YAML file; prints a short summary.")
    p.add_argument("bags", nargs="+", metavar="BAG", help="bag directories (or a folder of bags)")
    p.add_argument("-o", "--output", required=True, metavar="POLICY.yaml")
    p.add_argument("--phases", default="1", help="1 (default), K, or auto (segmentation first)")
    p.add_argument("--pose-topic", default=None, help="default: the topic ending in tcp_pose")
    p.add_argument("--wrench-topic", default=None, help="default: the topic ending in ft_wrench")
    p.add_argument("--plot", default=None, metavar="DIR", help="write PNGs of what was learned")
    p.add_argument("--stiffness", type=float, default=None, help="N/m on the non-compliant axes")
    p.add_argument("--rot-stiffness", type=float, default=None, help="N m/rad on the non-compliant axes")
    p.set_defaults(func=_cmd_learn)


def _cmd_learn(a):
    from lmc_learning.phase_count import parse_phase_count
    from lmc_learning.pipeline import learn_from_bags

    res = learn_from_bags(a.bags, a.output, phases=parse_phase_count(a.phases, "--phases"),
                          pose_topic=a.pose_topic, wrench_topic=a.wrench_topic, plot_dir=a.plot,
                          stiffness=a.stiffness, rot_stiffness=a.rot_stiffness)
    print(res.summary)
    print(f"wrote {res.policy_path}")
    for p in res.plots:
        print(f"wrote {p}")
    return 0


def _add_bench(sub):
    p = sub.add_parser("bench", help="benchmarks: convergence (lmc vs replay, dmp, stiff), search (tshix vs "
                                     "ergodic, spiral, random)",
                       description="Benchmarks that measure what the method buys.")
    bsub = p.add_subparsers(dest="bench", metavar="BENCH")
    c = bsub.add_parser("convergence", help="one learned policy from many start poses, object moved per trial",
                        description="Learn from demonstrations, then run every method from a grid of start "
                                    "poses with the task object perturbed per trial (unknown to every method).")
    c.add_argument("--world", default="valley", help="valley | funnel | peg_hole | valley_slide")
    c.add_argument("--starts", type=int, default=36, help="number of start poses (default 36)")
    c.add_argument("--methods", default="lmc,replay,dmp,stiff", help="comma-separated subset")
    c.add_argument("--object-offset", type=float, default=1.0,
                   help="scale of the object perturbation (1 = full, 0 = off)")
    c.add_argument("--seed", type=int, default=0)
    c.add_argument("--workers", type=int, default=None, help="parallel trials (default: the cores)")
    c.add_argument("--bags", nargs="*", default=None, help="learn from these bags instead of fresh demos")
    c.add_argument("--max-time", type=float, default=20.0, help="sim seconds per trial")
    c.add_argument("--json", default=None, metavar="OUT")
    c.add_argument("--plot", default=None, metavar="FILE.png")
    c.set_defaults(func=_cmd_bench_convergence)
    from lmc.bench.search import add_parser as add_bench_search

    add_bench_search(bsub)
    p.set_defaults(func=lambda a: p.print_help() or 2)


def _cmd_bench_convergence(a):
    from lmc.bench import convergence as cv

    if a.starts < 1:
        raise ValueError(f"--starts: expected at least 1, got {a.starts}")
    res = cv.bench_convergence(a.world, n_starts=a.starts, methods=[m for m in a.methods.split(",") if m],
                               object_offset_scale=a.object_offset, seed=a.seed, workers=a.workers,
                               bags=a.bags, max_time=a.max_time)
    print(cv.format_table(res))
    if a.json:
        cv.write_json(res, a.json)
        print(f"wrote {a.json}")
    if a.plot:
        cv.plot_map(res, a.plot)
        print(f"wrote {a.plot}")
    return 0


def _add_demo(sub):
    p = sub.add_parser("demo", help="the whole pipeline: record, learn, execute from unseen starts, plots",
                       description="Start sim, teacher and recorder; record demonstrations; learn an LMC "
                                   "policy; execute it through lmc-executor from start poses not used in the "
                                   "demonstrations; print per start success, time and peak force; write plots.")
    p.add_argument("--world", default="valley", help="world (default: valley)")
    p.add_argument("--out", default="lmc-demo-out", help="output folder (default: ./lmc-demo-out)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--demos", type=int, default=2, help="number of demonstrations (default 2)")
    p.add_argument("--starts", type=int, default=5, help="number of unseen start poses (default 5)")
    p.set_defaults(func=_cmd_demo)


def _cmd_demo(a):
    from lmc.demo import run_demo

    results = run_demo(a.world, a.out, seed=a.seed, n_demos=a.demos, n_starts=a.starts)
    return 0 if all(r["success"] for r in results) else 1


def _add_segment(sub):
    from lmc.segment import add_parser

    add_parser(sub)


SUBCOMMANDS = [_add_demo, _add_record, _add_bag_info, _add_plot_demo, _add_learn, _add_segment, _add_bench]


def build_parser():
    parser = argparse.ArgumentParser(prog="lmc", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for add in SUBCOMMANDS:
        add(sub)
    return parser


ORCHESTRATION_ERRORS = (TimeoutError, RuntimeError, KeyError)
"""What running the nodes adds to :data:`lmc_learning.errors.USER_ERRORS`: a node that did not answer in time,
a node that died or refused, a name that is not there (a world, a topic)."""


def known_errors():
    """Exception types whose message is the whole story for the user (evaluated only when one was raised)."""
    from lmc_learning.errors import user_error_types

    return user_error_types() + ORCHESTRATION_ERRORS


def main(argv=None):
    ensure_loopback_env()
    os.environ.setdefault("MPLBACKEND", "Agg")
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv and argv[0] == "bag-info":  # has its own parser (lmc_msgs_py.bag_cli.main), --help included
        from lmc_msgs_py.bag_cli import main as bag_info_main

        return bag_info_main(argv[1:])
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
