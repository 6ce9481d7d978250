"""The agent's observation (paper Section III-A): a 10x10 field of view and a goal vector.

One function builds it for any subset of agents from the world state, so the
training environment, ``primal solve`` and the ROS planner nodes see exactly
the same thing.

Layout of ``maps[k]`` (float32, shape ``(4, fov, fov)``, 5 channels with ``path_channel``) for agent ``k`` at
``(x, y)``: entry ``[c, r, q]`` is the cell ``(x - fov//2 + q, y - fov//2 + r)``
(row ``r`` grows north), so the agent itself sits at ``[c, fov//2, fov//2]``.
Channels:

0. obstacles, with every cell outside the world marked as an obstacle;
1. the other agents' positions;
2. the agent's own goal, if inside the view;
3. the goals of the other agents in view, each clipped onto the view's border
   when it lies outside;
4. only with ``path_channel`` (not in the paper): how much nearer to the
   agent's goal each cell of the view is than the agent's own cell, in true
   distances on the static map, ``(d(agent) - d(cell)) / (fov / 2)`` clipped
   to [-1, 1]; 0 on obstacles, outside the world and where the goal cannot be
   reached.  The paper's view and goal vector say where the goal lies, not
   how to get there: in a maze a lone agent of the paper's policy reaches its
   goal half the time (``scripts/bench_rescue.py --cells maze:32/1``).  Each
   goal's distances come from the map's shared, bounded store
   (:class:`~primal.planners.astar.DistanceTables`), which the shield and the
   planners read too.

``vectors[k]`` is ``(ux, uy, d)``: the unit vector from the agent to its goal
(zero on the goal) and the Euclidean distance, capped at ``distance_cap``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from .planners.astar import DistanceTables

FOV = 10
NUM_CHANNELS = 4  # the paper's
OBSTACLES, AGENTS, OWN_GOAL, OTHER_GOALS = range(NUM_CHANNELS)
PATH = NUM_CHANNELS  # the optional fifth channel


def num_channels(path_channel: bool) -> int:
    return NUM_CHANNELS + int(path_channel)


class ObservationBuilder:
    """Builds observations on one static grid; reuses the padded obstacle map."""

    def __init__(self, grid: np.ndarray, fov: int = FOV, distance_cap: float | None = None, path_channel: bool = False):
        self.grid = np.asarray(grid, dtype=bool)
        self.fov = fov
        self.distance_cap = distance_cap
        self.path_channel = path_channel
        self.channels = num_channels(path_channel)
        self._tables: DistanceTables | None = None  # the map's store, and each padded cell's slot in it
        self._padded_slots = np.zeros((0, 0), dtype=np.int64)
        h, w = self.grid.shape
        self._padded_obstacles = np.ones((h + 2 * fov, w + 2 * fov), dtype=np.float32)
        self._padded_obstacles[fov : fov + h, fov : fov + w] = self.grid
        self._window = np.arange(fov)

    def build(
        self,
        positions: np.ndarray | Sequence,
        goals: np.ndarray | Sequence,
        agents: Sequence[int] | None = None,
        active: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Observations of ``agents`` (all by default) given every agent's cell and goal.

        ``active`` (bool per agent) hides inactive agents from everyone else;
        an observing agent always sees its own goal vector.
        """
        pos = np.asarray(positions, dtype=np.int64).reshape(-1, 2)
        gls = np.asarray(goals, dtype=np.int64).reshape(-1, 2)
        n = len(pos)
        who = np.arange(n) if agents is None else np.asarray(agents, dtype=np.int64)
        m = len(who)
        fov, half = self.fov, self.fov // 2
        h, w = self.grid.shape
        maps = np.zeros((m, self.channels, fov, fov), dtype=np.float32)
        if m == 0:
            return maps, np.zeros((0, 3), dtype=np.float32)
        origin = pos[who] - half  # (x0, y0) of each view
        rows = origin[:, 1, None] + self._window  # world y of view row r
        cols = origin[:, 0, None] + self._window  # world x of view column q
        maps[:, OBSTACLES] = self._padded_obstacles[(rows + fov)[:, :, None], (cols + fov)[:, None, :]]

        # Other agents: an id map of the padded world, looked up through each view.
        shown = np.ones(n, dtype=bool) if active is None else np.asarray(active, dtype=bool)
        ids = np.full((h + 2 * fov, w + 2 * fov), -1, dtype=np.int64)
        ids[pos[shown, 1] + fov, pos[shown, 0] + fov] = np.nonzero(shown)[0]
        seen = ids[(rows + fov)[:, :, None], (cols + fov)[:, None, :]]  # (m, fov, fov)
        seen[seen == who[:, None, None]] = -1
        k_idx, r_idx, q_idx = np.nonzero(seen >= 0)
        maps[k_idx, AGENTS, r_idx, q_idx] = 1.0
        others = seen[k_idx, r_idx, q_idx]
        rel = np.clip(gls[others] - origin[k_idx], 0, fov - 1)
        maps[k_idx, OTHER_GOALS, rel[:, 1], rel[:, 0]] = 1.0

        own = gls[who] - origin
        inside = np.all((own >= 0) & (own < fov), axis=1)
        maps[np.nonzero(inside)[0], OWN_GOAL, own[inside, 1], own[inside, 0]] = 1.0

        if self.path_channel:
            windows = self._path_distances(gls[who], rows + fov, cols + fov)
            nearer = windows[:, half, half, None, None] - windows  # the agent's own distance minus each cell's
            maps[:, PATH] = np.nan_to_num(np.clip(nearer / half, -1.0, 1.0), nan=0.0)

        delta = (gls[who] - pos[who]).astype(np.float32)
        dist = np.sqrt((delta**2).sum(axis=1))
        unit = np.divide(delta, dist[:, None], out=np.zeros_like(delta), where=dist[:, None] > 0)
        if self.distance_cap is not None:
            dist = np.minimum(dist, self.distance_cap)
        vectors = np.concatenate([unit, dist[:, None]], axis=1).astype(np.float32)
        return maps, vectors

    def _path_distances(self, goals: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """float32 ``(m, fov, fov)`` true distances to each goal on the view's cells (NaN where unreachable,
        blocked or outside the world), ``rows``/``cols`` the views' rows and columns in the padded world.

        The distances come from the map's store, which searches the goals it lacks together: a 1024-robot
        fleet's first step."""
        from .planners.astar import INF, distance_cache  # the planners' shared graph of the map

        if self._tables is None:
            self._tables = distance_cache(self.grid).tables
            h, w = self.grid.shape
            fov = self.fov
            self._padded_slots = np.full((h + 2 * fov, w + 2 * fov), self._tables.free_cells, dtype=np.int64)
            self._padded_slots[fov : fov + h, fov : fov + w] = self._tables.slot.reshape(h, w)
        slots = self._padded_slots[rows[:, :, None], cols[:, None, :]]
        d = self._tables.values(goals[:, 1] * self._tables.width + goals[:, 0], slots)
        return np.where(d < INF, d, np.nan).astype(np.float32)
