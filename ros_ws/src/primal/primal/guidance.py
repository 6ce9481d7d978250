"""Congestion guidance: distances for the collision shield that route round the traffic seen so far.

The shield (:mod:`primal.shield`) ranks moves by distance to the goal, so in
a warehouse every robot takes the shortest crossing and the gaps through the
middle of the shelving jam while the others stay free.  A traffic manager
sees where the fleet has been: every ``refresh`` steps the shield's
distances are remade with the cost of entering a cell raised by how often
robots have stood on it, ``BASE * (1 + weight * occupancy)``
rounded to an integer, where ``occupancy`` is the share of the steps so far
a robot stood on the cell: a route through cells that are always taken
counts ``1 + weight`` times its length, and robots spread over the other
routes.  A remake fills its tables a chunk of goals a step (the others rank
by the tables before it meanwhile), so no step pays for all of them: on a
big map, where a search is slow, its goals are spread evenly over the steps
until the next refresh.  A goal handed out between remakes is weighted at
once on a small map and ranks by true distance until the next remake on a
big one.
The idea is Follower's (Skrynnik, Andreychuk, Nesterova, Yakovlev & Panov,
"Learn to Follow", AAAI 2024), whose robots plan round the agents they have
seen; here the authority that resolves the step keeps one count for all.
Until the first refresh the distances are the true ones.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .planners.astar import DistanceCache, DistanceTables, table_values

GUIDANCES = ("none", "congestion")  # the shield's rankings: true distance, or weighted by the traffic seen
BASE = 2  # the cost of entering a cell nobody has used: integer costs between BASE and BASE * (1 + weight)
DEFAULT_REFRESH = 16  # steps between remakes of the distances
DEFAULT_WEIGHT = 4.0  # a cell held at every step costs 1 + weight times an idle one
REMAKE_CHUNK = 32  # goals' tables a remake computes a step on a small map
# A weighted search runs about as many rounds as the map's longest ways are long: on a 64x64 city one goal's
# took 44 ms, so past this many free cells a new goal waits for the next remake and a remake spreads its goals
# over the refresh (docs/lifelong.md).
WEIGH_NEW_GOALS_CELLS = 2048


class CongestionGuidance:
    """The occupancy count of one map and the congestion-weighted distance tables it ranks by, in cost units
    (the interface the shield reads of a :class:`~primal.planners.astar.DistanceTables`: ``tables``,
    ``values``, ``slot``)."""

    def __init__(self, cache: DistanceCache, refresh: int = DEFAULT_REFRESH, weight: float = DEFAULT_WEIGHT):
        if refresh < 1:
            raise ValueError(f"refresh must be at least 1 step, got {refresh}")
        if weight < 0:
            raise ValueError(f"weight must be at least 0, got {weight:g}")
        self.cache = cache
        self.refresh = int(refresh)
        self.weight = float(weight)
        self.occupancy = np.zeros(cache.size, dtype=np.int64)
        self.steps = 0
        self.slot = cache.tables.slot
        self.current: DistanceTables = cache.tables  # the true distances until the first remake
        self._remake: DistanceTables | None = None  # being filled since the last refresh
        self._remade_at = 0  # self.steps when it began
        self._counted: int | None = None  # the last step observed, where the caller numbers them

    def observe(self, positions: Sequence | np.ndarray, step: int | None = None) -> None:
        """Count one executed step's cells ((x, y) each); every ``refresh`` steps, start a remake of the tables.
        ``step``, the world's step number, makes a second call for the same step a no-op (two shields, the
        policy's and a rescue's, share one guidance)."""
        if step is not None:
            if step == self._counted:
                return
            self._counted = step
        pos = np.asarray(positions, dtype=np.int64).reshape(-1, 2)
        np.add.at(self.occupancy, pos[:, 1] * self.cache.width + pos[:, 0], 1)
        self.steps += 1
        if self.steps % self.refresh == 0:
            self._remake = DistanceTables(self.cache, self.current.budget, costs=self.costs())
            self._remade_at = self.steps

    def costs(self) -> np.ndarray:
        """int64 by flat cell: the cost of entering it now."""
        share = self.occupancy / max(self.steps, 1)
        return np.rint(BASE * (1.0 + self.weight * share)).astype(np.int64)

    def tables(self, goals: Sequence[int]) -> list[np.ndarray]:
        """Each goal's table: the remake's where it has it, else the last remake's.  A goal handed out since
        is searched in that store on a map of up to ``WEIGH_NEW_GOALS_CELLS`` free cells, and ranks by true
        distance until the next remake on a bigger one.  The remake computes up to ``REMAKE_CHUNK`` of its
        missing goals a call on a small map, and on a bigger one its missing goals spread evenly over the
        steps left until the next refresh; it takes over once it holds them all."""
        remake = self._remake
        small = self.current.free_cells <= WEIGH_NEW_GOALS_CELLS
        if remake is not None:
            missing = [g for g in dict.fromkeys(goals) if g not in remake]
            steps_left = max(1, self.refresh - (self.steps - self._remade_at))
            chunk = REMAKE_CHUNK if small else -(-len(missing) // steps_left)
            remake.tables(missing[:chunk])
            if len(missing) <= chunk:
                self.current, self._remake = remake, None
        # A goal's table comes whole from one store: each agent compares cells of its own table only.
        found: dict[int, np.ndarray] = {}
        for store in (self._remake, self.current):
            if store is not None:
                have = [g for g in dict.fromkeys(goals) if g not in found and g in store]
                found.update(zip(have, store.tables(have)))
        rest = [g for g in dict.fromkeys(goals) if g not in found]
        found.update(zip(rest, (self.current if small else self.cache.tables).tables(rest)))
        return [found[g] for g in goals]

    def values(self, goals: Sequence[int], slots: np.ndarray) -> np.ndarray:
        """As :meth:`DistanceTables.values`, on :meth:`tables`."""
        return table_values(self.tables(goals), slots)
