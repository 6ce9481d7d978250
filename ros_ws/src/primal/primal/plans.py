"""Multi-agent plans: costs, padding and the validator every planner is checked with.

A plan is one path per agent, a list of world-frame cells with timestep 0 at
the start.  A path that ends early means the agent waits on its last cell.
The standard MAPF cost of an agent is the timestep at which it reaches its
goal and stays there for good.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .grid import Cell, as_cell, is_free, manhattan

Path = list[Cell]


class PlanError(ValueError):
    """A plan that breaks the MAPF rules; the message says where and how."""


def agent_cost(path: Sequence[Cell], goal: Cell) -> int:
    """Timestep from which the agent stays on ``goal`` (len-1 if it never leaves it)."""
    t = len(path) - 1
    while t > 0 and tuple(path[t - 1]) == tuple(goal):
        t -= 1
    return t


def sum_of_costs(paths: Sequence[Sequence[Cell]], goals: Sequence[Cell]) -> int:
    return sum(agent_cost(p, g) for p, g in zip(paths, goals))


def makespan(paths: Sequence[Sequence[Cell]], goals: Sequence[Cell]) -> int:
    return max((agent_cost(p, g) for p, g in zip(paths, goals)), default=0)


def pad_paths(paths: Sequence[Sequence[Cell]], length: int | None = None) -> list[Path]:
    """Paths extended by waiting on their last cell to a common length."""
    length = max((len(p) for p in paths), default=0) if length is None else length
    return [[as_cell(c) for c in p] + [as_cell(p[-1])] * (length - len(p)) for p in paths]


def trim_paths(paths: Sequence[Sequence[Cell]], goals: Sequence[Cell]) -> list[Path]:
    """Paths cut right after each agent reaches its goal for good."""
    return [[as_cell(c) for c in p[: agent_cost(p, g) + 1]] for p, g in zip(paths, goals)]


def validate_plan(
    grid: np.ndarray,
    starts: Sequence[Cell],
    goals: Sequence[Cell],
    paths: Sequence[Sequence[Cell]],
) -> None:
    """Raise :class:`PlanError` unless ``paths`` solve the instance: :func:`validate_moves`, and every path
    ending on its agent's goal."""
    if len(paths) != len(starts) or len(goals) != len(starts):
        raise PlanError(f"{len(paths)} paths for {len(starts)} agents")
    for i, p in enumerate(paths):
        if p and tuple(p[-1]) != tuple(goals[i]):
            raise PlanError(f"agent {i}: path ends at {tuple(p[-1])}, goal is {tuple(goals[i])}")
    validate_moves(grid, starts, paths)


def validate_moves(grid: np.ndarray, starts: Sequence[Cell], paths: Sequence[Sequence[Cell]]) -> None:
    """Raise :class:`PlanError` unless ``paths`` obey the MAPF rules, wherever they end (a lifelong run's).

    Checks: one non-empty path per agent, starting on its start; every cell
    free and on the map; every step a 4-neighbour move or a wait; no two
    agents on one cell at one time (vertex conflict) and no two agents
    swapping cells in one step (edge conflict).
    """
    if len(paths) != len(starts):
        raise PlanError(f"{len(paths)} paths for {len(starts)} agents")
    for i, p in enumerate(paths):
        if not p:
            raise PlanError(f"agent {i}: empty path")
        if tuple(p[0]) != tuple(starts[i]):
            raise PlanError(f"agent {i}: path starts at {tuple(p[0])}, start is {tuple(starts[i])}")
        for t, c in enumerate(p):
            if not is_free(grid, as_cell(c)):
                raise PlanError(f"agent {i} at t={t}: cell {tuple(c)} is an obstacle or off the map")
            if t and manhattan(as_cell(p[t - 1]), as_cell(c)) > 1:
                raise PlanError(f"agent {i} at t={t}: jump from {tuple(p[t - 1])} to {tuple(c)}")
    padded = pad_paths(paths)
    for t in range(len(padded[0]) if padded else 0):
        seen: dict[Cell, int] = {}
        for i, p in enumerate(padded):
            c = p[t]
            if c in seen:
                raise PlanError(f"vertex conflict at t={t}: agents {seen[c]} and {i} on {c}")
            seen[c] = i
        if t:
            before = {p[t - 1]: i for i, p in enumerate(padded)}
            for i, p in enumerate(padded):
                j = before.get(p[t])
                if j is not None and j != i and padded[j][t] == p[t - 1]:
                    raise PlanError(
                        f"swap conflict at t={t}: agents {min(i, j)} and {max(i, j)} between {p[t - 1]} and {p[t]}"
                    )
