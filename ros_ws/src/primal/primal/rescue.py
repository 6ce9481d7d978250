"""PRIMAL first, a complete planner for the laggards (the paper's Section V-A suggestion).

The learned policy runs in the test-mode world, exactly as
:func:`primal.policy.rollout.run_episode` runs it (same
:class:`~primal.policy.rollout.Episode` loop).  When the team stalls (for
``stall_steps`` steps neither has the number of agents on their goal exceeded
its best since the start or the last rescue, nor has the team's remaining
distance, the sum of the agents' true distances to their goals, reached a new
low: :class:`Progress`) or the policy's step cap is reached,
LaCAM plans the rest of the problem from the current state, for all agents
(agents already on goal may have to step aside), and the plan is executed in
the same world, one joint step at a time.

Execution.  The world executes moves one agent after another, so a move into
the cell of an agent that is leaving succeeds only if that agent goes first.
Each planned step is executed in leader-first order (a topological order of
"enters the cell of"); LaCAM plans with ``rotations=False`` because a cycle of
such moves has no such order.  Every planned move then succeeds; a failure
would be a bug and raises.

Back to the policy.  A full plan ends with every agent on its goal, so by
default the first successful rescue finishes the episode.  With ``horizon``
only that many planned steps are executed and the policy takes over again;
its LSTM state is then reset: the state summarises the agent's own past
decisions and observations, which the planned steps skipped, while the zero
state is the one the policy was trained to start from.  A rescue whose plan
fails (timeout) executes nothing and keeps the state; the policy continues
and the next stall tries again.  No rescue after the cap: a failed plan there
ends the episode.

``policy_step_share`` is the fraction of agent-steps decided by the policy,
counting each agent's steps from timestep 0 until its final arrival on its
goal (its cost in :func:`primal.plans.agent_cost`; until the end of the
episode for an agent that never arrives).  It is 1.0 when no agent ever has
to move.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from .grid import Cell, action_between
from .planners import lacam
from .planners.astar import distance_cache
from .planners.pibt import leader_first_order
from .plans import agent_cost, pad_paths

if TYPE_CHECKING:
    from .policy.rollout import Episode, PolicyRunner

# Steps without progress that start a rescue: primal+rescue, the fleet's rescue planner and bench_rescue alike.
DEFAULT_STALL_STEPS = 32
# primal+shield+rescue's: through the shield a crowd never deadlocks for good, it circles, and 32 steps of that
# are a quarter of POGEMA's 128-step horizon: in its 64-agent mazes 8 steps solve 87.5% against 25%, the
# policy still deciding 99% of the steps (docs/crowds.md).
SHIELD_STALL_STEPS = 8
DEFAULT_RESCUE_TIME_LIMIT_S = 10.0


PROGRESS_MODES = ("team", "arrivals", "agent")


class Progress:
    """Whether a team still makes progress, by one of three rules (``mode``):

    * ``team`` (default): a new agent on its goal, or the team's remaining
      distance (the sum of true distances to the goals on the static map) at
      a new low;
    * ``arrivals``: a new agent on its goal.  It calls a lone agent on a long
      way a stall: in a 32x32 maze that rule handed half of every solved
      single-agent episode to the planner (``scripts/bench_rescue.py
      --planners primal+rescue,primal+rescue:arrivals``);
    * ``agent``: every agent off its goal has come closer to it than ever
      before (since the start or the last rescue) within the last
      ``stall_steps`` steps.  Two agents locked head-on in a corridor stall
      the team even while the others still move.
    """

    def __init__(self, grid: np.ndarray, stall_steps: int, mode: str = "team"):
        if mode not in PROGRESS_MODES:
            raise ValueError(f"progress mode must be one of {', '.join(PROGRESS_MODES)}, got {mode!r}")
        self.cache = distance_cache(grid) if mode != "arrivals" else None
        self.stall_steps = stall_steps
        self.mode = mode
        self.best = (0, 0)
        self.last = 0
        self._agent_best = np.zeros(0, dtype=np.int64)  # mode "agent": each agent's lowest distance ...
        self._agent_last = np.zeros(0, dtype=np.int64)  # ... and the step it reached it (or was on goal)
        self._dist: dict[int, list[int]] = {}  # the current goals' distance lists (a fleet's goals change)

    def _distances(self, cells: Sequence[Cell], goals: Sequence[Cell]) -> np.ndarray:
        cache = self.cache
        assert cache is not None, "mode 'arrivals' counts no distances"
        far = cache.size  # an unreachable goal counts once, as the longest way there is
        out = np.empty(len(cells), dtype=np.int64)
        for i, (c, g) in enumerate(zip(cells, goals)):
            v = cache.index(g)
            d = self._dist.get(v)
            if d is None:
                d = self._dist[v] = cache.dist(v, keep=False)
            out[i] = min(d[cache.index(c)], far)
        return out

    def _measure(self, cells: Sequence[Cell], goals: Sequence[Cell]) -> tuple[int, int]:
        on_goal = sum(tuple(c) == tuple(g) for c, g in zip(cells, goals))
        return on_goal, 0 if self.cache is None else int(self._distances(cells, goals).sum())

    def restart(self, step: int, cells: Sequence[Cell], goals: Sequence[Cell]) -> None:
        """Measure progress from here on (the start, a rescue, a changed fleet)."""
        if self.cache is not None:
            current = {self.cache.index(g) for g in goals}
            self._dist = {v: d for v, d in self._dist.items() if v in current}
        self.best, self.last = self._measure(cells, goals), step
        if self.mode == "agent":
            self._agent_best = self._distances(cells, goals)
            self._agent_last = np.full(len(cells), step, dtype=np.int64)

    def restart_agents(self, step: int, agents: Sequence[int], cells: Sequence[Cell], goals: Sequence[Cell]) -> None:
        """Mode ``agent``: measure ``agents`` afresh from ``step`` (their goals changed: a lifelong arrival)."""
        if self.mode != "agent" or not len(agents):
            return
        agents = list(agents)
        self._agent_best[agents] = self._distances([cells[i] for i in agents], [goals[i] for i in agents])
        self._agent_last[agents] = step

    def stalled(self, step: int, cells: Sequence[Cell], goals: Sequence[Cell]) -> bool:
        """Record the state of ``step``; True when there was no progress for ``stall_steps`` steps."""
        if self.mode == "agent":
            d = self._distances(cells, goals)
            better = (d < self._agent_best) | (d == 0)
            self._agent_best = np.minimum(self._agent_best, d)
            self._agent_last[better] = step
            return bool(((step - self._agent_last) >= self.stall_steps).any())
        on_goal, remaining = self._measure(cells, goals)
        if on_goal > self.best[0] or remaining < self.best[1]:
            self.best, self.last = (max(on_goal, self.best[0]), min(remaining, self.best[1])), step
        return step - self.last >= self.stall_steps


@dataclass
class RescueResult:
    solved: bool
    reason: str | None  # None, "max_steps", "timeout" or "no_solution" (the last rescue's verdict)
    steps: int
    paths: list[list[Cell]]
    runtime_s: float
    on_goal: int  # agents on their goal at the end
    policy_step_share: float
    policy_steps: int  # timesteps decided by the policy (the rest were planned)
    rescues: list[dict] = field(default_factory=list)  # {step, agents_off_goal, runtime_s, planned_steps, reason}


def run_with_rescue(
    runner: PolicyRunner,
    grid: np.ndarray,
    starts: Sequence[Cell],
    goals: Sequence[Cell],
    max_steps: int,
    seed: int | None = None,
    stall_steps: int = DEFAULT_STALL_STEPS,
    time_limit: float = DEFAULT_RESCUE_TIME_LIMIT_S,
    horizon: int | None = None,
    stall_rule: str = "team",
    shield_patience: int | None = None,
) -> RescueResult:
    """Run the policy and rescue it with LaCAM (see the module text).

    ``max_steps`` caps the policy's steps (a rescue's planned steps may go
    past it); ``time_limit`` bounds each LaCAM call; ``horizon`` limits the
    planned steps executed per rescue before the cap (None: the whole plan);
    ``stall_rule`` is the :class:`Progress` mode that decides what a stall is;
    with ``shield_patience`` the policy's steps go through the collision shield
    (:mod:`primal.shield`).
    """
    if stall_steps < 1:
        raise ValueError(f"stall_steps must be at least 1, got {stall_steps}")
    if horizon is not None and horizon < 1:
        raise ValueError(f"horizon must be at least 1, got {horizon}")
    from .policy.rollout import Episode  # torch; this module's constants stay importable without it

    t0 = time.perf_counter()
    shield = None
    if shield_patience is not None:
        from .shield import StepShield

        shield = StepShield(grid, goals, seed=0 if seed is None else seed, patience=shield_patience)
    episode = Episode(runner, grid, starts, goals, seed, shield)
    world = episode.world
    by_policy: list[bool] = []  # per timestep: decided by the policy
    rescues: list[dict] = []
    reason = None
    cells = lambda: [(int(x), int(y)) for x, y in world.positions]  # noqa: E731
    progress = Progress(world.grid, stall_steps, stall_rule)
    progress.restart(0, cells(), goals)
    stalled = False
    while not episode.solved:
        capped = episode.steps >= max_steps
        if capped or stalled:
            record = _rescue(
                episode, time_limit, None if capped else horizon, 0 if seed is None else seed + len(rescues)
            )
            rescues.append(record)
            executed = record["planned_steps"]
            by_policy.extend([False] * executed)
            if episode.solved:
                break
            if capped or record["reason"] == "no_solution":
                reason = record["reason"] or "max_steps"
                break
            if executed:
                runner.reset()
            progress.restart(episode.steps, cells(), goals)
            stalled = False
            continue
        episode.policy_step()
        by_policy.append(True)
        stalled = progress.stalled(episode.steps, cells(), goals)
    share = policy_step_share(episode.paths, goals, by_policy)
    return RescueResult(
        solved=episode.solved,
        reason=None if episode.solved else reason,
        steps=episode.steps,
        paths=episode.paths,
        runtime_s=time.perf_counter() - t0,
        on_goal=int(world.on_goal().sum()),
        policy_step_share=share,
        policy_steps=sum(by_policy),
        rescues=rescues,
    )


def _rescue(episode: Episode, time_limit: float, horizon: int | None, seed: int) -> dict:
    """Plan from the current state with LaCAM and execute (up to ``horizon`` steps of) the plan."""
    world = episode.world
    here = [(int(x), int(y)) for x, y in world.positions]
    goals = [(int(x), int(y)) for x, y in world.goals]
    off_goal = int((~world.on_goal()).sum())
    res = lacam.plan(world.grid, here, goals, time_limit=time_limit, seed=seed, rotations=False)
    record = {
        "step": episode.steps,
        "agents_off_goal": off_goal,
        "runtime_s": res.runtime_s,
        "planned_steps": 0,
        "reason": res.reason,
    }
    if not res.solved:
        return record
    plan = pad_paths(res.paths)
    length = len(plan[0]) - 1 if plan else 0
    if horizon is not None:
        length = min(length, horizon)
    for t in range(1, length + 1):
        before = [p[t - 1] for p in plan]
        after = [p[t] for p in plan]
        actions = [action_between(a, b) for a, b in zip(before, after)]
        order = leader_first_order(before, after)
        if order is None:
            raise RuntimeError(f"planned step {t} of the rescue at step {record['step']} rotates agents")
        result = episode.execute(actions, order=order)
        if result.failed.any() or any(tuple(map(int, p)) != c for p, c in zip(world.positions, after)):
            stuck = [int(i) for i in np.nonzero(result.failed)[0]]
            raise RuntimeError(f"planned step {t} of the rescue at step {record['step']} failed for agents {stuck}")
        record["planned_steps"] = t
    return record


def policy_step_share(paths: Sequence[Sequence[Cell]], goals: Sequence[Cell], by_policy: Sequence[bool]) -> float:
    """Fraction of agent-steps, until each agent's final arrival, that the policy decided."""
    decided = np.concatenate([[0], np.cumsum(np.asarray(by_policy, dtype=np.int64))])
    policy = total = 0
    for path, goal in zip(paths, goals):
        arrival = agent_cost(path, goal) if tuple(path[-1]) == tuple(goal) else len(path) - 1
        policy += int(decided[arrival])
        total += arrival
    return policy / total if total else 1.0
