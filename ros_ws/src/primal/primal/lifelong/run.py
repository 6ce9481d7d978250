"""Lifelong runs: every arrival hands the agent its next goal, for a fixed number of steps.

The rule is POGEMA's, so throughputs compare.  For t = 1..T, an agent that
stands on its current goal after step t has reached it: that counts one goal,
and its next goal applies from step t on (the planner's decision for step
t + 1 already sees it).  Step 0 never counts, so an agent that starts on its
goal counts it at step 1 if it is still there.  A goal equal to the one before
counts again the next step.  Throughput = goals reached by the team / T.

The world is PRIMAL's gridworld (:class:`primal.world.GridWorld`): a step
planner returns each agent's action and, for a conflict-free joint move, the
leader-first order it executes in; without an order the paper's rule applies
(random order, a move into an occupied cell fails).  Step planners:

* :class:`ShieldPlanner`, plain PIBT (the collision shield ranking by true
  distance): lifelong by nature, the heuristic baseline;
* :class:`WindowPlanner`, RHCR's rolling horizon, the centralized
  references: LaCAM's complete plan to the current goals, or windowed
  MAPF-LNS's plan of the next steps (:mod:`primal.planners.window_lns`),
  followed ``window`` steps, then replanned;
* the learned policy, under the paper's rule or through the shield, with or
  without a complete planner taking over a stalled team
  (:mod:`primal.lifelong.policy`).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from ..grid import Cell
from ..guidance import CongestionGuidance
from ..planners import lacam, window_lns
from ..planners.astar import INF, distance_cache
from ..plans import pad_paths
from ..shield import StepShield
from ..world import GridWorld
from .tasks import GoalSource

WINDOW_SEARCHES = ("lacam", "lns")  # what fills a window: LaCAM's complete plan, or windowed MAPF-LNS
# Steps of each plan followed.  LaCAM's: replanned from scratch every step, its first plans undo each other and the
# team livelocks (24 agents in a 13x13 maze, 200 steps: 9 goals at 1, 30 at 4, 77 at 16; plain PIBT 118).  The
# LNS plans a horizon of four windows, so a short window keeps it close to the goals handed out meanwhile.
DEFAULT_WINDOWS = {"lacam": 16, "lns": 4}
LNS_HORIZON_WINDOWS = 4  # steps an LNS plan looks ahead, in windows followed
LNS_SHARE = 0.5  # of the step's time limit, an LNS plan's (with a proposal's); the step's own work comes on top


class StepPlanner(Protocol):
    """Decides one lifelong step for the whole team."""

    def step(self, world: GridWorld) -> tuple[np.ndarray, Sequence[int] | None]:
        """Actions (int (n,)) for the world's state, and the order to execute them in (None: random)."""
        ...

    def after_step(self, world: GridWorld, arrived: np.ndarray) -> None:
        """The step was executed; ``arrived`` (agent indices) reached their goal and ``world.goals`` already
        holds their next one."""
        ...


class ShieldPlanner:
    """Plain PIBT through the collision shield (true-distance ranking, swap technique, no rotations), or with
    ``guidance`` ranking by its congestion-weighted distances."""

    def __init__(
        self, grid: np.ndarray, goals: Sequence[Cell], seed: int = 0, guidance: CongestionGuidance | None = None
    ):
        self.shield = StepShield(grid, goals, seed=seed, patience=0, guidance=guidance)

    def step(self, world: GridWorld) -> tuple[np.ndarray, Sequence[int] | None]:
        resolved = self.shield.resolve(world.positions, None)
        assert resolved is not None, "no planned moves, so the shield always resolves"
        return resolved

    def after_step(self, world: GridWorld, arrived: np.ndarray) -> None:
        follow_goals(self.shield, world, arrived)


def follow_goals(shield: StepShield, world: GridWorld, arrived: np.ndarray) -> None:
    """Count the executed step in ``shield`` (on the goals it was decided for), then give it the new goals."""
    shield.advance(world.positions, world.t)
    if len(arrived):
        shield.set_goals(world.goals)


class WindowPlanner:
    """A plan from the current cells, followed for ``window`` steps, then replanned (RHCR's rolling horizon): by
    ``search`` LaCAM's complete plan to the current goals, or windowed MAPF-LNS's plan of ``LNS_HORIZON_WINDOWS``
    windows improved for ``LNS_SHARE`` of ``time_limit``.  An agent that arrives in between leaves the plan:
    plain PIBT moves it towards its next goal around the planned agents, whose moves are fixed (the shield's
    planned moves).  A step the shield cannot fit round the plan is replanned at once; a LaCAM plan that fails
    in ``time_limit`` seconds (or has no solution) leaves the step to plain PIBT.  With ``guidance`` LaCAM and
    PIBT (the LNS's first plan too) rank by its congestion-weighted distances."""

    def __init__(
        self,
        grid: np.ndarray,
        goals: Sequence[Cell],
        window: int | None = None,
        time_limit: float = 1.0,
        seed=0,
        guidance: CongestionGuidance | None = None,
        search: str = "lacam",
        proposer: Callable[[GridWorld, int], list[list[Cell]]] | None = None,
    ):
        if search not in WINDOW_SEARCHES:
            raise ValueError(f"search must be one of {', '.join(WINDOW_SEARCHES)}, got {search!r}")
        window = DEFAULT_WINDOWS[search] if window is None else window
        if window < 1:
            raise ValueError(f"window must be at least 1, got {window}")
        self.window, self.time_limit, self.seed = window, time_limit, seed
        self.search = search
        self.guidance = guidance
        self.proposer = proposer
        self.fallback = ShieldPlanner(grid, goals, seed, guidance)
        self._plan: list[list[Cell]] = []  # configurations, the first one the cells the plan starts from
        self._proposed: list[list[Cell]] = []  # the proposer's configurations the plan began from
        self._goals = np.zeros((0, 2), dtype=np.int64)  # the goals it was planned for
        self._at = 0
        self.plans = self.fallbacks = 0
        # Agent-steps executed, and those that made the proposer's move (a learned policy's share).
        self.agent_steps = self.proposed_kept = 0

    def restart(self) -> None:
        """Plan afresh at the next step (the team was moved by someone else meanwhile)."""
        self._plan, self._at = [], 0

    def _replan(self, world: GridWorld) -> None:
        here = [(int(x), int(y)) for x, y in world.positions]
        goals = [(int(x), int(y)) for x, y in world.goals]
        seed = self.seed + self.plans
        if self.search == "lns":
            t0 = time.perf_counter()
            self._proposed = [] if self.proposer is None else self.proposer(world, self.window)
            # The proposal, PIBT's rest of the window and the search share LNS_SHARE of the step's limit.
            left = LNS_SHARE * self.time_limit - (time.perf_counter() - t0)
            # The window's steps after the ones followed are planned too, so those end where the rest can go on.
            window = window_lns.plan(
                world.grid,
                here,
                goals,
                time_limit=max(left, LNS_SHARE * self.time_limit / 10),
                horizon=LNS_HORIZON_WINDOWS * self.window,
                seed=seed,
                tables=self.guidance,
                priorities=self.fallback.shield.priorities(),
                initial=self._proposed or None,
            )
            self._plan = window.configs
        else:
            res = lacam.plan(
                world.grid,
                here,
                distinct_goals(world.grid, here, goals),
                time_limit=self.time_limit,
                seed=seed,
                rotations=False,
                tables=self.guidance,
            )
            self._plan = [list(c) for c in zip(*pad_paths(res.paths))] if res.solved else []
        self.plans += 1
        self._at = 0
        self._goals = world.goals.copy()

    def _planned_step(self, world: GridWorld) -> tuple[np.ndarray, Sequence[int]] | None:
        after = self._plan[self._at + 1]
        on_plan = np.flatnonzero(np.all(self._goals == world.goals, axis=1)).tolist()
        return self.fallback.shield.resolve(world.positions, None, planned={i: after[i] for i in on_plan})

    def step(self, world: GridWorld) -> tuple[np.ndarray, Sequence[int] | None]:
        if self._at % self.window == 0 or self._at + 1 >= len(self._plan):
            self._replan(world)
        resolved = self._planned_step(world) if self._at + 1 < len(self._plan) else None
        if resolved is None and self._at:  # the plan no longer fits the team: plan again from here
            self._replan(world)
            resolved = self._planned_step(world) if self._at + 1 < len(self._plan) else None
        self.agent_steps += world.num_agents
        if resolved is None:  # no plan, or every agent on its goal
            self.fallbacks += not self._plan
            return self.fallback.step(world)
        self._at += 1
        if self._at < len(self._proposed):
            on_plan = np.all(self._goals == world.goals, axis=1)
            planned = np.asarray(self._plan[self._at]) == np.asarray(self._proposed[self._at])
            self.proposed_kept += int((on_plan & planned.all(axis=1)).sum())
        return resolved

    def after_step(self, world: GridWorld, arrived: np.ndarray) -> None:
        self.fallback.after_step(world, arrived)


def distinct_goals(grid: np.ndarray, cells: Sequence[Cell], goals: Sequence[Cell]) -> list[Cell]:
    """Goals for a complete planner, which needs them distinct: where agents share a goal, the one nearest to it
    keeps it and each other one heads for the nearest cell to it that no agent has as its goal yet."""
    cache = distance_cache(grid)
    wanted: dict[Cell, list[int]] = {}
    for i, (x, y) in enumerate(goals):
        wanted.setdefault((int(x), int(y)), []).append(i)
    out: list[Cell] = [(int(x), int(y)) for x, y in goals]
    taken = set(out)
    for goal, agents in wanted.items():
        if len(agents) < 2:
            continue
        d = cache.dist(cache.index(goal))
        agents.sort(key=lambda i: d[cache.index(cells[i])])
        around = sorted((v for v in range(cache.size) if d[v] < INF), key=d.__getitem__)
        spare = (cache.cell(v) for v in around if cache.cell(v) not in taken)
        for i in agents[1:]:
            out[i] = next(spare)
            taken.add(out[i])
    return out


@dataclass
class LifelongResult:
    steps: int
    goals_reached: list[int]  # per agent
    paths: list[list[Cell]]  # per agent, timestep 0 the start, length steps + 1 (world frame)
    runtime_s: float
    step_times_s: list[float]
    goals: list[Cell] = field(default_factory=list)  # each agent's goal after the last step
    arrivals: list[tuple[int, int]] = field(default_factory=list)  # (step, agent) in order
    setup_s: float = 0.0  # the first goals' distance tables and the planner, before step 1

    @property
    def throughput(self) -> float:
        return sum(self.goals_reached) / self.steps if self.steps else 0.0

    def step_time_ms(self) -> dict[str, float]:
        t = np.asarray(self.step_times_s, dtype=np.float64) * 1e3
        if not len(t):
            return {"median": 0.0, "p95": 0.0, "max": 0.0}
        return {"median": float(np.median(t)), "p95": float(np.percentile(t, 95)), "max": float(t.max())}


def run_lifelong(
    grid: np.ndarray,
    starts: Sequence[Cell],
    goals: GoalSource,
    steps: int,
    planner_factory: Callable[[Sequence[Cell]], StepPlanner],
    seed: int = 0,
    on_step: Callable[[int, GridWorld], None] | None = None,
) -> LifelongResult:
    """Run ``steps`` lifelong steps; ``planner_factory(first_goals)`` makes the step planner.  ``seed`` drives
    the world's random execution order (used only by planners that give no order); ``on_step(t, world)``
    (a progress bar, say) is called after each step."""
    if steps < 1:
        raise ValueError(f"steps must be at least 1, got {steps}")
    t_setup = time.perf_counter()
    first = goals.first_goals()
    world = GridWorld(grid, starts, first, rng=np.random.default_rng(seed))
    # The first goals' tables before the clock starts (a fleet computes them as it loads its errands);
    # later goals' are computed in the steps that hand them out.
    cache = distance_cache(world.grid)
    cache.tables.tables(sorted({cache.index(g) for g in first}))
    planner = planner_factory(first)
    setup_s = time.perf_counter() - t_setup
    reached = [0] * world.num_agents
    paths = [[(int(x), int(y))] for x, y in world.positions]
    arrivals: list[tuple[int, int]] = []
    times: list[float] = []
    t0 = time.perf_counter()
    for t in range(1, steps + 1):
        ts = time.perf_counter()
        actions, order = planner.step(world)
        world.step(actions, order=order)
        arrived = hand_out_goals(world, goals)
        for i in arrived.tolist():
            reached[i] += 1
            arrivals.append((t, i))
        planner.after_step(world, arrived)
        times.append(time.perf_counter() - ts)
        for path, (x, y) in zip(paths, world.positions):
            path.append((int(x), int(y)))
        if on_step is not None:
            on_step(t, world)
    final_goals = [(int(x), int(y)) for x, y in world.goals]
    return LifelongResult(steps, reached, paths, time.perf_counter() - t0, times, final_goals, arrivals, setup_s)


def hand_out_goals(world: GridWorld, goals: GoalSource) -> np.ndarray:
    """After a step: the agents standing on their goal have reached it (indices); each takes its next goal
    from ``goals`` in ``world.goals``, so the next decision already sees it."""
    arrived = np.flatnonzero(world.on_goal())
    for i in arrived.tolist():
        here = (int(world.positions[i, 0]), int(world.positions[i, 1]))
        world.goals[i] = goals.next_goal(i, here)
    return arrived


def count_arrivals(paths: Sequence[Sequence[Cell]], goals: GoalSource) -> list[int]:
    """Goals reached per agent by ``paths`` under the lifelong rule, replayed with a fresh goal source (the
    check a run's own count must agree with)."""
    current = goals.first_goals()
    reached = [0] * len(paths)
    for i, path in enumerate(paths):
        for cell in path[1:]:
            cell = (int(cell[0]), int(cell[1]))
            if cell == tuple(current[i]):
                reached[i] += 1
                current[i] = goals.next_goal(i, cell)
    return reached
