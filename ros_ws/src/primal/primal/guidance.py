"""Congestion guidance: distances for the collision shield that route round the traffic seen so far.

The shield (:mod:`primal.shield`) ranks moves by distance to the goal, so in
a warehouse every robot takes the shortest crossing and the gaps through the
middle of the shelving jam while the others stay free.  A traffic manager
sees where the fleet has been: every ``refresh`` steps the shield's
distances are remade with the cost of entering a cell raised by how often
robots have stood on it, ``BASE * (1 + weight * occupancy / busiest)``
rounded to an integer, so a route through the busiest cells counts up to
``1 + weight`` times its length and robots spread over the other routes.
The idea is Follower's (Skrynnik, Andreychuk, Nesterova, Yakovlev & Panov,
"Learn to Follow", AAAI 2024), whose robots plan round the agents they have
seen; here the authority that resolves the step keeps one count for all.
Until the first refresh the distances are the true ones.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .planners.astar import DistanceCache, DistanceTables

BASE = 2  # the cost of entering a cell nobody has used: integer costs between BASE and BASE * (1 + weight)
DEFAULT_REFRESH = 16  # steps between remakes of the distances
DEFAULT_WEIGHT = 2.0  # the busiest cell costs 1 + weight times an idle one


class CongestionGuidance:
    """The occupancy count of one map and the distance tables it weighs (``tables``, a
    :class:`~primal.planners.astar.DistanceTables` in cost units)."""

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
        self.tables: DistanceTables = cache.tables

    def observe(self, positions: Sequence | np.ndarray) -> None:
        """Count one executed step's cells ((x, y) each); every ``refresh`` steps, remake the distances."""
        pos = np.asarray(positions, dtype=np.int64).reshape(-1, 2)
        np.add.at(self.occupancy, pos[:, 1] * self.cache.width + pos[:, 0], 1)
        self.steps += 1
        if self.steps % self.refresh == 0:
            self.tables = DistanceTables(self.cache, self.tables.budget, costs=self.costs())

    def costs(self) -> np.ndarray:
        """int64 by flat cell: the cost of entering it now."""
        busiest = max(int(self.occupancy.max()), 1)
        return np.rint(BASE * (1.0 + self.weight * self.occupancy / busiest)).astype(np.int64)
