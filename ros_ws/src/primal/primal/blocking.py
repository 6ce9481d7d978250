"""The blocking label (paper Section IV-A1).

Agent ``i``, resting on its goal, blocks agent ``j`` when removing ``i`` from
the world makes ``j``'s A* path to its goal feasible, or shorter by more than
``margin`` (10, the size of the field of view) steps.  ``j``'s path treats
every other agent's current cell as an obstacle.

Only a path through ``i``'s cell can get shorter when ``i`` is removed, so the
static distance through that cell bounds the gain from below and most pairs
are settled without a second search.
"""

from __future__ import annotations

import numpy as np

from .planners.astar import INF, astar, distance_cache

MARGIN = 10


class BlockingJudge:
    """``judge(world, i) -> bool`` for one static grid; reuses searches within a timestep."""

    def __init__(self, grid: np.ndarray, margin: int = MARGIN):
        self.cache = distance_cache(grid)
        self.grid = self.cache.grid
        self.margin = margin
        self._state_key: bytes | None = None
        self._base: dict[int, int | None] = {}

    def _path_length(self, positions: np.ndarray, j: int, skip: int | None) -> int | None:
        blocked = [(int(x), int(y)) for k, (x, y) in enumerate(positions) if k != j and k != skip]
        path = astar(self.grid, tuple(positions[j]), tuple(self._goals[j]), blocked, self.cache)
        return None if path is None else len(path) - 1

    def __call__(self, world, i: int) -> bool:
        positions, goals = world.positions, world.goals
        key = positions.tobytes() + goals.tobytes()
        if key != self._state_key:
            self._state_key, self._base = key, {}
        self._goals = goals
        c = self.cache
        here = c.index(tuple(positions[i]))
        for j in range(len(positions)):
            if j == i or np.array_equal(positions[j], goals[j]):
                continue
            sj, gj = c.index(tuple(positions[j])), c.index(tuple(goals[j]))
            through = c.dist(here)[sj] + c.dist(gj)[here]
            if through >= INF:
                continue  # no path of j can use i's cell
            if j not in self._base:
                self._base[j] = self._path_length(positions, j, None)
            base = self._base[j]
            if base is not None and base - through <= self.margin:
                continue
            without = self._path_length(positions, j, i)
            if without is not None and (base is None or base - without > self.margin):
                return True
        return False
