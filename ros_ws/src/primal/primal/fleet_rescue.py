"""The rescue planner of a fleet, ROS-free: stall detection, a LaCAM plan, its step-by-step execution.

:class:`FleetRescuer` is what ``primal_planner rescue_planner`` runs (the node
turns ``fleet/state`` into :meth:`FleetRescuer.on_state` calls and its output
into ``fleet/rescue`` and ``<robot_id>/move`` messages), the fleet analogue of
:mod:`primal.rescue`.

Stall.  For ``stall_steps`` fleet steps neither has the number of robots on
their goal exceeded its best, nor has the fleet's remaining distance (the sum
of true distances to the goals) reached a new low, since the fleet (its
robots or goals) last changed or the last rescue (:class:`primal.rescue.Progress`,
as ``primal solve --planner primal+rescue``); or the fleet is ``cap_margin``
steps from ``max_steps``.

Plan.  LaCAM (``rotations=False``) from the current state for every movable
robot (simulated, not lost or stale), robots on goal included so that they can
step aside; the others (physical robots, robots the fleet has no fresh
position of) are obstacles where they stand.  A plan found, the rescuer
*claims* its robots (a :class:`Claim`, sent on ``fleet/rescue``) and sends
nothing more until a fleet state shows every claimed robot with planner
``"rescue"``: the sim applies a claim to the next step it resolves, the
planners see the same state and stay silent for those robots, so only one
move per robot and step is ever sent.

Execution.  The sim executes a step's moves one by one in a random order, so
a move into the cell of a robot that leaves in the same step may fail.  Each
planned joint step is therefore executed in waves, one fleet step each: a
robot moves only into a cell that no robot occupies in the current state (a
follower waits one fleet step for its leader).  Every sent move then succeeds
whatever the order; the plan has no vertex conflicts, swaps or rotations, so
each wave moves at least one robot.  A fleet state where a claimed robot is
neither where the plan step started nor where it ends, a claimed robot left,
or another robot stands in a target cell, means the plan drifted from the
fleet: it is re-planned from that state.  When the plan's last step is
reached every claimed robot is handed back (an empty claim).

Silence.  The sim hands claimed robots back by itself when the rescuer says
nothing for ``rescue_timeout_s`` (it died or hangs; the sim node's
parameter, default :data:`DEFAULT_RESCUE_TIMEOUT_S`).  A rescuer that comes
back and finds robots it had commanded no longer under rescue drops its plan
and waits for the next stall.  A claim the sim has not applied after
:data:`CLAIM_RETRY_STATES` states was lost (a volatile message sent before the
sim matched, a lossy link): the robots kept moving under their planners, so the
rescuer plans again from where they are and claims again.

Lifelong runs (``lifelong``).  Every arrival hands its robot a next goal, so
the team as a whole rarely stops progressing while a few robots are locked:
a stall is some robot that has not come closer to its current goal than ever
before (since that goal was set) for ``stall_steps`` steps (``Progress`` mode
``agent``).  The plan takes
the robots to their current goals, made distinct (robots may share a goal, or
have one under a fixed robot: :func:`primal.lifelong.run.distinct_goals`),
and runs for at most ``stall_steps // 2`` fleet steps after the claim, then
hands back.  A claimed robot's goal that changes meanwhile (it arrived) is
re-planned from that state.  ``max_steps`` does not apply: the run has no end to finish by.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from .errors import InputError
from .fleet import RESCUE, RobotView
from .grid import STAY, Cell, action_between
from .lifelong.run import distinct_goals
from .planners import lacam
from .plans import pad_paths
from .rescue import DEFAULT_STALL_STEPS, Progress

DEFAULT_CAP_MARGIN = 32
DEFAULT_TIME_LIMIT_S = 5.0
# Above the time limit: a re-plan is silent for up to that long, and must not pass for a dead rescuer.
DEFAULT_RESCUE_TIMEOUT_S = 2 * DEFAULT_TIME_LIMIT_S
# The sim applies a claim with the next step, so the state after it shows it; a few more states of
# slack for a claim that reached the sim just after it resolved a step (a duplicate claim is harmless).
CLAIM_RETRY_STATES = 4


@dataclass(frozen=True)
class Claim:
    """Robots the rescue commands from the next resolved step on (empty: all handed back)."""

    step: int
    robot_ids: tuple[str, ...]
    reason: str  # "stall", "step_cap", "replan" or "done"
    planned_steps: int = 0
    runtime_s: float = 0.0


@dataclass
class Output:
    claim: Claim | None = None
    moves: dict[str, int] = field(default_factory=dict)  # robot id -> action for step + 1
    failed: str | None = None  # a plan that was not found: why (for the log)


class FleetRescuer:
    def __init__(
        self,
        grid: np.ndarray,
        stall_steps: int = DEFAULT_STALL_STEPS,
        max_steps: int = 0,
        cap_margin: int = DEFAULT_CAP_MARGIN,
        time_limit: float = DEFAULT_TIME_LIMIT_S,
        seed: int = 0,
        lifelong: bool = False,
    ):
        if stall_steps < 1:
            raise InputError("stall_steps", f"must be at least 1, got {stall_steps}")
        if max_steps < 0 or cap_margin < 0:
            raise InputError("max_steps", "max_steps and cap_margin must be >= 0")
        self.grid = np.asarray(grid, dtype=bool)
        self.stall_steps = stall_steps
        self.max_steps = max_steps
        self.cap_margin = cap_margin
        self.time_limit = time_limit
        self.seed = seed
        self.lifelong = lifelong
        self.horizon = max(1, stall_steps // 2) if lifelong else 0  # fleet steps a lifelong rescue lasts
        self._deadline = 0  # the state at which a lifelong rescue hands back
        self._goals: dict[str, Cell] = {}  # lifelong: each robot's goal in the last state (arrivals change it)
        self._planned_goals: tuple[Cell, ...] = ()  # the claimed robots' goals when planned
        self.claimed: tuple[str, ...] = ()  # the robots of the current plan
        self.plan: list[list[Cell]] = []  # per claimed robot, padded; plan[i][0] its cell when planned
        self.t = 0  # the last plan configuration every claimed robot reached
        self.applied = False  # a fleet state showed every claimed robot under rescue
        self._claimed_at = 0  # the state of the last claim
        self._fleet_key: object = None  # the fleet as progress is measured for (see _key)
        self._progress = Progress(self.grid, stall_steps, mode="agent" if lifelong else "team")
        self._failed_at: int | None = None  # the state of the last plan not found
        self.plans = 0

    @property
    def active(self) -> bool:
        return bool(self.claimed)

    def on_state(self, step: int, robots: Sequence[RobotView]) -> Output:
        """What to send after the fleet state of ``step``: a claim, moves for ``step + 1``, or nothing."""
        if self.active:
            return self._execute(step, robots)
        cells, goals = [r.cell for r in robots], [r.goal for r in robots]
        key = self._key(robots)
        if key != self._fleet_key:
            self._fleet_key = key
            self._progress.restart(step, cells, goals)
        elif self.lifelong:  # an arrival's robot is measured afresh towards its next goal
            changed = [i for i, r in enumerate(robots) if self._goals.get(r.robot_id) != r.goal]
            self._progress.restart_agents(step, changed, cells, goals)
        self._goals = {r.robot_id: r.goal for r in robots}
        stalled = self._progress.stalled(step, cells, goals)
        if not robots or cells == goals:
            return Output()
        capped = self.max_steps and not self.lifelong and step >= self.max_steps - self.cap_margin
        retry = self._failed_at is None or step - self._failed_at >= self.stall_steps
        if retry and (capped or stalled):
            out = self._plan(step, robots, "step_cap" if capped else "stall")
            if out.claim is None:
                self._failed_at = step  # try again after another stall_steps
            else:
                self._deadline = step + 1 + self.horizon  # the claim applies with step + 1
            return out
        return Output()

    def _key(self, robots: Sequence[RobotView]) -> object:
        # One-shot: a goal change makes a new problem.  Lifelong: goals change with every arrival, so only the
        # robots (in state order, as Progress counts them per robot) are the fleet.
        if self.lifelong:
            return tuple(r.robot_id for r in robots)
        return frozenset((r.robot_id, r.goal) for r in robots)

    def _plan(self, step: int, robots: Sequence[RobotView], reason: str) -> Output:
        movers = [r for r in robots if r.movable]
        grid = self.grid.copy()
        for r in robots:
            if not r.movable:
                grid[r.cell[1], r.cell[0]] = True
        if not movers:
            return Output(failed="no movable robot")
        goals = [r.goal for r in movers]
        if self.lifelong:
            # Shared goals, or a goal under a fixed robot (which keeps it, standing on it): LaCAM needs them
            # distinct and free.
            fixed = [r for r in robots if not r.movable]
            cells = [r.cell for r in fixed] + [r.cell for r in movers]
            goals = distinct_goals(self.grid, cells, [r.cell for r in fixed] + goals)[len(fixed) :]
        try:
            res = lacam.plan(
                grid,
                [r.cell for r in movers],
                goals,
                time_limit=self.time_limit,
                seed=self.seed + self.plans,
                rotations=False,
            )
        except InputError as e:  # a goal under a fixed robot
            return Output(failed=str(e))
        self.plans += 1
        if not res.solved:
            return Output(failed=f"LaCAM: {res.reason} after {res.runtime_s:.3f} s")
        if all(len(p) == 1 for p in res.paths):
            return Output(failed="every movable robot is on its goal (the others are fixed)")
        self.claimed = tuple(r.robot_id for r in movers)
        self._planned_goals = tuple(r.goal for r in movers)
        self.plan = pad_paths(res.paths)
        self.t = 0
        self.applied = False
        self._claimed_at = step
        length = len(self.plan[0]) - 1
        return Output(claim=Claim(step, self.claimed, reason, length, res.runtime_s))

    def _hand_back(self, step: int, robots: Sequence[RobotView], reason: str = "done") -> Output:
        # Lifelong: the robots under rescue in this state take only rescue moves for the next step too (the sim
        # applies the hand-back with it): they stay then, rather than that step waiting out its timeout.
        mine = set(self.claimed) if self.lifelong else set()
        stay = {r.robot_id: STAY for r in robots if r.planner == RESCUE and r.robot_id in mine}
        self.claimed, self.plan, self.t, self.applied = (), [], 0, False
        self._failed_at = step if reason == "failed" else None
        self._fleet_key = self._key(robots)
        self._goals = {r.robot_id: r.goal for r in robots}
        self._progress.restart(step, [r.cell for r in robots], [r.goal for r in robots])
        return Output(claim=Claim(step, (), reason), moves=stay)

    def _execute(self, step: int, robots: Sequence[RobotView]) -> Output:
        by_id = {r.robot_id: r for r in robots}
        if any(rid not in by_id for rid in self.claimed):
            return self._replan(step, robots)
        if any(by_id[rid].planner != RESCUE for rid in self.claimed):
            if self.applied:  # the sim took them back (see Silence): the plan is void
                self._hand_back(step, robots, "taken_back")
                return Output(failed="the sim handed the robots back (rescue_timeout_s): plan dropped")
            if step - self._claimed_at >= CLAIM_RETRY_STATES:
                return self._replan(step, robots)  # the claim was lost
            return Output()  # the claim is not applied yet: the planners still command them
        self.applied = True
        if self.horizon and step >= self._deadline:
            return self._hand_back(step, robots)
        if any(by_id[rid].goal != g for rid, g in zip(self.claimed, self._planned_goals)):
            return self._replan(step, robots)  # an arrival: its robot heads for its next goal
        here = [by_id[rid].cell for rid in self.claimed]
        last = len(self.plan[0]) - 1
        while self.t < last and all(c == p[self.t + 1] for c, p in zip(here, self.plan)):
            self.t += 1
        if self.t == last:
            if all(c == p[last] for c, p in zip(here, self.plan)):
                return self._hand_back(step, robots)
            return self._replan(step, robots)
        targets = [p[self.t + 1] for p in self.plan]
        if any(c != p[self.t] and c != g for c, p, g in zip(here, self.plan, targets)):
            return self._replan(step, robots)
        mine = set(self.claimed)
        others = {r.cell for r in robots if r.robot_id not in mine}
        if any(g in others for g in targets):
            return self._replan(step, robots)
        occupied = {r.cell for r in robots}
        moves = {}
        for rid, c, g in zip(self.claimed, here, targets):
            moves[rid] = action_between(c, g) if c != g and g not in occupied else STAY
        return Output(moves=moves)

    def _replan(self, step: int, robots: Sequence[RobotView]) -> Output:
        before = self.claimed
        self.claimed = ()
        out = self._plan(step, robots, "replan")
        if out.claim is None:
            failed = out.failed
            out = self._hand_back(step, robots, "failed")
            out.failed = failed
            return out
        if out.claim.robot_ids == before:
            # The same robots, already under rescue: the sim marks them so, and the new plan starts now.
            out.moves = self._execute(step, robots).moves
        return out
