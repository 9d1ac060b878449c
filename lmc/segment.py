"""``lmc segment BAG...``: segment demonstrations into phases (input-driven AR-HMM).

Registered by ``lmc.cli`` through :func:`add_parser`; heavy imports happen only when it runs.
"""
from __future__ import annotations

import sys
import warnings

from lmc_msgs_py.json_output import add_json_option, emit_json, human_stream


def add_parser(subparsers):
    """Register ``segment`` on the ``lmc`` subparsers."""
    p = subparsers.add_parser(
        "segment", help="segment demonstration bags into phases (input-driven AR-HMM, BIC)",
        description="Fit an autoregressive HMM with wrench-driven transitions to all bags at once (same phase "
                    "id = same phase in every bag) and print the segments, in s from each bag's first pose "
                    "message.")
    p.add_argument("bags", nargs="+", metavar="BAG", help="bag directories (or a folder of bags)")
    p.add_argument("--phases", default="auto",
                   help="K (1..10, exactly that many HMM phases) or auto (default: the information criterion on "
                        "the effective sample count decides every merge)")
    p.add_argument("--criterion", default="bic", choices=("bic", "aic"),
                   help="information criterion of --phases auto (default bic)")
    p.add_argument("--contact", action="store_true",
                   help="--phases auto: never merge a phase mostly in contact with one mostly in free space "
                        "(free descent, contact, ... as their own segments)")
    p.add_argument("--transitions", default="input", choices=("input", "state", "fixed"),
                   help="what drives phase changes: the wrench (default), the pose, or nothing")
    add_json_option(p, "the segments")
    p.add_argument("--plot", default=None, metavar="DIR", help="write one PNG per bag there")
    p.add_argument("--seed", type=int, default=0, help="seed of EM's restarts (default 0)")
    p.add_argument("--pose-topic", default=None, help="default: the topic ending in tcp_pose")
    p.add_argument("--wrench-topic", default=None, help="default: the topic ending in ft_wrench")
    p.set_defaults(func=run)
    return p


def format_table(result):
    """Readable table of a :func:`lmc_learning.multiphase.segment_bags` result."""
    c = result["criterion"]
    lines = [f"{result['n_phases']} phase(s); K by {c.get('name')}"
             + (f" (scores: {', '.join(f'K={k} {v:.0f}' for k, v in c.get('scores', {}).items())})"
                if c.get("scores") else "")
             + ("" if c.get("converged", True) else "  -- EM DID NOT CONVERGE")]
    if c.get("rule"):
        lines.append(f"rule: {c['rule']}")
    for m in c.get("merged", []):
        lines.append(f"  merged phases {m['phases']} of {m['k_before']}: statistic {m['statistic']:.1f} <= "
                     f"threshold {m['threshold']:.1f} (dof {m['dof']}, tau {m['tau']:.1f}, n_eff {m['n_eff']:.0f})")
    if c.get("stop"):
        m = c["stop"]
        lines.append(f"  kept phases {m['phases']} apart: statistic {m['statistic']:.1f} > threshold "
                     f"{m['threshold']:.1f} (dof {m['dof']}, tau {m['tau']:.1f}, n_eff {m['n_eff']:.0f})")
    lines.append(f"{'bag':<40} {'phase':>5} {'t_start (s)':>11} {'t_end (s)':>10}")
    for bag, segs in result["bags"].items():
        for i, s in enumerate(segs):
            lines.append(f"{bag if i == 0 else '':<40} {s['phase']:>5} {s['t_start']:>11.3f} {s['t_end']:>10.3f}")
    return "\n".join(lines)


def run(a):
    """The command: returns the exit code; raises ValueError subclasses for bad input."""
    # imported here so that `lmc --help` and the other commands do not load the learning stack
    from lmc_learning.hmm import HMMConvergenceWarning
    from lmc_learning.multiphase import segment_bags

    phases = a.phases if a.phases == "auto" else a.phases  # validated with the sample counts in segment_bags
    from lmc.progress import Ticker

    with warnings.catch_warnings(record=True) as rec, Ticker("segment", "step") as tick:
        warnings.simplefilter("always", HMMConvergenceWarning)
        result, details = segment_bags(a.bags, phases=phases, transitions=a.transitions, seed=a.seed,
                                       pose_topic=a.pose_topic, wrench_topic=a.wrench_topic, plot_dir=a.plot,
                                       return_details=True, criterion=a.criterion, contact=a.contact,
                                       progress=tick)
    for w in rec:
        if issubclass(w.category, HMMConvergenceWarning):
            print(f"lmc segment: warning: {w.message}", file=sys.stderr)
    out = human_stream(a.json)
    for p in details.get("plots", []):
        print(f"wrote {p}", file=out)
    if a.json:
        path = emit_json(result, a.json)
        if path is not None:
            print(format_table(result), file=out)
            print(f"wrote {path}", file=out)
    else:
        print(format_table(result))
    return 0
