"""``lmc transfer POLICY --to slave -o OUT``: give a second arm the compliance of a policy (thesis §7.3).

The source policy's phases run on ``--from`` (default ``master``); ``--to`` gets one phase per source phase
with the same world-frame compliant axes, stiffness and damping, no desired direction and speed 0
(:func:`lmc_learning.transfer.transfer_to_slave`). The output is one policy file whose phases name their
robot (:mod:`lmc_msgs_py.robot_policy`).
"""
from __future__ import annotations


def add_parser(sub):
    """Add ``transfer`` to the ``lmc`` subcommands; returns its parser."""
    p = sub.add_parser("transfer", help="copy a policy's compliance to a second arm that stays still (two-arm "
                                        "policy file)",
                       description="Write a two-arm policy: the source policy's phases for --from, and for --to "
                                   "the same world-frame compliant axes and stiffness with no desired direction "
                                   "and speed 0.")
    p.add_argument("policy", metavar="POLICY.yaml")
    p.add_argument("--to", required=True, metavar="NAMESPACE", help="the arm that gets the compliance (e.g. slave)")
    p.add_argument("--from", dest="source", default="master", metavar="NAMESPACE",
                   help="the arm that runs the source's phases (default master)")
    p.add_argument("-o", "--output", required=True, metavar="OUT.yaml",
                   help="file to write (an existing one only with --force)")
    p.set_defaults(func=_cmd)
    return p


def _cmd(a):
    from lmc_learning.transfer import transfer_to_slave
    from lmc_msgs_py.policy import load_policy, save_policy

    out = transfer_to_slave(load_policy(a.policy), to=a.to, source=a.source)
    save_policy(out, a.output)
    n = {ns: sum(ph["robot"] == ns for ph in out["phases"]) for ns in (a.source, a.to)}
    print(f"wrote {a.output} ({n[a.source]} phase(s) for {a.source}, {n[a.to]} for {a.to})")
    return 0
