#!/usr/bin/env python3
"""Replay a sim event log (JSONL) and check every step against the safety invariant.

Prints one line per log: events, steps, robot-steps checked, rejected moves,
violations (then each violation); exits 0 when there are none, 1 when there
are, 2 on a malformed log.  With ``--summary`` the episode summary must agree
with the log (steps, solved, robots' final cells and goals, move counters).

    source scripts/env.sh
    python scripts/check_event_log.py events.jsonl [--summary summary.json] [--map maps/a.map]
"""

from __future__ import annotations

import argparse
import sys

from primal.errors import InputError
from primal.eventlog import replay
from primal.occupancy import load_map


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("events", nargs="+", help="event log JSONL files (sim_node event_log_path)")
    ap.add_argument("--summary", help="the episode summary JSON of the (single) log")
    ap.add_argument("--map", help="the map, for a log without one in its start event (.map or Nav2 .yaml)")
    args = ap.parse_args(argv)
    if args.summary and len(args.events) > 1:
        ap.error("--summary goes with a single event log")
    rc = 0
    try:
        grid = load_map(args.map).grid if args.map else None
        for path in args.events:
            report = replay(path, args.summary, grid=grid)
            print(report.line())
            for v in report.violations:
                print(f"  violation: {v}")
            rc = max(rc, 0 if report.ok else 1)
    except InputError as e:
        print(f"check_event_log: {e}", file=sys.stderr)
        return 2
    return rc


if __name__ == "__main__":
    sys.exit(main())
