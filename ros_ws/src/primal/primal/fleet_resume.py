"""Where a fleet stood at the end of a sim's event log: for a sim restarted mid-run to carry on from there.

The log (``sim_node`` ``event_log_path``, JSONL) holds every fleet change and
every step as it was executed; the last step's cells, with the robots added,
removed and re-goaled up to it, are the fleet as the planners last saw it.
"""

from __future__ import annotations

import json
import os

import numpy as np

from .errors import InputError
from .eventlog import check_schema, grid_from_rows
from .fleet import RobotSpec, parse_cell, parse_kind


def fleet_at_end(path) -> tuple[int, list[RobotSpec]]:
    """``(last step, robots on their cells then)`` of an event log, robots in the order they joined."""
    path = os.fspath(path)
    robots: dict[str, RobotSpec] = {}
    step = 0
    try:
        with open(path, encoding="utf-8") as f:
            lines = f.read().splitlines()
    except FileNotFoundError:
        raise InputError(path, "no such file") from None
    for lineno, text in enumerate(lines, start=1):
        where = f"{path}:{lineno}"
        try:
            e = json.loads(text)
            kind = e["event"]
            if kind == "start":
                check_schema(e, where)
            elif kind == "add_robot":
                robots[e["robot_id"]] = RobotSpec(
                    e["robot_id"],
                    parse_cell(e["cell"], where),
                    parse_cell(e["goal"], where),
                    parse_kind(e["kind"], where),
                )
            elif kind == "remove_robot":
                robots.pop(e["robot_id"], None)
            elif kind == "set_goal":
                r = robots[e["robot_id"]]
                robots[r.robot_id] = RobotSpec(r.robot_id, r.cell, parse_cell(e["goal"], where), r.kind)
            elif kind == "relocate":
                r = robots[e["robot_id"]]
                robots[r.robot_id] = RobotSpec(r.robot_id, parse_cell(e["to"], where), r.goal, r.kind)
            elif kind == "step":
                step = int(e["step"])
                for rec in e["robots"]:
                    r = robots[rec["robot_id"]]
                    robots[r.robot_id] = RobotSpec(r.robot_id, parse_cell(rec["to"], where), r.goal, r.kind)
                for a in e.get("arrivals", ()):  # a lifelong run's robots head for their next goals
                    r = robots[a["robot_id"]]
                    robots[r.robot_id] = RobotSpec(r.robot_id, r.cell, parse_cell(a["next_goal"], where), r.kind)
        except json.JSONDecodeError as err:
            if lineno == len(lines):
                break  # a line cut short when the sim died: the steps before it stand
            raise InputError(where, f"not JSON ({err.msg})") from None
        except (KeyError, TypeError, ValueError) as err:
            raise InputError(where, f"malformed event ({err!r})") from None
    return step, list(robots.values())


def map_at_end(path) -> tuple[str, int, np.ndarray] | None:
    """``(source, step, grid)`` of the last map a sim loaded mid-run (its ``map`` event), or None if it kept
    its ``map_path`` map."""
    path = os.fspath(path)
    with open(path, encoding="utf-8") as f:
        lines = f.read().splitlines()
    last = None
    for lineno, text in enumerate(lines, start=1):
        if '"event":"map"' not in text:  # the sim writes compact JSON
            continue
        try:
            e = json.loads(text)
        except json.JSONDecodeError:
            if lineno == len(lines):
                break  # cut short when the sim died, as in fleet_at_end
            raise InputError(f"{path}:{lineno}", "not JSON") from None
        try:
            last = (str(e["source"]), int(e["step"]), grid_from_rows(e["map"]["rows"], f"{path}:{lineno}: map"))
        except (KeyError, TypeError, ValueError):
            raise InputError(f"{path}:{lineno}", "malformed map event") from None
    return last


def last_process_seq(path) -> int:
    """The largest ``seq`` of the log's process events (fleet_bringup's supervision, see
    :meth:`primal.fleet.FleetSim.log_process_event`), 0 if none: a restarted sim logs only later ones."""
    path = os.fspath(path)
    with open(path, encoding="utf-8") as f:
        lines = f.read().splitlines()
    last = 0
    for lineno, text in enumerate(lines, start=1):
        if '"event":"process"' not in text:
            continue
        try:
            last = max(last, int(json.loads(text)["seq"]))
        except json.JSONDecodeError:
            if lineno == len(lines):
                break  # cut short when the sim died, as in fleet_at_end
            raise InputError(f"{path}:{lineno}", "not JSON") from None
        except (KeyError, TypeError, ValueError):
            raise InputError(f"{path}:{lineno}", "malformed process event") from None
    return last
