"""``lmc bag-info BAG... [--repair] [--json [FILE]]``: describe (or repair, then describe) bags.

Also ``python -m lmc_msgs_py.bag_cli``. A bag that cannot be read is one line on stderr naming it and what
is wrong, and exit code 1; the other bags are still described. ``--json``: one JSON document, a list with
one entry per readable bag (its info, plus ``repair`` with ``--repair``), on stdout or into FILE
(``lmc_msgs_py.json_output``).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .bag_repair import format_repair, repair_bag
from .bags import BagError, bag_info, format_bag_info
from .json_output import add_json_option, emit_json, human_stream, split_json_argv


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="lmc bag-info", description="Describe rosbag2 bags: topics, counts, "
                                 "rates, duration, contact fraction. --repair rebuilds a bag whose recorder "
                                 "was killed or whose file was damaged, from its intact parts (the original "
                                 "files are kept in BAG/repair-backup/).")
    ap.add_argument("bags", nargs="+", help="bag directories")
    ap.add_argument("--repair", action="store_true", help="rebuild MCAP index and metadata.yaml first")
    add_json_option(ap, "the bags' info")
    ap.add_argument("--force", action="store_true", help="replace the --json file if it exists")
    args = ap.parse_args(split_json_argv(sys.argv[1:] if argv is None else argv))
    if args.json not in (None, "-") and Path(args.json).exists() and not args.force:
        print(f"lmc bag-info: error: --json: refusing to overwrite {args.json}; pass --force to replace it, "
              f"or choose a new name", file=sys.stderr)
        return 2
    status, docs, out = 0, [], human_stream(args.json)
    for bag in args.bags:
        try:
            repaired = repair_bag(bag) if args.repair else None
            if repaired is not None and not args.json:
                print(format_repair(repaired))
            info = bag_info(bag)
            if args.json:
                docs.append(dict(info, repair=repaired) if args.repair else info)
            else:
                print(format_bag_info(info))
        except (BagError, OSError) as exc:
            print(f"error: {exc}", file=sys.stderr)
            status = 1
    if args.json:
        path = emit_json(docs, args.json)
        if path is not None:
            print(f"wrote {path}", file=out)
    return status


if __name__ == "__main__":
    raise SystemExit(main())
