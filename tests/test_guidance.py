"""Congestion guidance: weighted distance tables, the occupancy count, and the shield routing round traffic."""

import heapq

import numpy as np
import pytest

from primal.grid import EAST, NORTH
from primal.guidance import BASE, CongestionGuidance
from primal.instances import maze_grid
from primal.planners.astar import DistanceCache, DistanceTables
from primal.shield import StepShield


def _dijkstra(cache: DistanceCache, costs: np.ndarray, goal: int) -> dict[int, int]:
    """Cheapest cost from every cell to ``goal``, paying each cell's cost on entering it."""
    best, todo = {goal: 0}, [(0, goal)]
    while todo:
        d, v = heapq.heappop(todo)
        if d > best[v]:
            continue
        for u in cache.nbrs[v]:
            if d + costs[v] < best.get(u, 1 << 60):
                best[u] = d + int(costs[v])
                heapq.heappush(todo, (best[u], u))
    return best


def test_weighted_tables_hold_the_cheapest_cost_and_unit_costs_are_the_true_distances():
    grid = maze_grid(np.random.default_rng(4), 15)
    cache = DistanceCache(grid)
    goals = [v for v in range(cache.size) if cache.free[v]][::7]
    unit = DistanceTables(cache, costs=np.ones(cache.size, dtype=np.int64)).tables(goals)
    assert all((u == t).all() for u, t in zip(unit, cache.tables.tables(goals)))
    costs = np.random.default_rng(5).integers(1, 9, cache.size)
    weighted = DistanceTables(cache, costs=costs).tables(goals)
    slot = cache.tables.slot
    for g, table in zip(goals, weighted):
        best = _dijkstra(cache, costs, g)
        assert {v: int(table[slot[v]]) for v in best} == best
        unreached = [v for v in range(cache.size) if cache.free[v] and v not in best]
        assert all(table[slot[v]] == np.iinfo(table.dtype).max for v in unreached)


def test_costs_must_be_positive_on_every_free_cell():
    cache = DistanceCache(np.zeros((3, 3), dtype=bool))
    with pytest.raises(ValueError, match="positive ints"):
        DistanceTables(cache, costs=np.zeros(9, dtype=np.int64))
    with pytest.raises(ValueError, match="positive ints"):
        DistanceTables(cache, costs=np.ones(8, dtype=np.int64))


def test_the_guidance_counts_cells_and_remakes_its_tables_every_refresh_steps():
    cache = DistanceCache(np.zeros((4, 4), dtype=bool))
    guidance = CongestionGuidance(cache, refresh=3, weight=2.0)
    assert guidance.tables is cache.tables
    for _ in range(2):
        guidance.observe([(0, 0), (1, 0)])
    assert guidance.tables is cache.tables, "remade before its refresh"
    guidance.observe([(0, 0), (2, 0)])
    assert guidance.tables is not cache.tables
    costs = guidance.costs()
    assert costs[0] == BASE * 3 and costs[1] == round(BASE * (1 + 2 * 2 / 3)) and costs[2] == round(BASE * 5 / 3)
    assert (costs[3:] == BASE).all()
    with pytest.raises(ValueError):
        CongestionGuidance(cache, refresh=0)


def test_the_shield_routes_round_the_cells_its_guidance_saw_crowded():
    # A ring of corridors round a block: from corner (0, 0) to corner (4, 4) the way east along y = 0 and
    # the way north along x = 0 are equally short.
    grid = np.zeros((5, 5), dtype=bool)
    grid[1:4, 1:4] = True
    start, goal = (0, 0), (4, 4)
    plain = StepShield(grid, [goal], seed=0, patience=0)
    plain_moves = set()
    for seed in range(5):
        plain._pibt.rng.seed(seed)
        plain_moves.add(int(plain.resolve([start], None)[0][0]))
    assert plain_moves == {EAST, NORTH}, "without guidance the tie goes either way"
    guidance = CongestionGuidance(DistanceCache(grid), refresh=1)
    guided = StepShield(grid, [goal], seed=0, patience=0, guidance=guidance)
    guidance.observe([(x, 0) for x in range(1, 5)])  # robots seen along y = 0
    for seed in range(5):
        guided._pibt.rng.seed(seed)  # the plain shield's tie between the two ways is random
        actions, _ = guided.resolve([start], None)
        assert actions[0] == NORTH, "the guided shield took the crowded way"
