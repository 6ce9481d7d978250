"""The learned policy as a lifelong step planner, alone or with windowed MAPF-LNS repairing its steps.

The policy decides every step exactly as in one-shot episodes
(:func:`primal.policy.rollout.policy_actions`): under the paper's rule, or
through the collision shield.  An agent handed a new goal starts from a zero
LSTM state, as a planner node does on a goal change: the state summarises the
way to a goal that is no longer the agent's.

The rescue repairs.  A lifelong team never finishes, and a few agents locked
in an aisle delay the rest while the team as a whole still moves, so a
rescue that waits for a stall comes late.  Instead, every ``window`` steps
the policy imagines the team's next ``window`` steps through its shield
(:meth:`PolicyPlanner.imagine`), and windowed MAPF-LNS
(:mod:`primal.planners.window_lns`) takes those as its first plan: it keeps
the policy's moves but where replanning a delayed agent and the agents in
its way costs the team less, and the repaired plan is followed
(:class:`RepairedPlanner`).  With congestion guidance the policy's shield
and the plan's PIBT rank by the guidance's tables.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..grid import Cell
from ..guidance import CongestionGuidance
from ..policy.rollout import PolicyRunner, policy_actions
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

    def imagine(self, world: GridWorld, steps: int) -> list[list[Cell]]:
        """The team's next ``steps`` configurations (the first one its cells now) as the policy would move it
        through its shield, every goal as it is now (an arrival's next goal is not known yet).  The shield's
        waiting times stay as they were and the guidance counts nothing; the LSTM states are those after the
        imagined steps, which a repair mostly executes as imagined."""
        shield = self.shield
        assert shield is not None, "the policy imagines steps through its shield"
        sim = GridWorld(world.grid, _cells(world.positions), _cells(world.goals))
        memory = shield.memory()
        configs = [_cells(sim.positions)]
        try:
            for k in range(steps):
                actions, order = policy_actions(self.runner, self.builder, sim, self.keys, world.t + k, shield)
                sim.step(actions, order=order)
                shield.advance(sim.positions, observe=False)
                configs.append(_cells(sim.positions))
        finally:
            shield.recall(memory)
        return configs


class RepairedPlanner:
    """The policy's next ``window`` steps, imagined through its shield, then repaired by windowed MAPF-LNS
    (:class:`~primal.lifelong.run.WindowPlanner` with the policy as proposer): the LNS keeps the policy's moves
    but where replanning a delayed agent and those in its way costs the team less, and the plan is followed
    for ``window`` steps.  ``proposed_share`` is the share of agent-steps that made the policy's move."""

    def __init__(self, policy: PolicyPlanner, rescue: WindowPlanner):
        if rescue.search != "lns":
            raise ValueError(f"the repair is the LNS's, not {rescue.search!r}'s")
        self.policy, self.rescue = policy, rescue
        rescue.proposer = policy.imagine

    @property
    def proposed_share(self) -> float:
        r = self.rescue
        return r.proposed_kept / r.agent_steps if r.agent_steps else 1.0

    def step(self, world: GridWorld) -> tuple[np.ndarray, Sequence[int] | None]:
        return self.rescue.step(world)

    def after_step(self, world: GridWorld, arrived: np.ndarray) -> None:
        self.policy.after_step(world, arrived)
        self.rescue.after_step(world, arrived)


def _cells(a: np.ndarray) -> list[Cell]:
    return [(int(x), int(y)) for x, y in a]
