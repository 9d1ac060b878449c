"""lmc: one command line for the whole pipeline (record -> inspect -> learn -> execute -> benchmark).

Each subcommand's module is imported only when it runs, so ``lmc --help`` is fast and a missing optional
part cannot break the others. Known errors (bad bags, bad policies, bad arguments) are printed as one
clear line and exit with code 2; no traceback reaches the user.

No command replaces or deletes a file it was not asked to write: an output file that exists, or a plot folder
that holds a file of the names the command writes, is refused before any work starts unless ``--force`` asks
to replace it (and then only those files are replaced). SIGINT (Ctrl-C) and SIGTERM stop a command the same
way: every node it started is stopped, an open bag is closed, one line says so, exit code 130 / 143.
"""
from __future__ import annotations

import argparse
import math
import os
import signal
import sys
from pathlib import Path

from lmc_msgs_py.json_output import STDOUT, add_json_option, emit_json, human_stream, split_json_argv
from lmc_msgs_py.ros_main import ensure_loopback_env


class OutputFile:
    """An option naming one file the command writes: not a folder; an existing file only with ``--force``."""

    def __init__(self, dest, flag, example):
        self.dest, self.flag, self.example = dest, flag, example

    def check(self, value, force):
        path = Path(value)
        if path.is_dir():
            raise ValueError(f"{self.flag}: {path} is a folder; expected the name of a file to write "
                             f"(e.g. {path / self.example})")
        for parent in path.parents:
            if parent.exists():
                if not parent.is_dir():
                    raise ValueError(f"{self.flag}: {parent} is not a folder, so {path} cannot be written")
                break
        if path.exists() and not force:
            raise FileExistsError(f"{self.flag}: refusing to overwrite {path}; pass --force to replace it, "
                                  f"or choose a new name")


class PlotDir:
    """An option naming a folder the command writes PNGs named ``pattern`` into: refused when it is a file, or
    when it holds files of those names already (unless ``--force``: then only those are replaced)."""

    def __init__(self, dest, flag, pattern):
        self.dest, self.flag, self.pattern = dest, flag, pattern

    def check(self, value, force):
        path = Path(value)
        for p in (path, *path.parents):
            if p.exists():
                if not p.is_dir():
                    raise ValueError(f"{self.flag}: {p} is not a folder; expected a folder for the plots")
                break
        taken = sorted(q.name for q in path.glob(self.pattern)) if path.is_dir() else []
        if taken and not force:
            more = f" and {len(taken) - 1} more" if len(taken) > 1 else ""
            raise FileExistsError(f"{self.flag}: {path} holds {taken[0]}{more} already; pass --force to "
                                  f"replace the {self.pattern} files, or choose a new folder")


def _emit_json(a, result, write_file):
    """``--json``: ``result`` (its keys not starting with ``_``) as one JSON document on stdout, or written
    to the file by ``write_file(result, path)`` with a "wrote" line (``lmc_msgs_py.json_output``)."""
    if a.json == STDOUT:
        emit_json({k: v for k, v in result.items() if not str(k).startswith("_")}, STDOUT, indent=1)
    elif a.json:
        write_file(result, a.json)
        print(f"wrote {a.json}")


def _add_force(p, what):
    p.add_argument("--force", action="store_true",
                   help=f"replace {what} if they exist (no other file is touched)")


def check_outputs(a):
    """Refuse, before any work, outputs that would replace a file or are of the wrong kind (one line each)."""
    for out in getattr(a, "outputs", ()):
        value = getattr(a, out.dest, None)
        if value and value != STDOUT:
            out.check(value, getattr(a, "force", False))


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
    p.add_argument("--ft-frame", choices=("world", "sensor"), default=None,
                   help="frame of the recorded ft_wrench: world (world axes, torque about the TCP) or sensor "
                        "(the F/T sensor's frame, its pose recorded on ft_sensor_pose); default: the sim's")
    p.add_argument("--ft-sensor-offset", type=float, nargs=7, default=None, metavar="V",
                   help="the sensor frame in TCP coordinates, x y z qx qy qz qw (default: all zeros, at the "
                        "flange)")
    p.add_argument("--teacher", choices=("kinesthetic", "teleop"), default="kinesthetic",
                   help="kinesthetic (a hand on the handle, wrist F/T; default) or teleop (a relative pose "
                        "mapping without force feedback, the wrench from joint torques; in-process, bags "
                        "DIR/<world>_teleop_<i>/; docs/TELEOP_AND_TRANSFER.md)")
    p.set_defaults(func=_cmd_record)


def _cmd_record(a):
    from lmc.record import record_demos

    if a.teacher == "teleop":
        from lmc.record_teleop import record_teleop_demos

        given = [flag for flag, v in (("--gui", a.gui), ("--topics", a.topics), ("--compress", a.compress),
                                      ("--max-rate", a.max_rate), ("--ft-frame", a.ft_frame),
                                      ("--ft-sensor-offset", a.ft_sensor_offset)) if v]
        if given:  # the in-process teleop recording writes its own topics, uncompressed, at 500 Hz
            raise ValueError(f"--teacher teleop: {', '.join(given)} not supported (the teleop bags hold tcp_pose, "
                             "ft_wrench, teacher/intent and teacher/phase at 500 Hz)")
        record_teleop_demos(a.world, a.count, a.out, seed=a.seed)
        return 0
    topics = [t for t in a.topics.split(",") if t] if a.topics else None
    record_demos(a.world, a.count, a.out, seed=a.seed, gui=a.gui, timeout=a.timeout, topics=topics,
                 compress=a.compress, max_rate=a.max_rate, ft_frame=a.ft_frame,
                 ft_sensor_offset=a.ft_sensor_offset)
    return 0


def _add_bag_info(sub):
    p = sub.add_parser("bag-info", help="topics, counts, rates, duration and contact fraction of a bag",
                       add_help=False)  # its own parser (lmc_msgs_py.bag_cli.main) answers --help
    p.add_argument("args", nargs=argparse.REMAINDER, help="see `lmc bag-info --help`")


def _add_plot_demo(sub):
    p = sub.add_parser("plot-demo", help="plot a demonstration: tool path in 3-D with force arrows",
                       description="Write a PNG of the tool path in 3-D with the measured force as arrows.")
    p.add_argument("bag")
    p.add_argument("-o", "--output", required=True,
                   help="PNG file to write (an existing one only with --force)")
    p.add_argument("--pose-topic", default=None)
    p.add_argument("--wrench-topic", default=None)
    _add_force(p, "the PNG file")
    p.set_defaults(func=_cmd_plot_demo, outputs=[OutputFile("output", "-o", "demo.png")])


def _cmd_plot_demo(a):
    from lmc_msgs_py.bags import read_demo
    from lmc.plots import plot_demo

    demo = read_demo(a.bag, pose_topic=a.pose_topic, wrench_topic=a.wrench_topic)
    plot_demo(demo, a.output)
    print(f"wrote {a.output}")
    return 0


def parse_vec3(text, option):
    """``"x,y,z"`` as 3 finite floats, or ValueError naming ``option``."""
    try:
        v = [float(x) for x in str(text).split(",")]
    except ValueError:
        v = []
    if len(v) != 3 or not all(math.isfinite(x) for x in v):
        raise ValueError(f"{option}: expected 3 numbers x,y,z (m, tool frame), got {text!r}")
    return v


def parse_centre(text, option):
    """A centre of compliance from the command line: ``tooltip``, ``wrist`` or ``x,y,z``."""
    if text in ("tooltip", "wrist"):
        return text
    try:
        return parse_vec3(text, option)
    except ValueError:
        raise ValueError(f"{option}: expected tooltip, wrist or 3 numbers x,y,z (m, tool frame), got "
                         f"{text!r}") from None


def _add_learn(sub):
    p = sub.add_parser("learn", help="learn an LMC policy (directions, compliant axes, stiffness) from bags",
                       description="Learn desired directions, compliant axes and stiffness from pose + wrench "
                                   "bags and write an lmc-policy/1 YAML file; prints a short summary.")
    p.add_argument("bags", nargs="+", metavar="BAG", help="bag directories (or a folder of bags)")
    p.add_argument("-o", "--output", required=True, metavar="POLICY.yaml",
                   help="policy file to write (an existing one only with --force)")
    p.add_argument("--phases", default="1", help="1 (default), K, or auto (segmentation first)")
    p.add_argument("--pose-topic", default=None, help="default: the topic ending in tcp_pose")
    p.add_argument("--wrench-topic", default=None, help="default: the topic ending in ft_wrench")
    p.add_argument("--plot", default=None, metavar="DIR",
                   help="write PNGs of what was learned (lmc_*.png; existing ones only with --force)")
    p.add_argument("--stiffness", type=float, default=None, help="N/m on the non-compliant axes")
    p.add_argument("--rot-stiffness", type=float, default=None, help="N m/rad on the non-compliant axes")
    p.add_argument("--when-unsure", choices=("stiff", "compliant", "likely", "bic", "fail"), default="stiff",
                   help="what to write when no compliant-axis count reaches probability 0.9: the fewest (stiff, "
                        "default: safer, a wrong stiff axis pushes with a bounded force while a wrong compliant "
                        "one drifts), the most (compliant) plausible axes, the most probable count (likely), the "
                        "thesis' BIC count if plausible (bic), or "
                        "nothing (fail, exit 2); the policy "
                        "is marked undetermined and the executor refuses it unless allow_undetermined is set")
    p.add_argument("--centre-of-compliance", default="tooltip", metavar="tooltip|wrist|X,Y,Z",
                   help="the point the policy's gains and goals refer to: the TCP (tooltip, default), the wrist "
                        "(flange; where the bag's F/T frame sits, or --wrist-offset) or an offset from the TCP "
                        "(m, tool frame)")
    p.add_argument("--wrist-offset", default=None, metavar="X,Y,Z",
                   help="TCP -> wrist in the tool frame, m (default: the bag's F/T sensor frame)")
    add_json_option(p, "the confidence per phase ({\"phases\": [{\"translation\": {\"n_axes\", \"p_n_axes\", "
                       "\"direction_cone_deg\", ...}, \"rotation\": {...}}]})")
    _add_force(p, "the policy file, the --json file and the lmc_*.png plots")
    p.set_defaults(func=_cmd_learn, outputs=[OutputFile("output", "-o", "policy.yaml"),
                                             OutputFile("json", "--json", "confidence.json"),
                                             PlotDir("plot", "--plot", "lmc_*.png")])


def _learn(a, tick):
    from lmc_learning.phase_count import parse_phase_count
    from lmc_learning.pipeline import learn_from_bags

    return learn_from_bags(a.bags, a.output, phases=parse_phase_count(a.phases, "--phases"),
                           pose_topic=a.pose_topic, wrench_topic=a.wrench_topic, plot_dir=a.plot,
                           stiffness=a.stiffness, rot_stiffness=a.rot_stiffness, when_unsure=a.when_unsure,
                           centre_of_compliance=parse_centre(a.centre_of_compliance, "--centre-of-compliance"),
                           wrist_offset=None if a.wrist_offset is None else parse_vec3(a.wrist_offset,
                                                                                      "--wrist-offset"),
                           progress=tick)


def _cmd_learn(a):
    from lmc.progress import Ticker

    with Ticker("learn: reading bags", "bag") as tick:
        res = _learn(a, tick)
    out = human_stream(a.json)
    print(res.summary, file=out)
    print(f"wrote {res.policy_path}", file=out)
    for p in res.plots:
        print(f"wrote {p}", file=out)
    if a.json:
        from lmc_learning.pipeline import confidence_report

        path = emit_json(confidence_report(res.policy), a.json)
        if path is not None:
            print(f"wrote {path}", file=out)
    return 0


def _add_export(sub):
    p = sub.add_parser("export", help="one phase's stiffness as FZI cartesian_controllers or franka parameters",
                       description="Write one phase of a policy as diagonal gains in its compliance frame "
                                   "(the eigenframe of its translational stiffness): FZI "
                                   "cartesian_compliance_controller parameters (stiffness.*, "
                                   "compliance_ref_link, and the compliance frame to add to the robot "
                                   "description), or franka's set_stiffness_frame / set_cartesian_stiffness "
                                   "values. What the target cannot hold is listed as dropped.")
    p.add_argument("policy", metavar="POLICY.yaml")
    p.add_argument("--to", required=True, choices=["fzi", "franka"], help="target controller")
    p.add_argument("--phase", type=int, default=0, help="phase to export (default 0)")
    p.add_argument("-o", "--output", required=True, metavar="FILE.yaml",
                   help="file to write (an existing one only with --force)")
    p.add_argument("--controller", default="cartesian_compliance_controller",
                   help="fzi: the controller's name, the parameter file's top key")
    p.add_argument("--frame-name", default=None, help="fzi: compliance link name (default lmc_compliance_N)")
    p.add_argument("--ee-quat", type=float, nargs=4, default=[1.0, 0.0, 0.0, 0.0], metavar=("X", "Y", "Z", "W"),
                   help="franka: end-effector orientation (quat_xyzw, policy frame) at which EE_T_K holds "
                        "(default 1 0 0 0: tool pointing down)")
    _add_force(p, "the output file")
    p.set_defaults(func=_cmd_export, outputs=[OutputFile("output", "-o", "fzi.yaml")])


def _cmd_export(a):
    from lmc.export import export_policy

    if not (all(abs(v) < float("inf") for v in a.ee_quat) and sum(v * v for v in a.ee_quat) > 1e-12):
        raise ValueError(f"--ee-quat: expected a finite non-zero quaternion x y z w, got {a.ee_quat}")
    kw = ({"controller": a.controller, "frame_name": a.frame_name} if a.to == "fzi"
          else {"ee_quat_xyzw": a.ee_quat})
    doc = export_policy(a.policy, a.to, a.output, phase=a.phase, **kw)
    info = doc["lmc_export"].get("ros__parameters", doc["lmc_export"])
    for line in info["dropped"]:
        print(f"dropped: {line}")
    print(f"wrote {a.output}")
    return 0


def _add_bench(sub):
    from lmc_control.baselines import ALL_METHODS, METHODS  # names only: no physics, no DMP library

    p = sub.add_parser("bench", help="benchmarks: convergence (lmc vs replay, dmp, stiff), search (tshix vs "
                                     "ergodic, spiral, random)",
                       description="Benchmarks that measure what the method buys.")
    bsub = p.add_subparsers(dest="bench", metavar="BENCH")
    c = bsub.add_parser("convergence", help="one learned policy from many start poses, object moved per trial",
                        description="Learn from demonstrations, then run every method from a grid of start "
                                    "poses with the task object perturbed per trial (unknown to every method).")
    c.add_argument("--world", default="valley", help="valley | funnel | peg_hole | valley_slide")
    c.add_argument("--starts", type=int, default=36, help="number of start poses (default 36)")
    c.add_argument("--methods", default=",".join(METHODS),
                   help=f"comma-separated subset of {', '.join(ALL_METHODS)} (dmp-oracle knows the object's "
                        "perturbation: a ceiling, not a baseline)")
    c.add_argument("--object-offset", type=float, default=1.0,
                   help="scale of the object perturbation (1 = full, 0 = off)")
    c.add_argument("--grid", choices=("default", "wide"), default="default",
                   help="wide: rings of starts ever farther from the demonstrations and ever larger object "
                        "perturbations, to find the edge of the convergence region (--per-ring trials each)")
    c.add_argument("--per-ring", type=int, default=6, help="--grid wide: trials per ring (default 6)")
    c.add_argument("--seed", type=int, default=0)
    c.add_argument("--workers", type=int, default=None, help="parallel trials (default: the cores)")
    c.add_argument("--bags", nargs="*", default=None, help="learn from these bags instead of fresh demos")
    c.add_argument("--max-time", type=float, default=20.0, help="sim seconds per trial")
    c.add_argument("--interface", choices=("wrench", "velocity"), default="wrench",
                   help="what the robot takes: wrench (torque robot, default) or velocity (eq. 2.4 through a "
                        "twist; docs/VELOCITY.md)")
    c.add_argument("--lag", type=float, default=0.0, help="--interface velocity: first-order lag, s")
    c.add_argument("--delay", type=float, default=0.0, help="--interface velocity: command delay, s")
    c.add_argument("--noise", default="off", help="F/T sensor noise: off or '<white>N+<drift>%%', e.g. 1N+4%%")
    c.add_argument("--soft", action="store_true", help="soft contact (1e4 N/m, 100 N s/m) instead of rigid")
    c.add_argument("--robot", default="iiwa",
                   help="arm model(s) the trials run on, comma-separated: iiwa (default), panda, or iiwa,panda "
                        "(the policy learned once from iiwa demonstrations, every robot from the same starts; "
                        "docs/TELEOP_AND_TRANSFER.md)")
    c.add_argument("--when-unsure", choices=("bic", "likely", "stiff", "compliant"), default="bic",
                   help="what the benchmark's learner writes for an undetermined compliant-axis count (default: "
                        "the thesis' BIC count among the plausible ones, else the most probable); the JSON lists "
                        "the undetermined parts")
    c.add_argument("--depth-offset", type=float, default=0.0, metavar="M",
                   help="also raise or lower the task object by up to M metres (uniform, seeded): a goal that "
                        "moves along the motion (valley, funnel, peg_hole)")
    c.add_argument("--switching", choices=("policy", "thesis"), default="policy",
                   help="multi-phase policies: the phase filter the policy names (default: contact evidence, "
                        "left-to-right) or the thesis' (motion evidence, eq. 6.2, free order)")
    add_json_option(c, "the results")
    c.add_argument("--plot", default=None, metavar="FILE.png",
                   help="write a map of the trials (an existing file only with --force)")
    _add_force(c, "the --json and --plot files")
    c.set_defaults(func=_cmd_bench_convergence, outputs=[OutputFile("json", "--json", "convergence.json"),
                                                         OutputFile("plot", "--plot", "convergence.png")])
    from lmc.bench.search import add_parser as add_bench_search

    s = add_bench_search(bsub)
    _add_force(s, "the --json file and the search_*.png plots")
    s.set_defaults(outputs=[OutputFile("json", "--json", "search.json"),
                            PlotDir("plot", "--plot", "search_*.png")])
    for q in (c, s):
        q.add_argument("--dask", nargs="?", const="", default=None, metavar="SCHEDULER",
                       help="run the trials as Dask tasks: on the scheduler at SCHEDULER (e.g. "
                            "tcp://10.0.0.5:8786), or, without one, on a LocalCluster of --workers processes "
                            "bound to 127.0.0.1 (needs dask[distributed]; results equal the process pool's "
                            "trial by trial; docs/TEACHING.md)")
        q.add_argument("--watch", type=int, nargs="?", const=8090, default=None, metavar="PORT",
                       help="show the trials live on a read-only page (lmc watch) at http://127.0.0.1:PORT "
                            "(default 8090); the trials then run one after the other in this process")
        q.set_defaults(func=_with_watch(_with_dask(q.get_default("func"))))
    from lmc.bench.dual_arm import add_parser as add_bench_dual_arm

    da = add_bench_dual_arm(bsub)
    _add_force(da, "the --json and --plot files")
    da.set_defaults(outputs=[OutputFile("json", "--json", "dual_arm.json"),
                             OutputFile("plot", "--plot", "dual_arm.png")])
    from lmc.bench.low_gravity import add_parser as add_bench_low_gravity

    lg = add_bench_low_gravity(bsub)
    _add_force(lg, "the --json and --plot files")
    lg.set_defaults(outputs=[OutputFile("json", "--json", "low_gravity.json"),
                             OutputFile("plot", "--plot", "low_gravity.png")])
    p.set_defaults(func=lambda a: p.print_help() or 2)


def _with_watch(func):
    """``func(a)`` publishing its trials for ``lmc watch`` (started on a.watch's port) when ``--watch`` was
    given."""
    def run(a):
        if getattr(a, "watch", None) is None:
            return func(a)
        import tempfile

        from lmc.bench.trials import use_watch
        from lmc.demo import start_watch, stop_watch
        from lmc.watch import StatePublisher

        with tempfile.TemporaryDirectory(prefix="lmc-watch-") as tmp:
            policy = Path(tmp) / "policy.yaml"  # the trial's policy, written by the publisher
            watcher = start_watch(a.world, policy, a.watch, Path(tmp) / "logs")
            print(f"[bench] live view: open http://127.0.0.1:{int(a.watch)} in a browser (read-only)",
                  file=sys.stderr)
            publisher = StatePublisher(policy_path=policy)
            try:
                with use_watch(publisher):
                    return func(a)
            finally:
                publisher.close()
                stop_watch(watcher)
    return run


def _with_dask(func):
    """``func(a)`` inside :func:`lmc.bench.trials.use_dask` when ``--dask`` was given."""
    def run(a):
        if getattr(a, "dask", None) is None:
            return func(a)
        try:
            import distributed  # noqa: F401
        except ImportError:
            raise ValueError("--dask: dask.distributed is not installed (pip install 'dask[distributed]', or "
                             "the project's [cluster] extra)") from None
        from lmc.bench.trials import use_dask

        with use_dask(a.dask):
            return func(a)
    return run


def _cmd_bench_region(a):
    from lmc.bench import convergence as cv
    from lmc.bench import region

    res = region.bench_region(a.world, [m for m in a.methods.split(",") if m], per_ring=a.per_ring, seed=a.seed,
                              robot=a.robot,
                              workers=a.workers, max_time=a.max_time, bags=a.bags)
    out = human_stream(a.json)
    print(region.format_region(res), file=out)
    _emit_json(a, res, cv.write_json)
    if a.plot:
        region.plot_region(res, a.plot)
        print(f"wrote {a.plot}", file=out)
    return 0


def _cmd_bench_convergence(a):
    from lmc.bench import convergence as cv

    if a.grid == "wide":
        if "," in a.robot:
            raise ValueError(f"--robot {a.robot}: --grid wide runs on one arm model at a time")
        return _cmd_bench_region(a)
    if a.starts < 1:
        raise ValueError(f"--starts: expected at least 1, got {a.starts}")
    res = cv.bench_convergence(a.world, n_starts=a.starts, methods=[m for m in a.methods.split(",") if m],
                               object_offset_scale=a.object_offset, seed=a.seed, workers=a.workers,
                               bags=a.bags, max_time=a.max_time,
                               interface={"command_interface": a.interface, "lag": a.lag, "delay": a.delay,
                                          "noise": a.noise, "soft": a.soft}, switching=a.switching,
                               when_unsure=a.when_unsure, depth_offset=a.depth_offset,
                               robots=[r for r in a.robot.split(",") if r])
    out = human_stream(a.json)
    print(cv.format_table(res), file=out)
    _emit_json(a, res, cv.write_json)
    if a.plot:
        cv.plot_map(res, a.plot)
        print(f"wrote {a.plot}", file=out)
    return 0


def _add_demo(sub):
    p = sub.add_parser("demo", help="the whole pipeline: record, learn, execute from unseen starts, plots",
                       description="Start sim, teacher and recorder; record demonstrations; learn an LMC "
                                   "policy; execute it through lmc-executor from start poses not used in the "
                                   "demonstrations; print per start success, time and peak force; write "
                                   "plots. Everything goes into one new or empty folder: the demo never "
                                   "replaces or deletes a file.")
    p.add_argument("--world", default="valley", help="world (default: valley)")
    p.add_argument("--out", default=None,
                   help="a new or empty folder (a folder holding anything is refused); default: "
                        "./lmc-demo-out, or ./lmc-demo-out-2, -3, ... when that holds a previous run")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--demos", type=int, default=2, help="number of demonstrations (default 2)")
    p.add_argument("--starts", type=int, default=5, help="number of unseen start poses (default 5)")
    p.add_argument("--watch", type=int, nargs="?", const=8090, default=None, metavar="PORT",
                   help="show the run live on a read-only page (lmc watch) at http://127.0.0.1:PORT "
                        "(default 8090)")
    p.set_defaults(func=_cmd_demo)


def _cmd_demo(a):
    from lmc.demo import run_demo

    results = run_demo(a.world, a.out, seed=a.seed, n_demos=a.demos, n_starts=a.starts, watch=a.watch)
    return 0 if all(r["success"] for r in results) else 1


def _add_segment(sub):
    from lmc.segment import add_parser

    p = add_parser(sub)
    _add_force(p, "the --json file and the segments_*.png plots")
    p.set_defaults(outputs=[OutputFile("json", "--json", "segments.json"),
                            PlotDir("plot", "--plot", "segments_*.png")])


def _add_launch(sub):
    from lmc import launch

    p = sub.add_parser("launch", help="run a ROS 2 YAML launch file (launch/*.launch.yaml) without ros2 launch",
                       description=launch.__doc__.split("\n\n", 1)[1],
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("file", metavar="FILE.launch.yaml",
                   help="a launch file, or the name of one shipped in share/lmc/launch")
    p.add_argument("launch_args", nargs="*", metavar="name:=value", help="launch arguments")
    p.add_argument("--log-dir", default=None,
                   help="folder for the nodes' logs (default: $ROS_LOG_DIR or ~/.ros/log, "
                        "lmc_launch_<date>-<time>-<pid>)")
    p.add_argument("--show-args", action="store_true", help="list the file's arguments and exit")
    p.set_defaults(func=_cmd_launch)


def _cmd_launch(a):
    from lmc import launch

    path = launch.find_launch_file(a.file)
    overrides = launch.parse_overrides(a.launch_args)
    if a.show_args:
        _, args = launch.parse_launch(path.read_text(), str(path), overrides)
        for name, (value, text) in args.items():
            print(f"{name} (default {value!r}): {text}")
        return 0
    return launch.run_launch(path, overrides, log_dir=a.log_dir)


def _add_teach(sub):
    p = sub.add_parser("teach", help="teach by demonstration from a web page: drag the robot's handle",
                       description="Start the simulator (real time), a hand on the robot's handle and the "
                                   "recorder; serve a page (viser) showing the world in 3-D with a handle to "
                                   "drag, the live contact and hand forces, buttons to start / stop a "
                                   "recording and reset the world. Bound to 127.0.0.1 unless --host is "
                                   "given; the address is printed. Bags go to OUT/demo_<date>_<time>/. "
                                   "docs/TEACHING.md")
    p.add_argument("--world", default="valley", help="world (default: valley)")
    p.add_argument("--out", default="lmc-teach-out", help="folder for the bags (default: ./lmc-teach-out)")
    p.add_argument("--host", default="127.0.0.1", help="address to serve on (default 127.0.0.1: this machine "
                                                       "only)")
    p.add_argument("--port", type=int, default=8080, help="port (default 8080)")
    p.add_argument("--duration", type=float, default=None, help="stop after this many seconds (default: "
                                                                "until Ctrl-C)")
    p.add_argument("--mode", choices=("kinesthetic", "teleoperation"), default="kinesthetic",
                   help="the gizmo is the robot's handle (kinesthetic, default) or a master device whose motion "
                        "moves the handle (teleoperation: relative mapping, no force feedback); also on the "
                        "page")
    p.set_defaults(func=_cmd_teach)


def _cmd_teach(a):
    from lmc.teach import run_teach

    run_teach(a.world, a.out, host=a.host, port=a.port, duration=a.duration, mode=a.mode)
    return 0


def _add_watch(sub):
    p = sub.add_parser("watch", help="a read-only live view of a run in the browser (any run over DDS)",
                       description="Serve a read-only page (viser) with the world in 3-D, the tool and its recent "
                                   "path, the contact force, the executor's state and phase, and the policy's "
                                   "desired direction and compliant axes of that phase. It follows whatever "
                                   "publishes tcp_pose / ft_wrench / executor/status on this ROS domain: lmc "
                                   "demo, lmc execute, an executor on a robot, a bench run with --watch. "
                                   "Bound to 127.0.0.1 unless --host is given. docs/TEACHING.md")
    p.add_argument("--world", default="valley", help="world drawn (default: valley)")
    p.add_argument("--policy", default=None, help="policy file whose phases are drawn (read again when it "
                                                   "changes)")
    p.add_argument("--host", default="127.0.0.1", help="address to serve on (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=8090, help="port (default 8090)")
    p.add_argument("--duration", type=float, default=None, help="stop after this many seconds")
    p.set_defaults(func=_cmd_watch)


def _cmd_watch(a):
    from lmc.watch import run_watch

    return run_watch(a.world, a.policy, host=a.host, port=a.port, duration=a.duration)


def _add_transfer(sub):
    from lmc.transfer_cli import add_parser

    p = add_parser(sub)
    _add_force(p, "the output file")
    p.set_defaults(outputs=[OutputFile("output", "-o", "two_arm.yaml")])


SUBCOMMANDS = [_add_demo, _add_record, _add_teach, _add_watch, _add_launch, _add_bag_info, _add_plot_demo, _add_learn, _add_export,
               _add_transfer, _add_segment, _add_bench]


def build_parser():
    from lmc_msgs_py import __version__

    parser = argparse.ArgumentParser(prog="lmc", description=__doc__.splitlines()[0],
                                     epilog="--json [FILE], where a command has it: one JSON document on stdout "
                                            "(the rest of its output on stderr), or into FILE.")
    parser.add_argument("--version", action="version", version=f"lmc {__version__}")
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


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM, raised in the main thread: it unwinds every ``with`` and ``finally`` of the command
    (nodes stopped in order, bags closed), as Ctrl-C does. ``signum``: the signal."""

    def __init__(self, signum):
        super().__init__(signal.Signals(signum).name)
        self.signum = int(signum)


_POOL_STOPPED = []  # set when an interrupt ended a process pool's workers


def _stop_pool_workers():
    """Terminate the worker processes of a benchmark's process pool: their trials are lost anyway, and a pool
    left alone makes the interrupted command wait for every queued trial.

    The pool's manager thread then finds its workers gone and fails on the futures the interrupted map had
    cancelled (InvalidStateError): its traceback is not shown, the interrupt is the whole story. And its queue
    feeder thread blocks for ever writing to workers that are gone, so :func:`main` leaves with ``os._exit``.
    """
    mp = sys.modules.get("multiprocessing")
    children = mp.active_children() if mp is not None else []
    for child in children:
        child.terminate()
    if children:
        import threading

        shown = threading.excepthook

        def hook(args):
            if "ExecutorManagerThread" not in type(args.thread).__name__:
                shown(args)
        threading.excepthook = hook
        _POOL_STOPPED.append(len(children))


def install_signal_handlers():
    """SIGINT and SIGTERM raise :class:`Interrupted` once; a second signal while the command unwinds is
    ignored (stopping the nodes is bounded, and must not be cut short). A process forked from this one (a
    benchmark's pool worker inherits the handler) takes the signal's default action instead: it ends at once.
    Returns a function restoring the previous handlers (a no-op outside the main thread, where Python cannot
    set handlers)."""
    hit, owner = [], os.getpid()

    def handler(signum, frame):
        if os.getpid() != owner:
            signal.signal(signum, signal.SIG_DFL)
            os.kill(os.getpid(), signum)
            return
        procs = sys.modules.get("lmc.procs")  # not imported: no node was started, nothing to defer for
        if hit or (procs is not None and procs.defer_interrupt(signum)):
            return
        hit.append(signum)
        _stop_pool_workers()
        raise Interrupted(signum)
    try:
        previous = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    except ValueError:  # not the main thread
        return lambda: None
    return lambda: [signal.signal(s, h) for s, h in previous.items()]


def _error_text(exc):
    """The one line of a known error: a KeyError's key as given, an OSError's file and reason."""
    if isinstance(exc, KeyError) and exc.args:
        return exc.args[0]
    if isinstance(exc, OSError) and exc.filename is not None and exc.strerror:
        return f"{exc.filename}: {exc.strerror}"
    return exc


def main(argv=None):
    ensure_loopback_env()
    os.environ.setdefault("MPLBACKEND", "Agg")
    argv = sys.argv[1:] if argv is None else list(argv)
    command = next((x for x in argv if not x.startswith("-")), "")
    restore = install_signal_handlers()
    interrupted = False
    try:
        return _dispatch(argv)
    except KeyboardInterrupt as exc:
        interrupted = True
        signum = getattr(exc, "signum", signal.SIGINT)
        name = signal.Signals(signum).name
        print(f"lmc {command}: interrupted by {name}; every node it started was stopped", file=sys.stderr,
              flush=True)
        if _POOL_STOPPED:  # see _stop_pool_workers: everything of the command's own is done by now
            sys.stdout.flush()
            os._exit(128 + signum)
        return 128 + signum
    finally:
        if interrupted:
            # objects the interrupt left behind (a physics client) are freed now, while the modules they
            # need are still there, not at interpreter exit (which prints a traceback from their __del__)
            import gc

            gc.collect()
        restore()


def _dispatch(argv):
    if argv and argv[0] == "bag-info":  # has its own parser (lmc_msgs_py.bag_cli.main), --help included
        from lmc_msgs_py.bag_cli import main as bag_info_main

        return bag_info_main(argv[1:])
    parser = build_parser()
    if argv and argv[0] in ("segment", "learn"):  # positional bags: a bare --json must not take one as its FILE
        argv = split_json_argv(argv)
    a = parser.parse_args(argv)
    if not getattr(a, "func", None):
        parser.print_help()
        return 2
    from lmc import progress

    json_to_stdout = getattr(a, "json", None) == STDOUT  # the JSON is the output: no progress bars beside it
    if json_to_stdout:
        progress.quiet()
    try:
        check_outputs(a)
        return a.func(a)
    except known_errors() + (OSError,) as exc:
        print(f"lmc {a.command}: error: {_error_text(exc)}", file=sys.stderr)
        return 2
    finally:
        if json_to_stdout:  # main() called in process (tests, scripts): the next command decides afresh
            progress.quiet(False)


if __name__ == "__main__":
    raise SystemExit(main())
