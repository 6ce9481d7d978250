"""The safety invariant of a fleet step, and a replay check of a sim's event log (JSONL).

:func:`step_violations` is the one statement of what a resolved step may
never do: two robots on one cell, two robots swapping, a robot on an
obstacle or off the map, a robot moving more than one cell.  The property
tests (``tests/test_safety.py``) check it on every step of random hostile
runs; :func:`replay` checks it on every step a sim recorded, and that the
log agrees with itself and with the episode summary.

    python scripts/check_event_log.py events.jsonl [--summary summary.json]
"""

from __future__ import annotations

import json
import os
from collections import Counter
from collections.abc import Collection, Mapping
from dataclasses import dataclass, field

import numpy as np

from .errors import InputError
from .grid import DELTAS, NUM_ACTIONS, STAY, Cell

# The version of the event records.  Each run's ``start`` event carries it; logs written before it was
# recorded have none and read as version 1 (the same records).  Version 2 adds lifelong runs: ``lifelong``
# in ``start``, ``arrivals`` in each ``step``, ``append_goals`` events; its one-shot logs read as version 1's.
# Version 3 adds ``relocate`` events (a held physical robot placed on the cell its bridge reports).
SCHEMA = 3
KNOWN_SCHEMAS = (1, 2, 3)


def check_schema(start: Mapping, where: str) -> int:
    """The schema version of a run's ``start`` event; InputError naming ``where`` for one this code cannot read."""
    version = start.get("schema", 1)
    if version not in KNOWN_SCHEMAS:
        raise InputError(
            where,
            f"event log schema {version!r} is not one this version reads "
            f"({', '.join(map(str, KNOWN_SCHEMAS))}): read it with the version that wrote it",
        )
    return version


def step_violations(
    grid: np.ndarray, before: Mapping[str, Cell], after: Mapping[str, Cell], stranded: Collection[str] = ()
) -> list[str]:
    """Every way the step ``before -> after`` (robot id -> cell) breaks the safety invariant; [] if none.

    ``stranded``: robots a map replaced at runtime left off the map or on an
    obstacle; staying there is no violation (the step did not put them there).
    """
    h, w = grid.shape
    out = []
    if set(before) != set(after):
        out.append(f"robots changed during the step: {sorted(set(before) ^ set(after))}")
    for rid, (x, y) in after.items():
        if rid in stranded and before.get(rid) == (x, y):
            pass
        elif not (0 <= x < w and 0 <= y < h):
            out.append(f"{rid} is at {(x, y)}, outside the {w}x{h} map")
        elif grid[y, x]:
            out.append(f"{rid} is at {(x, y)}, an obstacle")
        if rid in before:
            bx, by = before[rid]
            if abs(x - bx) + abs(y - by) > 1:
                out.append(f"{rid} jumped from {(bx, by)} to {(x, y)}")
    on: dict[Cell, str] = {}
    for rid, cell in after.items():
        if cell in on:
            out.append(f"{on[cell]} and {rid} share {cell}")
        on[cell] = rid
    was = {cell: rid for rid, cell in before.items()}
    for rid, cell in after.items():
        other = was.get(cell)
        if other is not None and other != rid and other < rid and after.get(other) == before.get(rid):
            out.append(f"{rid} and {other} swapped {before[rid]} <-> {cell}")
    return out


def grid_rows(grid: np.ndarray) -> list[str]:
    """The grid as the event log records it: row ``y`` is ``rows[y]``, ``@`` blocked, ``.`` free."""
    return ["".join("@" if b else "." for b in row) for row in np.asarray(grid, dtype=bool)]


def grid_from_rows(rows, where: str) -> np.ndarray:
    if (
        not isinstance(rows, list)
        or not rows
        or not all(isinstance(r, str) and r for r in rows)
        or len({len(r) for r in rows}) != 1
        or set("".join(rows)) - {"@", "."}
    ):
        raise InputError(where, "map rows must be equal-length strings of '.' and '@'")
    return np.array([[c == "@" for c in r] for r in rows], dtype=bool)


@dataclass
class ReplayReport:
    path: str
    events: int = 0
    steps: int = 0  # step events checked
    robot_steps: int = 0  # (robot, step) records checked
    rejected_moves: int = 0
    violations: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.violations

    def line(self) -> str:
        return (
            f"{self.path}: {self.events} events, {self.steps} steps, {self.robot_steps} robot-steps checked, "
            f"{self.rejected_moves} rejected moves, {len(self.violations)} violations"
        )


def _cell(d) -> Cell:
    return (int(d["x"]), int(d["y"]))


def _with_map(grid: np.ndarray | None, where: str) -> np.ndarray:
    if grid is None:
        raise InputError(where, "no map: the log has no start event with a map (pass one)")
    return grid


def replay(path, summary_path=None, grid: np.ndarray | None = None) -> ReplayReport:
    """Re-run the fleet of a sim event log from its events, checking every step; and the summary, when given.

    The map comes from the log's ``start`` event (``grid`` overrides it).  A
    log a restarted sim (``resume_from``) appended to holds a second run: its
    robots (added again, then a second ``start``) must be on the cells the
    first run left them on, and the summary is the last run's.  A ``map``
    event (a map replaced mid-run) is the map from then on: every robot it
    leaves off the map or on an obstacle must be listed lost, and may only
    stay where it is.  A malformed log, or one of an unknown
    :data:`SCHEMA`, raises InputError naming the line; what the log shows the fleet doing
    wrong is a violation in the report.
    """
    path = os.fspath(path)
    report = ReplayReport(path)
    bad = report.violations.append
    robots: dict[str, Cell] = {}
    goals: dict[str, Cell] = {}
    joined: dict[str, int] = {}  # robot -> first step it was expected to move for
    step, started = 0, False
    # Per robot, as the summary counts them: a removed robot's counts leave with it.
    counts: dict[str, Counter] = {}
    run_rejected = 0  # rejected moves of the last run (what its summary counts)
    adds: list[tuple[str, dict]] = []  # add_robot events after a start: runtime adds, or a restarted sim's
    stranded: set[str] = set()  # robots the last map event left on a cell off the map or blocked
    lifelong = False  # the last run's start event says lifelong: each step's arrivals hand out next goals

    def add(where, e):
        rid = e["robot_id"]
        if rid in robots:
            bad(f"{where}: {rid} added twice")
        cell = _cell(e["cell"])
        if cell in robots.values():
            bad(f"{where}: {rid} added on occupied cell {cell}")
        # A map-lost robot of a run that a restarted sim resumes is added again where the map stranded it.
        if (
            grid is not None
            and rid not in stranded
            and not (0 <= cell[0] < grid.shape[1] and 0 <= cell[1] < grid.shape[0] and not grid[cell[1], cell[0]])
        ):
            bad(f"{where}: {rid} added on {cell}, an obstacle or off the map")
        robots[rid], goals[rid], counts[rid] = cell, _cell(e["goal"]), Counter()
        joined[rid] = step + 2 if started else 0

    def commit_adds():
        for where, e in adds:
            add(where, e)
        adds.clear()

    try:
        lines = open(path, encoding="utf-8").read().splitlines()
    except FileNotFoundError:
        raise InputError(path, "no such file") from None
    for n, text in enumerate(lines, 1):
        where = f"{path}:{n}"
        try:
            e = json.loads(text)
            kind = e["event"]
        except (ValueError, KeyError, TypeError):
            raise InputError(where, "not a JSON event record") from None
        report.events += 1
        try:
            if kind != "add_robot" and not (kind == "start" and started):
                commit_adds()
            if kind == "start":
                check_schema(e, where)
                if started:  # a restarted sim: the adds since the last step were its fleet
                    for where_add, a in adds:
                        if a["robot_id"] in robots and robots[a["robot_id"]] != _cell(a["cell"]):
                            bad(
                                f"{where_add}: {a['robot_id']} resumed on {_cell(a['cell'])}, "
                                f"the last run left it on {robots[a['robot_id']]}"
                            )
                    for table in (robots, goals, counts, joined):
                        table.clear()
                    started, run_rejected = False, 0
                    commit_adds()
                started = True
                lifelong = "lifelong" in e
                step = int(e["step"])  # 0, or where a resumed sim carries on
                if grid is None and "map" in e:
                    grid = grid_from_rows(e["map"].get("rows"), f"{where}: map")
                listed = {r["robot_id"]: _cell(r["cell"]) for r in e["robots"]}
                if listed != robots:
                    bad(f"{where}: start lists {sorted(listed)}, the log added {sorted(robots)}")
            elif kind == "add_robot":
                if started:
                    adds.append((where, e))
                else:
                    add(where, e)
            elif kind == "remove_robot":
                rid = e["robot_id"]
                if robots.pop(rid, None) is None:
                    bad(f"{where}: removed unknown robot {rid}")
                stranded.discard(rid)
                goals.pop(rid, None)
                joined.pop(rid, None)
                counts.pop(rid, None)
            elif kind == "set_goal":
                if e["robot_id"] not in goals:
                    bad(f"{where}: goal set for unknown robot {e['robot_id']}")
                goals[e["robot_id"]] = _cell(e["goal"])
            elif kind == "map":
                grid = grid_from_rows(e["map"].get("rows"), f"{where}: map")
                h, w = grid.shape
                stranded = {rid for rid, (x, y) in robots.items() if not (0 <= x < w and 0 <= y < h) or grid[y, x]}
                if stranded - set(e["lost"]):
                    bad(f"{where}: the new map strands {sorted(stranded - set(e['lost']))}, not listed lost")
            elif kind == "relocate":
                rid, was, cell = e["robot_id"], _cell(e["from"]), _cell(e["to"])
                if robots.get(rid) != was:
                    bad(f"{where}: {rid} relocated from {was}, the log left it on {robots.get(rid)}")
                others = {r: c for r, c in robots.items() if r != rid}
                moved = step_violations(_with_map(grid, where), {rid: was, **others}, {rid: cell, **others})
                report.violations += [f"{where}: relocation: {v}" for v in moved]
                robots[rid] = cell
            elif kind == "rejected_move":
                report.rejected_moves += 1
                run_rejected += 1
            elif kind == "step":
                grid = _with_map(grid, where)
                if e["step"] != step + 1:
                    bad(f"{where}: step {e['step']} follows step {step}")
                step = int(e["step"])
                report.steps += 1
                records = e["robots"]
                ids = [r["robot_id"] for r in records]
                if len(set(ids)) != len(ids) or set(ids) != set(robots):
                    bad(f"{where}: step {step} records {sorted(ids)}, the fleet is {sorted(robots)}")
                before, after = {}, {}
                # Under the shield a robot may be given another move than it asked for; under the paper's rule
                # it makes the move it asked for or stays.
                shielded = e.get("resolution") == "shield"
                for r in records:
                    rid, a, x = r["robot_id"], int(r["action"]), int(r["executed"])
                    before[rid], after[rid] = _cell(r["from"]), _cell(r["to"])
                    report.robot_steps += 1
                    if robots.get(rid) != before[rid]:
                        bad(f"{where}: {rid} starts step {step} on {before[rid]}, the log left it on {robots.get(rid)}")
                    if not 0 <= a < NUM_ACTIONS or not 0 <= x < NUM_ACTIONS or (x not in (STAY, a) and not shielded):
                        bad(f"{where}: {rid} asked {a}, executed {x}")
                    elif tuple(np.add(before[rid], DELTAS[x])) != after[rid]:
                        bad(f"{where}: {rid} executed {x} but went {before[rid]} -> {after[rid]}")
                    if r["failed"] != (a != STAY and x == STAY):
                        bad(f"{where}: {rid} failed={r['failed']} for action {a} executed {x}")
                    expected_move = joined.get(rid, 0) <= step
                    if r["move"] == "joining" and expected_move or r["move"] != "joining" and not expected_move:
                        bad(f"{where}: {rid} is {r['move']!r} at step {step} (joined for step {joined.get(rid)})")
                    if r["move"] == "missing" and a != STAY:
                        bad(f"{where}: {rid} sent no move but action {a} was applied")
                    c = counts.setdefault(rid, Counter())
                    c["moves"] += x != STAY
                    c["failed_moves"] += bool(r["failed"])
                    c["missing_moves"] += r["move"] == "missing"
                if sorted(e["order"]) != sorted(ids):
                    bad(f"{where}: execution order {e['order']} is not a permutation of the robots")
                bad_step = step_violations(grid, before, after, stranded)
                stranded = {rid for rid in stranded if after.get(rid) == before.get(rid)}
                report.violations += [f"{where}: step {step}: {v}" for v in bad_step]
                robots.update(after)
                if lifelong:
                    _check_arrivals(where, step, e["arrivals"], robots, goals, counts, bad)
                solved = bool(robots) and all(robots[r] == goals[r] for r in robots)
                if e["solved"] != solved:
                    bad(f"{where}: step {step} says solved={e['solved']}, the cells say {solved}")
        except (KeyError, TypeError, ValueError) as err:
            if isinstance(err, InputError):
                raise
            raise InputError(where, f"malformed {e.get('event')!r} event ({type(err).__name__}: {err})") from None
    commit_adds()
    # Fleet changes after the last step (a goal set, a robot removed) count too.
    solved = bool(robots) and all(robots[r] == goals[r] for r in robots)
    if summary_path is not None:
        keys = ("moves", "failed_moves", "missing_moves") + (("goals_reached",) if lifelong else ())
        totals = {k: sum(c[k] for c in counts.values()) for k in keys}
        reached = {rid: counts[rid]["goals_reached"] for rid in robots} if lifelong else None
        _check_summary(os.fspath(summary_path), report, step, robots, goals, totals, solved, run_rejected, reached)
    return report


def _check_arrivals(where, step, arrivals, robots, goals, counts, bad) -> None:
    """The lifelong rule on one step's record: exactly the robots on their goals arrived, each then heads for
    its next goal."""
    arrived = {a["robot_id"]: a for a in arrivals}
    on_goal = {rid for rid, cell in robots.items() if cell == goals[rid]}
    if set(arrived) != on_goal:
        bad(f"{where}: step {step} records arrivals of {sorted(arrived)}, on their goals are {sorted(on_goal)}")
    for rid, a in arrived.items():
        if rid not in goals:
            continue
        if _cell(a["goal"]) != goals[rid]:
            bad(f"{where}: {rid} arrived at {_cell(a['goal'])}, its goal was {goals[rid]}")
        goals[rid] = _cell(a["next_goal"])
        counts.setdefault(rid, Counter())["goals_reached"] += 1


def _check_summary(path, report, step, robots, goals, totals, solved, rejected, reached=None) -> None:
    try:
        summary = json.loads(open(path, encoding="utf-8").read())
    except FileNotFoundError:
        raise InputError(path, "no such file") from None
    except ValueError as e:
        raise InputError(path, f"not JSON ({e})") from None
    want = {"steps": step, "solved": solved, "num_robots": len(robots), "rejected_moves": rejected, **totals}
    for key, value in want.items():
        if summary.get(key) != value:
            report.violations.append(f"{path}: {key} is {summary.get(key)!r}, the log says {value!r}")
    if reached is not None:
        summarised = {r["robot_id"]: r.get("goals_reached") for r in summary.get("robots", [])}
        if summarised != reached:
            report.violations.append(f"{path}: goals reached per robot {summarised}, the log says {reached}")
        if summary.get("throughput") != (totals["goals_reached"] / step if step else 0.0):
            report.violations.append(f"{path}: throughput {summary.get('throughput')!r} disagrees with the log")
    final = {r["robot_id"]: (_cell(r["cell"]), _cell(r["goal"])) for r in summary.get("robots", [])}
    logged = {rid: (robots[rid], goals[rid]) for rid in robots}
    if final != logged:
        report.violations.append(f"{path}: final cells/goals {final} disagree with the log's {logged}")
