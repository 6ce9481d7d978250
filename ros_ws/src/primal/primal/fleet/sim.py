"""The fleet authority: :class:`FleetSim` (membership, move checks, step resolution, rescue claims, map swaps,
physical robots' undo, summary); see :mod:`primal.fleet`."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..errors import InputError
from ..eventlog import SCHEMA, grid_rows
from ..grid import ACTION_NAMES, DELTAS, NUM_ACTIONS, STAY, Cell
from ..guidance import GUIDANCES, CongestionGuidance
from ..instances import connected_components
from ..lifelong.tasks import GoalSource
from ..planners.astar import distance_cache
from ..shield import StepShield
from ..world import GridWorld
from .records import (
    RESCUE,
    ExecutedMove,
    Move,
    Robot,
    RobotKind,
    RobotStatus,
    cell_dict,
    check_robot_id,
    parse_cell,
    parse_kind,
)

STEP_RESOLUTIONS = ("random_order", "shield")


class FleetSim:
    """Robots on one static grid, stepped from the moves they send.

    ``step_resolution`` "random_order" is the paper's rule: the moves execute
    one after another in a random order and a move into a cell occupied at
    that moment fails.  "shield" resolves the step as a traffic manager: the
    collision shield (:mod:`primal.shield`) turns every robot's move and
    distribution into one conflict-free joint move, each robot's own move
    first in its ranking.  Robots whose move is missing, held robots and
    physical robots (they only ever make the move they asked for, and only
    into a cell free once the others have moved) are fixed obstacles to it;
    robots under rescue make their planned moves.  With ``guidance``
    "congestion" the shield ranks by distances weighted by the traffic so far
    (:mod:`primal.guidance`), as ``primal lifelong`` does; the count starts
    afresh on a new map.

    Lifelong mode (:meth:`set_lifelong`) applies POGEMA's rule, as
    :func:`primal.lifelong.run.run_lifelong` does: a robot on its goal after
    step t (t >= 1) has reached it, and its next goal applies from step t on,
    so the state of step t already carries it.  The run lasts a fixed number
    of steps (:meth:`lifelong_done`); robots may share goals.  A robot that
    confirms its moves (a physical one) counts an arrival only where it stands
    once its move of the step is settled: confirmed (:meth:`confirm_move`), or
    undone (:meth:`undo_move`, back on the cell it left); so a counted goal is
    never taken back.
    """

    def __init__(
        self,
        grid: np.ndarray,
        seed: int | None = None,
        step_resolution: str = "random_order",
        stale_after_missing: int = 0,
        guidance: str = "none",
    ):
        """``stale_after_missing``: a robot whose move is missing this many steps in a row shows STALE
        until its planner answers (a planner cut off or dead; 0: never).  ``guidance``: the shield's
        ranking, one of :data:`primal.guidance.GUIDANCES`."""
        if step_resolution not in STEP_RESOLUTIONS:
            raise ValueError(f"step_resolution {step_resolution!r} is not one of {STEP_RESOLUTIONS}")
        if guidance not in GUIDANCES:
            raise ValueError(f"guidance {guidance!r} is not one of {GUIDANCES}")
        self.grid = np.asarray(grid, dtype=bool)
        self.seed = seed
        self.step_resolution = step_resolution
        self.stale_after_missing = stale_after_missing
        self._shield: StepShield | None = None  # rebuilt when the robots or the map change
        self._shield_ids: list[str] = []
        self.guidance = guidance
        self._congestion: CongestionGuidance | None = None  # the traffic count on the current map
        self.world = GridWorld(self.grid, [], [], rng=np.random.default_rng(seed))
        self._ids: list[str] = []  # world agent index -> robot id
        self.robots: dict[str, Robot] = {}
        self.step = 0
        self.started = False
        self._moves: dict[str, Move] = {}  # accepted moves for step self.step + 1
        self._expected_count: int | None = None  # len(self.expected()), cached
        self._events: list[dict] = []
        self._last_step: dict[str, ExecutedMove] = {}  # the robots' moves of step self.step (undo_move)
        self._last_step_event: dict | None = None  # its event record, corrected by undo_move
        self.rejected_moves = 0
        self.rescued: frozenset[str] = frozenset()  # robots the rescue planner commands (see set_rescue)
        self._next_rescue: frozenset[str] | None = None  # a claim applied with the next resolved step
        self.rescues: list[dict] = []
        self.rescue_timeouts = 0  # hand-backs of a silent rescue planner's robots (hand_back_rescue)
        self._regions: np.ndarray | None = None  # connected free regions, computed on the first goal check
        self._map_lost: set[str] = set()  # robots held LOST because a new map strands them (see set_map)
        self.lifelong: GoalSource | None = None  # where arrivals' next goals come from (see set_lifelong)
        self.lifelong_steps = 0
        self._agent: dict[str, int] = {}  # robot id -> its agent index in self.lifelong
        # Lifelong: move-confirming robots that moved in the last step; their arrival waits for confirm_move.
        self._unconfirmed: set[str] = set()

    # --- robots ------------------------------------------------------------------
    @property
    def robot_ids(self) -> list[str]:
        return list(self._ids)

    def _check_cell(self, cell, where: str, what: str) -> Cell:
        cell = parse_cell(cell, where)
        h, w = self.grid.shape
        if not (0 <= cell[0] < w and 0 <= cell[1] < h):
            raise InputError(where, f"{what} {cell} is outside the {w}x{h} map")
        if self.grid[cell[1], cell[0]]:
            raise InputError(where, f"{what} {cell} is an obstacle")
        return cell

    def _check_goal(self, robot_id: str, goal, cell: Cell) -> Cell:
        goal = self._check_cell(goal, robot_id, "goal")
        self._check_reachable(robot_id, goal, cell)
        # A lifelong errand is a place, not a robot's parking cell: several robots may be sent there.
        if self.lifelong is None:
            for other in self.robots.values():
                if other.robot_id != robot_id and other.goal == goal:
                    raise InputError(robot_id, f"goal {goal} is already robot {other.robot_id}'s goal")
        return goal

    def _check_reachable(self, robot_id: str, goal: Cell, cell: Cell) -> None:
        if self._off_map(cell):
            raise InputError(robot_id, f"its cell {cell} is not a free cell of the map (it is lost there)")
        if self._regions is None:
            self._regions = connected_components(self.grid)
        if self._regions[goal[1], goal[0]] != self._regions[cell[1], cell[0]]:
            raise InputError(robot_id, f"goal {goal} is unreachable from cell {cell} (another region of the map)")

    def _robot(self, robot_id) -> Robot:
        robot = self.robots.get(robot_id) if isinstance(robot_id, str) else None
        if robot is None:
            raise InputError(f"robot {robot_id!r}", "no such robot")
        return robot

    def add_robot(self, robot_id: str, cell, goal, kind: RobotKind | int | str = RobotKind.SIMULATED) -> Robot:
        """Place a new robot on a free, unoccupied cell with a goal nobody else has."""
        check_robot_id(robot_id)
        if robot_id in self.robots:
            raise InputError(robot_id, "a robot with this id is already in the fleet")
        kind = parse_kind(kind, f"{robot_id}: kind")
        cell = self._check_cell(cell, robot_id, "cell")
        for other in self.robots.values():
            if other.cell == cell:
                raise InputError(robot_id, f"cell {cell} is occupied by robot {other.robot_id}")
        goal = self._check_goal(robot_id, goal, cell)
        if self.lifelong is not None:
            try:
                self._agent[robot_id] = self.lifelong.add_agent(goal, cell)
            except InputError as e:
                raise InputError(robot_id, e.what) from None
        self.world.add_agent(cell, goal)
        self._ids.append(robot_id)
        self._expected_count = None
        robot = Robot(
            robot_id,
            kind,
            cell,
            goal,
            since_step=self.step + 1 if self.started else self.step,
            last_update_step=self.step,
        )
        if cell == goal:
            robot.reached_goal_step = robot.since_step
        robot.update_status(self.stale_after_missing)
        self.robots[robot_id] = robot
        self._events.append(
            {
                "event": "add_robot",
                "step": self.step,
                "robot_id": robot_id,
                "kind": kind.label,
                "cell": cell_dict(cell),
                "goal": cell_dict(goal),
            }
        )
        return robot

    def remove_robot(self, robot_id: str) -> Robot:
        robot = self._robot(robot_id)
        i = self._ids.index(robot_id)
        self.world.remove_agent(i)
        del self._ids[i]
        del self.robots[robot_id]
        self._moves.pop(robot_id, None)
        self._map_lost.discard(robot_id)
        self._agent.pop(robot_id, None)
        self._unconfirmed.discard(robot_id)
        self.rescued = self.rescued - {robot_id}
        if self._next_rescue is not None:
            self._next_rescue = self._next_rescue - {robot_id}
        self._expected_count = None
        self._events.append(
            {"event": "remove_robot", "step": self.step, "robot_id": robot_id, "cell": cell_dict(robot.cell)}
        )
        return robot

    def set_goal(self, robot_id: str, goal) -> Robot:
        robot = self._robot(robot_id)
        goal = self._check_goal(robot_id, goal, robot.cell)
        self._assign_goal(robot, goal)
        self._events.append({"event": "set_goal", "step": self.step, "robot_id": robot_id, "goal": cell_dict(goal)})
        if robot_id in self._map_lost:  # lost for its goal alone (a cell off the map refuses any goal)
            self._map_lost.discard(robot_id)
            self.release(robot_id)
        return robot

    def _assign_goal(self, robot: Robot, goal: Cell) -> None:
        robot.goal = goal
        self.world.goals[self._ids.index(robot.robot_id)] = goal
        robot.reached_goal_step = self.step if robot.cell == goal else None
        robot.steps_on_goal = 0
        robot.update_status(self.stale_after_missing)

    # --- lifelong mode ------------------------------------------------------------------
    def set_lifelong(self, goals: GoalSource, steps: int) -> None:
        """Lifelong mode for ``steps`` steps, before :meth:`start`: the robots, in the order they joined, are
        agents 0.. of ``goals`` and take its first goals; every arrival takes its next one."""
        if self.started:
            raise RuntimeError("lifelong mode is set before the fleet starts")
        if steps < 1:
            raise ValueError(f"lifelong steps must be at least 1, got {steps}")
        first = goals.first_goals()
        if len(first) != len(self._ids):
            raise ValueError(f"{len(first)} agents' goals for {len(self._ids)} robots")
        self.lifelong, self.lifelong_steps = goals, int(steps)
        for i, (rid, goal) in enumerate(zip(self._ids, first)):
            self.set_goal(rid, goal)
            self._agent[rid] = i

    def lifelong_done(self) -> bool:
        """A lifelong run has made its steps (a one-shot run is never done this way)."""
        return self.lifelong is not None and self.step >= self.lifelong_steps

    def goal_queue(self, robot_id: str, limit: int | None = None) -> list[Cell]:
        """The goals still to come after the robot's current one (known ones: drawn goals are drawn on arrival),
        the first ``limit`` of them."""
        self._robot(robot_id)
        return self.lifelong.queue(self._agent[robot_id], limit) if self.lifelong is not None else []

    def append_goals(self, robot_id: str, goals) -> list[Cell]:
        """Append ``goals`` to a lifelong robot's queue; InputError naming the robot and the goal, and nothing
        changed, if one is bad.  Returns the goals appended."""
        robot = self._robot(robot_id)
        if self.lifelong is None:
            raise InputError(robot_id, "the fleet is not in lifelong mode (tasks_path or lifelong): no goal queue")
        if not isinstance(goals, (list, tuple)) or not goals:
            raise InputError(robot_id, f"expected a non-empty list of goals, got {goals!r}")
        # Reachable from where the robot is now: it stays in its region, the map permitting.
        cells = []
        for goal in goals:
            cell = self._check_cell(goal, robot_id, "goal")
            self._check_reachable(robot_id, cell, robot.cell)
            cells.append(cell)
        self.lifelong.append(self._agent[robot_id], cells)
        self._events.append(
            {"event": "append_goals", "step": self.step, "robot_id": robot_id, "goals": [cell_dict(c) for c in cells]}
        )
        return cells

    def _arrive(self, robot_ids: Sequence[str]) -> list[dict]:
        """The lifelong rule after a step: every robot on its goal has reached it and takes its next goal."""
        assert self.lifelong is not None
        arrivals = []
        for rid in robot_ids:
            robot = self.robots[rid]
            if robot.cell != robot.goal:
                continue
            robot.goals_reached += 1
            reached = robot.goal
            self._assign_goal(robot, self.lifelong.next_goal(self._agent[rid], robot.cell))
            arrivals.append({"robot_id": rid, "goal": cell_dict(reached), "next_goal": cell_dict(robot.goal)})
        return arrivals

    # --- stepping --------------------------------------------------------------------
    def start(self) -> None:
        """Step 0's state is out: from now on moves for step 1 are accepted."""
        if self.started:
            return
        self.started = True
        self._expected_count = None
        h, w = self.grid.shape
        # The map rides along so that primal.eventlog.replay can check a log on its own.
        self._events.append(
            {
                "event": "start",
                "step": self.step,
                "schema": SCHEMA,
                "robots": [self._robot_record(r) for r in self.state()],
                "map": {"width": w, "height": h, "rows": grid_rows(self.grid)},
            }
        )
        if self.lifelong is not None:
            self._events[-1]["lifelong"] = {"steps": self.lifelong_steps}

    def expected(self) -> list[str]:
        """Robots that were in the last state sent out, i.e. that should send a move for ``step + 1``."""
        return [rid for rid in self._ids if self.robots[rid].since_step <= self.step]

    def waiting_for(self) -> list[str]:
        """Expected robots whose move for ``step + 1`` has not arrived (a robot a new map strands is not
        waited for: it cannot move, and its planner may not know where it is)."""
        if not self.missing_count():
            return []
        return [rid for rid in self.expected() if rid not in self._moves and rid not in self._map_lost]

    def missing_count(self) -> int:
        """How many of :meth:`waiting_for` there are (constant time while no robot is map-lost: the sim
        asks after every move)."""
        if self._expected_count is None:
            self._expected_count = len(set(self.expected()) - self._map_lost)
        # Moves are accepted only from expected robots, so every accepted move is one of theirs.
        if self._map_lost:
            return self._expected_count - len(self._moves.keys() - self._map_lost)
        return self._expected_count - len(self._moves)

    def submit_move(
        self,
        robot_id: str,
        step: int,
        action: int,
        source: str = "primal",
        topic_robot_id: str | None = None,
        probabilities: Sequence[float] | None = None,
    ) -> None:
        """Accept one robot's move for ``step``; raises InputError (and logs a rejection event) otherwise.

        ``topic_robot_id`` is the robot whose topic the move came in on, when
        that is known; it must name the same robot as the message.
        ``probabilities`` (5 numbers) rank the robot's other moves under the
        shield; anything else there (NaN, all zero) means no preference.
        """
        try:
            self._check_move(robot_id, step, action, topic_robot_id)
            self._check_source(robot_id, str(source))
        except InputError as e:
            self.rejected_moves += 1
            self._events.append(
                {
                    "event": "rejected_move",
                    "step": self.step,
                    "robot_id": str(robot_id),
                    "move_step": int(step) if isinstance(step, (int, np.integer)) else None,
                    "action": int(action) if isinstance(action, (int, np.integer)) else None,
                    "reason": e.what,
                }
            )
            raise
        probs = None
        if probabilities is not None and len(probabilities) == NUM_ACTIONS:
            probs = tuple(map(float, probabilities))
        self._moves[robot_id] = Move(int(action), str(source), probs)

    def _check_move(self, robot_id, step, action, topic_robot_id) -> None:
        name = topic_robot_id if topic_robot_id is not None else robot_id
        where = f"move from {name!r}"
        if not isinstance(robot_id, str):
            raise InputError(where, f"robot id {robot_id!r} is not a string")
        if topic_robot_id is not None and robot_id != topic_robot_id:
            raise InputError(where, f"message names robot {robot_id!r}, not the topic's robot")
        if robot_id not in self.robots:
            raise InputError(where, "no such robot")
        if not self.started:
            raise InputError(where, "the fleet has not started")
        if step != self.step + 1:
            raise InputError(where, f"is for step {step}, the fleet is at step {self.step} (expects {self.step + 1})")
        if self.robots[robot_id].since_step > self.step:
            raise InputError(where, f"robot joined after step {self.step}: its first move is for step {self.step + 2}")
        if not isinstance(action, (int, np.integer)) or not 0 <= action < NUM_ACTIONS:
            raise InputError(where, f"action {action!r} is not in 0..{NUM_ACTIONS - 1}")
        if robot_id in self._moves:
            first = ACTION_NAMES[self._moves[robot_id].action]
            raise InputError(where, f"second move for step {step} ignored (the first, {first}, stands)")

    def _check_source(self, robot_id: str, source: str) -> None:
        # One commander per robot and step, whatever order the moves arrive in: see set_rescue.
        if robot_id in self.rescued and source != RESCUE:
            raise InputError(f"move from {robot_id!r}", f"robot is under rescue: a {source!r} move is not accepted")
        if source == RESCUE and robot_id not in self.rescued:
            raise InputError(f"move from {robot_id!r}", "a rescue move for a robot not under rescue")

    def set_rescue(
        self, robot_ids: Sequence[str], step: int, reason: str, planned_steps: int = 0, runtime_s: float = 0.0
    ) -> None:
        """The rescue planner takes ``robot_ids`` over (an empty list: hands every robot back).

        Applied with the next resolved step: in the states after it, those
        robots show planner ``"rescue"`` and status RESCUE, and only moves
        with source ``"rescue"`` are accepted for them (only for them), so
        their planners, which see the same state, are silent and a step never
        has two commanders.  ``step`` is the state the rescue decided on.
        """
        ids = list(dict.fromkeys(robot_ids))
        for rid in ids:
            self._robot(rid)
        self._next_rescue = frozenset(ids)
        record = {
            "step": int(step),
            "robots": ids,
            "reason": str(reason),
            "planned_steps": int(planned_steps),
            "runtime_s": float(runtime_s),
        }
        if ids:
            self.rescues.append(record)
        self._events.append({"event": "rescue", "fleet_step": self.step, **record})

    def hand_back_rescue(self, reason: str = "timeout", silent_s: float = 0.0) -> list[str]:
        """The sim's own hand-back of every robot under rescue, by the path of an empty claim (applied with the
        next resolved step), when the rescue planner went silent for ``silent_s`` (it died or hangs); the
        ``rescue`` event names the robots, the summary counts it in ``rescue_timeouts``.  Returns their ids."""
        ids = [rid for rid in self._ids if rid in self.rescued]
        if ids:
            self.set_rescue([], self.step, reason)
            self._events[-1].update(handed_back=ids, silent_s=round(float(silent_s), 3))
            self.rescue_timeouts += 1
        return ids

    def advance(self) -> dict:
        """Resolve step ``step + 1`` from the accepted moves (a missing move is STAY); returns its event record."""
        if not self.started:
            self.start()
        for rid in [r for r in self._ids if r in self._unconfirmed]:
            self.confirm_move(rid)  # neither undone nor confirmed: the move stands
        expected = set(self.expected())
        actions = np.array(
            [self._moves[rid].action if rid in self._moves else STAY for rid in self._ids], dtype=np.int64
        )
        before = [self.robots[rid].cell for rid in self._ids]
        allowed = self._allowed(actions, before)
        shielded = self._shielded(allowed, before, expected) if self.step_resolution == "shield" else None
        if shielded is None:
            result = self.world.step(allowed)
        else:
            result = self.world.step(shielded[0], order=shielded[1])
            if self._shield is not None:
                self._shield.advance(self.world.positions)
        result.failed |= (actions != STAY) & (result.executed == STAY)
        self.step += 1
        records = []
        for i, rid in enumerate(self._ids):
            robot = self.robots[rid]
            move = self._moves.get(rid)
            robot.cell = (int(self.world.positions[i, 0]), int(self.world.positions[i, 1]))
            robot.last_action = int(result.executed[i])
            robot.last_move_failed = bool(result.failed[i])
            robot.last_update_step = self.step
            if rid in expected:
                robot.decided_steps += 1
                robot.policy_steps += move is not None and move.source != RESCUE
            if move is not None:
                robot.planner = move.source
                robot.missing_streak = 0
                status = "accepted"
            elif rid in expected:
                robot.missing_moves += 1
                robot.missing_streak += 1
                if robot.first_missing_step is None:
                    robot.first_missing_step = self.step
                robot.last_missing_step = self.step
                status = "missing"
            else:
                status = "joining"
            robot.moves += int(result.executed[i] != STAY)
            robot.failed_moves += int(result.failed[i])
            if robot.cell == robot.goal:
                robot.steps_on_goal += 1
                if robot.reached_goal_step is None:
                    robot.reached_goal_step = self.step
                    robot.at_arrival = (robot.policy_steps, robot.decided_steps)
            else:
                robot.steps_on_goal = 0
                robot.reached_goal_step = None
            robot.update_status(self.stale_after_missing)
            records.append(
                {
                    "robot_id": rid,
                    "from": cell_dict(before[i]),
                    "to": cell_dict(robot.cell),
                    "action": int(actions[i]),
                    "executed": robot.last_action,
                    "failed": robot.last_move_failed,
                    "move": status,
                    "source": move.source if move is not None else None,
                }
            )
        self._check_safety(before)
        arrivals = None
        if self.lifelong is not None:
            # A move that may yet be undone counts no arrival: it waits for confirm_move (or undo_move).
            self._unconfirmed = {
                rid for i, rid in enumerate(self._ids) if self.robots[rid].confirms_moves and result.executed[i] != STAY
            }
            arrivals = self._arrive([rid for rid in self._ids if rid not in self._unconfirmed])
        if self._next_rescue is not None:
            for rid in self.rescued - self._next_rescue:
                self.robots[rid].planner = "none"  # until its planner's next move
            self.rescued, self._next_rescue = self._next_rescue, None
        for rid in self.rescued:
            self.robots[rid].planner = RESCUE
            self.robots[rid].status = RobotStatus.RESCUE
        self._moves.clear()
        self._expected_count = None
        event = {
            "event": "step",
            "step": self.step,
            "order": [self._ids[i] for i in result.order],
            "robots": records,
            "solved": self.solved(),
        }
        if self.step_resolution == "shield":
            event["resolution"] = "shield" if shielded is not None else "random_order"
        if arrivals is not None:
            event["arrivals"] = arrivals
        self._events.append(event)
        self._last_step = {
            rid: ExecutedMove(before[i], self.robots[rid].last_action) for i, rid in enumerate(self._ids)
        }
        self._last_step_event = event
        return event

    def _shielded(
        self, allowed: np.ndarray, before: Sequence[Cell], expected: set[str]
    ) -> tuple[np.ndarray, list[int]] | None:
        """The step's actions and execution order through the shield, or None (the paper's rule this step)
        when the rescue's planned moves conflict with the robots the shield must keep still."""
        ids = self._ids
        goals = [self.robots[rid].goal for rid in ids]
        if self._shield is None or self._shield_ids != ids or self._shield.grid is not self.world.grid:
            waited = dict(zip(self._shield_ids, self._shield.waited)) if self._shield is not None else {}
            if self.guidance == "congestion" and (self._shield is None or self._shield.grid is not self.world.grid):
                # Robots joining or leaving keep the count; a new map starts one.
                self._congestion = CongestionGuidance(distance_cache(self.world.grid))
            self._shield = StepShield(
                self.world.grid,
                goals,
                seed=0 if self.seed is None else self.seed,
                waited=[waited.get(rid, 0) for rid in ids],
                guidance=self._congestion,
            )
            self._shield_ids = list(ids)
        elif any(tuple(g) != tuple(map(int, h)) for g, h in zip(goals, self._shield.goals)):
            self._shield.set_goals(goals)
        probs = np.zeros((len(ids), NUM_ACTIONS))
        fixed, planned, physical = [], {}, []
        for i, rid in enumerate(ids):
            robot, move = self.robots[rid], self._moves.get(rid)
            if move is not None and move.probabilities is not None:
                probs[i] = move.probabilities
            if robot.held is not None or move is None or rid not in expected:
                fixed.append(i)
            elif robot.confirms_moves:
                fixed.append(i)
                physical.append(i)
            elif move.source == RESCUE:
                dx, dy = DELTAS[allowed[i]]
                planned[i] = (before[i][0] + int(dx), before[i][1] + int(dy))
        resolved = self._shield.resolve(before, probs, allowed, fixed=fixed, planned=planned)
        if resolved is None:
            return None
        actions, order = resolved
        # Physical robots move last, each only into a cell nobody holds once the others have moved.
        after = {(c[0] + int(DELTAS[a][0]), c[1] + int(DELTAS[a][1])) for c, a in zip(before, actions)}
        for i in physical:
            dx, dy = DELTAS[allowed[i]]
            target = (before[i][0] + int(dx), before[i][1] + int(dy))
            if allowed[i] != STAY and target not in after and not self._off_map(target):
                actions[i] = allowed[i]
                after.add(target)
                order.remove(i)
                order.append(i)
        return actions, order

    def _allowed(self, actions: np.ndarray, before: Sequence[Cell]) -> np.ndarray:
        """The actions with held robots' and moves into a move-confirming robot's cell turned into STAY."""
        allowed = actions.copy()
        confirming = {c for rid, c in zip(self._ids, before) if self.robots[rid].confirms_moves}
        for i, rid in enumerate(self._ids):
            if self.robots[rid].held is not None:
                allowed[i] = STAY
            elif confirming and allowed[i] != STAY:
                dx, dy = DELTAS[allowed[i]]
                if (before[i][0] + int(dx), before[i][1] + int(dy)) in confirming:
                    allowed[i] = STAY
        return allowed

    # --- the map --------------------------------------------------------------------------
    def _off_map(self, cell: Cell) -> bool:
        h, w = self.grid.shape
        return not (0 <= cell[0] < w and 0 <= cell[1] < h) or bool(self.grid[cell[1], cell[0]])

    def set_map(self, grid: np.ndarray, source: str = "") -> dict[str, str]:
        """Replace the map mid-run (the sim node's ``fleet/load_map``); from the next resolved step on.

        A robot whose cell the new map leaves out or blocks, or whose goal it
        does, is held LOST where it is (never moved onto the new map, never
        teleported): an obstacle that nobody enters and the step does not wait
        for.  It is released when a later map makes its cell and goal free
        again, or, for a goal alone, when it gets a new goal.  The others carry
        on.  Returns the robots now lost and why; the ``map`` event records the
        new map and them, and a ``hold``/``release`` event follows per robot.
        """
        grid = np.asarray(grid, dtype=bool)
        if grid.shape == self.grid.shape and np.array_equal(grid, self.grid):
            return {}
        self.grid = grid
        self._regions = None
        self.world.set_grid(grid)
        h, w = grid.shape
        lost = {}
        for rid in self._ids:
            r = self.robots[rid]
            for what, cell in (("cell", r.cell), ("goal", r.goal)):
                if self._off_map(cell):
                    inside = 0 <= cell[0] < w and 0 <= cell[1] < h
                    lost[rid] = f"its {what} {cell} is {'an obstacle in' if inside else 'outside'} the new {w}x{h} map"
                    break
        self._events.append(
            {
                "event": "map",
                "step": self.step,
                "source": str(source),
                "map": {"width": w, "height": h, "rows": grid_rows(grid)},
                "lost": sorted(lost),
            }
        )
        for rid in sorted(self._map_lost - set(lost)):
            self._map_lost.discard(rid)
            self.release(rid)
        for rid, reason in lost.items():
            self.hold(rid, RobotStatus.LOST, reason)
            self._map_lost.add(rid)
        self._expected_count = None
        return lost

    # --- physical robots ---------------------------------------------------------------
    def set_confirms_moves(self, robot_id: str, on: bool = True) -> None:
        """From the next step, ``robot_id``'s moves count only once :meth:`undo_move` was not called."""
        self._robot(robot_id).confirms_moves = bool(on)

    def hold(self, robot_id: str, status: RobotStatus | int, reason: str = "") -> None:
        """Keep a robot where it is, an obstacle, in ``status`` (stalled, lost, stale) until released."""
        robot = self._robot(robot_id)
        if robot.held == status:
            return
        robot.held = RobotStatus(status)
        robot.update_status(self.stale_after_missing)
        self._events.append(
            {
                "event": "hold",
                "step": self.step,
                "robot_id": robot_id,
                "status": robot.held.label,
                "cell": cell_dict(robot.cell),
                "reason": reason,
            }
        )

    def release(self, robot_id: str) -> None:
        """Let a held robot move again; one a new map strands stays held (only :meth:`set_map` or
        :meth:`set_goal` free it)."""
        robot = self._robot(robot_id)
        if robot.held is None or robot_id in self._map_lost:
            return
        robot.held = None
        robot.update_status(self.stale_after_missing)
        self._events.append(
            {"event": "release", "step": self.step, "robot_id": robot_id, "cell": cell_dict(robot.cell)}
        )

    def relocate(self, robot_id: str, cell, reason: str = "") -> None:
        """A held robot is on ``cell`` after all (its restarted bridge found it where an undone move took it):
        take that as the truth, between two steps, and release it.  ``cell`` must be the held cell or one next
        to it, free on the map and of every other robot, so no robot jumps and none shares a cell; a robot a new
        map strands stays held.  Raises InputError naming the robot otherwise (it stays held).  A ``relocate``
        event records it (replay moves the robot there too)."""
        robot = self._robot(robot_id)
        cell = self._check_cell(cell, robot_id, "reported cell")
        was = robot.cell
        if robot.held is None or robot_id in self._map_lost:
            raise InputError(robot_id, "only a robot held stalled, lost or stale is relocated")
        if abs(cell[0] - was[0]) + abs(cell[1] - was[1]) > 1:
            raise InputError(robot_id, f"reported cell {cell} is not {was} or next to it")
        other = next((r.robot_id for r in self.robots.values() if r.cell == cell and r is not robot), None)
        if other is not None:
            raise InputError(robot_id, f"reported cell {cell} is {other}'s")
        if cell != was:
            self.world.move_back(self._ids.index(robot_id), cell)
            robot.cell = cell
            # An undo_move later in this step must not put it back where it no longer is.
            self._last_step[robot_id] = ExecutedMove(cell, STAY)
            if robot.cell != robot.goal:
                robot.steps_on_goal, robot.reached_goal_step = 0, None
            self._events.append(
                {
                    "event": "relocate",
                    "step": self.step,
                    "robot_id": robot_id,
                    "from": cell_dict(was),
                    "to": cell_dict(cell),
                    "reason": reason,
                }
            )
        self.release(robot_id)

    def confirm_move(self, robot_id: str) -> None:
        """The robot's move of the last step happened (its bridge reports it on the cell).  In lifelong mode its
        arrival, if it stands on its goal, counts now, in that step's record: call it before the step's events
        are popped, as :meth:`undo_move`.  So a counted goal is never taken back."""
        self._robot(robot_id)
        if robot_id in self._unconfirmed:
            self._unconfirmed.discard(robot_id)
            self._arrive_settled(robot_id)

    def _arrive_settled(self, robot_id: str) -> None:
        # The lifelong rule for one robot whose move of the last step is settled, added to the step's record.
        arrivals = self._arrive([robot_id])
        event = self._last_step_event
        if arrivals and event is not None:
            event["arrivals"] += arrivals
            event["solved"] = self.solved()

    def undo_move(self, robot_id: str, reason: str = "") -> None:
        """The robot's move of the last step did not happen (a physical robot did not arrive): put it back on
        the cell it left and hold it there, stalled.  Nobody can have entered that cell in the step (see
        :meth:`_allowed`).  The step's event record is corrected: call it before its events are popped."""
        robot = self._robot(robot_id)
        last = self._last_step.get(robot_id)
        if last is None or last.executed == STAY:
            self.hold(robot_id, RobotStatus.STALLED, reason)
            return
        back = last.before
        if any(r.cell == back for r in self.robots.values()):
            raise RuntimeError(f"step {self.step}: cannot undo {robot_id}'s move, {back} was entered")
        self.world.move_back(self._ids.index(robot_id), back)
        self._last_step[robot_id] = ExecutedMove(back, STAY)
        robot.cell = back
        robot.moves -= 1
        robot.failed_moves += 1
        robot.last_action, robot.last_move_failed = STAY, True
        if robot.cell != robot.goal:
            robot.steps_on_goal, robot.reached_goal_step = 0, None
        event = self._last_step_event
        assert event is not None, "a robot's last move comes with its step's record"
        record = next(r for r in event["robots"] if r["robot_id"] == robot_id)
        record.update(to=cell_dict(back), executed=STAY, failed=True)
        event["solved"] = self.solved()
        if robot_id in self._unconfirmed:  # back where it was: on its goal there, that counts
            self._unconfirmed.discard(robot_id)
            self._arrive_settled(robot_id)
        self.hold(robot_id, RobotStatus.STALLED, reason)

    def _check_safety(self, before: Sequence[Cell]) -> None:
        # GridWorld's sequential rule guarantees both; a broken guarantee must stop the fleet, not move it.
        after = [self.robots[rid].cell for rid in self._ids]
        if len(set(after)) != len(after):
            raise RuntimeError(f"step {self.step}: two robots share a cell")
        where_before = {c: i for i, c in enumerate(before)}
        for i, c in enumerate(after):
            j = where_before.get(c)
            if j is not None and j != i and after[j] == before[i]:
                raise RuntimeError(f"step {self.step}: robots {self._ids[i]} and {self._ids[j]} swapped")

    # --- reading out -------------------------------------------------------------------
    def solved(self) -> bool:
        """Every robot on its goal (a fleet with no robots is not solved: it has nothing to do yet)."""
        return bool(self.robots) and all(r.cell == r.goal for r in self.robots.values())

    def state(self) -> list[Robot]:
        """The robots in the fleet state of the current step (not those joining with the next), in the
        order they joined."""
        return [self.robots[rid] for rid in self._ids if self.robots[rid].since_step <= self.step]

    def log_process_event(self, record: dict) -> None:
        """A process of the scene that exited or came back (fleet_bringup's supervision), for the event log at
        the current step: ``{"event": "process", "step", **record}``; nothing in the fleet changes."""
        self._events.append({"event": "process", "step": self.step, **record})

    def pop_events(self) -> list[dict]:
        """Events since the last call (start, step, add/remove/set_goal, rejected moves), oldest first."""
        events, self._events = self._events, []
        return events

    @staticmethod
    def _robot_record(r: Robot) -> dict:
        return {"robot_id": r.robot_id, "kind": r.kind.label, "cell": cell_dict(r.cell), "goal": cell_dict(r.goal)}

    def policy_step_share(self) -> float:
        """Fraction of robot-steps, until each robot's final arrival on its goal (until now for one off it),
        whose move came from its planner rather than the rescue (as :func:`primal.rescue.policy_step_share`;
        a missing move counts as nobody's)."""
        policy = total = 0
        for r in self.robots.values():
            p, t = r.at_arrival if r.cell == r.goal and r.at_arrival is not None else (r.policy_steps, r.decided_steps)
            policy, total = policy + p, total + t
        return policy / total if total else 1.0

    def silent_robots(self) -> list[dict]:
        """Robots whose move was missing in some step (their planner silent, dead or without a map), most
        missing first: how many steps, the first and last, and whether their planner never answered at all."""
        silent = [r for r in (self.robots[rid] for rid in self._ids) if r.missing_moves]
        return [
            {
                "robot_id": r.robot_id,
                "missing_moves": r.missing_moves,
                "first_missing_step": r.first_missing_step,
                "last_missing_step": r.last_missing_step,
                "never_answered": r.missing_moves == r.decided_steps,
            }
            for r in sorted(silent, key=lambda r: -r.missing_moves)
        ]

    def summary(self, **extra) -> dict:
        """The episode summary: solved, steps, the robots' final cells and goals, and counters."""
        robots = []
        for r in (self.robots[rid] for rid in self._ids):
            rec = self._robot_record(r)
            rec.update(
                status=r.status.label,
                on_goal=r.cell == r.goal,
                reached_goal_step=r.reached_goal_step,
                moves=r.moves,
                failed_moves=r.failed_moves,
                missing_moves=r.missing_moves,
                planner=r.planner,
            )
            if self.lifelong is not None:
                rec["goals_reached"] = r.goals_reached
            robots.append(rec)
        costs = [r["reached_goal_step"] for r in robots]
        solved = self.solved()
        out = {
            "solved": solved,
            "steps": self.step,
            "seed": self.seed,
            "step_resolution": self.step_resolution,
            "guidance": self.guidance if self.step_resolution == "shield" else "none",
            "on_goal": sum(r["on_goal"] for r in robots),
            "num_robots": len(robots),
            # MAPF costs, counting from step 0 even for robots that joined later.
            "makespan": max(costs, default=0) if solved else None,
            "sum_of_costs": sum(costs) if solved else None,
            "moves": sum(r["moves"] for r in robots),
            "failed_moves": sum(r["failed_moves"] for r in robots),
            "missing_moves": sum(r["missing_moves"] for r in robots),
            "rejected_moves": self.rejected_moves,
            "silent_robots": self.silent_robots(),
            "rescues": list(self.rescues),
            "rescue_timeouts": self.rescue_timeouts,
            "policy_step_share": self.policy_step_share(),
            "robots": robots,
        }
        if self.lifelong is not None:
            reached = sum(r["goals_reached"] for r in robots)
            out.update(
                goals_reached=reached,
                throughput=reached / self.step if self.step else 0.0,
                lifelong_steps=self.lifelong_steps,
            )
        out.update(extra)
        return out
