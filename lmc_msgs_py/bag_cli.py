"""``lmc bag-info BAG... [--repair] [--json]``: describe (or repair, then describe) bags.

Also ``python -m lmc_msgs_py.bag_cli``. A bag that cannot be read is one line on stderr naming it and what
is wrong, and exit code 1; the other bags are still described.
"""
from __future__ import annotations

import argparse
import json
import sys

from .bag_repair import format_repair, repair_bag
from .bags import BagError, bag_info, format_bag_info


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="lmc bag-info", description="Describe rosbag2 bags: topics, counts, "
                                 "rates, duration, contact fraction. --repair rebuilds a bag whose recorder "
                                 "was killed or whose file was damaged, from its intact parts (the original "
                                 "files are kept in BAG/repair-backup/).")
    ap.add_argument("bags", nargs="+", help="bag directories")
    ap.add_argument("--repair", action="store_true", help="rebuild MCAP index and metadata.yaml first")
    ap.add_argument("--json", action="store_true", help="print JSON instead of a table")
    args = ap.parse_args(argv)
    status = 0
    for bag in args.bags:
        try:
            if args.repair:
                res = repair_bag(bag)
                print(json.dumps(res) if args.json else format_repair(res))
            info = bag_info(bag)
            print(json.dumps(info) if args.json else format_bag_info(info))
        except (BagError, OSError) as exc:
            print(f"error: {exc}", file=sys.stderr)
            status = 1
    return status


if __name__ == "__main__":
    raise SystemExit(main())
