"""The learned policy as a lifelong step planner, alone or with a complete planner taking a stalled team.

The policy decides every step exactly as in one-shot episodes
(:func:`primal.policy.rollout.policy_actions`): under the paper's rule, or
through the collision shield.  An agent handed a new goal starts from a zero
LSTM state, as a planner node does on a goal change: the state summarises the
way to a goal that is no longer the agent's.

The rescue.  With ``stall_steps``, a team where some agent has been off its
goal for that many steps without coming closer to it than ever before (since
its goal was set, :class:`primal.rescue.Progress` in its ``agent`` mode) is
handed to LaCAM's rolling-horizon plan (:class:`~primal.lifelong.run.WindowPlanner`)
for ``stall_steps // 2`` steps, then back to the policy, with every agent's
LSTM state reset (the planned steps were not the policy's).  With congestion
guidance the rescue plans on the guidance's tables, the ones the shield ranks
by, so a rescue does not send the team back into the jams the guidance routes
round.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..grid import Cell
from ..guidance import CongestionGuidance
from ..policy.rollout import PolicyRunner, policy_actions
from ..rescue import Progress
from ..shield import StepShield
from ..world import GridWorld
from .run import WindowPlanner, follow_goals


class PolicyPlanner:
    """The policy's step for every agent: under the paper's rule, or through the shield (``shield_patience``),
    which ranks by the ``guidance``'s distances where one is given."""

    def __init__(
        self,
        runner: PolicyRunner,
        grid: np.ndarray,
        goals: Sequence[Cell],
        shield_patience: int | None = None,
        seed: int = 0,
        guidance: CongestionGuidance | None = None,
    ):
        self.runner = runner
        self.builder = runner.observation_builder(np.asarray(grid, dtype=bool))
        self.keys = list(range(len(goals)))
        self.shield = (
            None
            if shield_patience is None
            else StepShield(grid, goals, seed=seed, patience=shield_patience, guidance=guidance)
        )
        runner.reset()

    def step(self, world: GridWorld) -> tuple[np.ndarray, Sequence[int] | None]:
        return policy_actions(self.runner, self.builder, world, self.keys, world.t, self.shield)

    def after_step(self, world: GridWorld, arrived: np.ndarray) -> None:
        if self.shield is not None:
            follow_goals(self.shield, world, arrived)
        self.runner.reset(arrived.tolist())


class RescuedPlanner:
    """The policy, and LaCAM's rolling-horizon plan for a stalled team (see the module text)."""

    def __init__(self, policy: PolicyPlanner, rescue: WindowPlanner, grid: np.ndarray, stall_steps: int):
        if stall_steps < 2:
            raise ValueError(f"stall_steps must be at least 2, got {stall_steps}")
        self.policy, self.rescue = policy, rescue
        self.stall_steps = stall_steps
        self.progress = Progress(grid, stall_steps, mode="agent")
        self._rescue_left = 0
        self.policy_steps = self.rescues = 0
        self._started = self._planned = False

    def step(self, world: GridWorld) -> tuple[np.ndarray, Sequence[int] | None]:
        if not self._started:
            self.progress.restart(world.t, _cells(world.positions), _cells(world.goals))
            self._started = True
        self._planned = self._rescue_left > 0
        if self._planned:
            self._rescue_left -= 1
            return self.rescue.step(world)
        self.policy_steps += 1
        return self.policy.step(world)

    def after_step(self, world: GridWorld, arrived: np.ndarray) -> None:
        self.policy.after_step(world, arrived)
        self.rescue.after_step(world, arrived)
        cells, goals = _cells(world.positions), _cells(world.goals)
        if self._planned:
            if not self._rescue_left:  # back to the policy, measured afresh
                self.policy.runner.reset()
                self.progress.restart(world.t, cells, goals)
            return
        self.progress.restart_agents(world.t, arrived.tolist(), cells, goals)
        if self.progress.stalled(world.t, cells, goals):
            self.rescues += 1
            self._rescue_left = self.stall_steps // 2
            self.rescue.restart()


def _cells(a: np.ndarray) -> list[Cell]:
    return [(int(x), int(y)) for x, y in a]
