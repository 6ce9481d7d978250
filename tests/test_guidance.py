"""Congestion guidance: weighted distance tables, the occupancy count, and the shield routing round traffic."""

import heapq

import numpy as np
import pytest

from primal.grid import EAST, NORTH
from primal.guidance import BASE, REMAKE_CHUNK, WEIGH_NEW_GOALS_CELLS, CongestionGuidance
from primal.instances import maze_grid
from primal.planners import lacam
from primal.planners.astar import DistanceCache, DistanceTables
from primal.plans import validate_plan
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


@pytest.mark.parametrize("cheapest", [1, 3])  # the search expands a window of costs a multiple of the cheapest
def test_weighted_tables_hold_the_cheapest_cost_and_unit_costs_are_the_true_distances(cheapest):
    grid = maze_grid(np.random.default_rng(4), 15)
    cache = DistanceCache(grid)
    goals = [v for v in range(cache.size) if cache.free[v]][::7]
    unit = DistanceTables(cache, costs=np.ones(cache.size, dtype=np.int64)).tables(goals)
    assert all((u == t).all() for u, t in zip(unit, cache.tables.tables(goals)))
    costs = np.random.default_rng(5).integers(cheapest, cheapest + 8, cache.size)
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
    guidance = CongestionGuidance(cache, refresh=4, weight=3.0)
    goal = 0  # the corner (0, 0), the most crowded cell
    plain = guidance.tables([goal])[0]
    for _ in range(3):
        guidance.observe([(0, 0), (1, 0)])
    assert guidance.current is cache.tables, "remade before its refresh"
    guidance.observe([(0, 0), (2, 0)])
    costs = guidance.costs()  # BASE * (1 + weight * the share of the 4 steps a robot stood there)
    assert costs[0] == BASE * 4 and costs[1] == round(BASE * (1 + 3 * 3 / 4)) and costs[2] == round(BASE * 7 / 4)
    assert (costs[3:] == BASE).all()
    weighted = guidance.tables([goal])[0]
    assert guidance.current is not cache.tables
    far = cache.tables.slot[15]  # the corner (3, 3): 6 steps, the last into the goal
    assert plain[far] == 6 and weighted[far] == 5 * BASE + costs[0]
    with pytest.raises(ValueError):
        CongestionGuidance(cache, refresh=0)


def test_a_remake_fills_a_chunk_of_goals_a_step_and_takes_over_when_it_has_them_all():
    grid = np.zeros((12, 12), dtype=bool)
    cache = DistanceCache(grid)
    goals = list(range(REMAKE_CHUNK + 10))
    guidance = CongestionGuidance(cache, refresh=1)
    guidance.observe([(0, 0)])
    first = guidance.tables(goals)
    assert guidance.current is cache.tables, "a remake took over before it held every goal"
    second = guidance.tables(goals)
    assert guidance.current is not cache.tables
    plain = cache.tables.tables(goals)
    # weighted tables are in cost units (BASE a free cell), so none equals a true-distance one
    assert [not np.array_equal(a, b) for a, b in zip(first, plain)] == [True] * REMAKE_CHUNK + [False] * 10
    assert all(not np.array_equal(a, b) for a, b in zip(second, plain))
    new_goal = len(goals)  # handed out after the remake: weighted at once on a small map
    assert not np.array_equal(guidance.tables([new_goal])[0], cache.tables.tables([new_goal])[0])


def test_on_a_big_map_a_remake_spreads_its_goals_evenly_over_the_steps_to_the_next_refresh():
    cache = DistanceCache(np.zeros((50, 50), dtype=bool))  # 2,500 free cells
    assert cache.tables.free_cells > WEIGH_NEW_GOALS_CELLS
    guidance = CongestionGuidance(cache, refresh=4)
    goals = list(range(10))
    for _ in range(4):
        guidance.observe([(0, 0)])
    remake, searched = guidance._remake, []
    for _ in range(4):
        guidance.tables(goals)
        searched.append(remake.searched)
        if guidance.current is not remake:
            guidance.observe([(0, 0)])
    assert searched == [3, 6, 8, 10], "ceil(missing / steps left) a step"
    assert guidance.current is remake, "took over by the step before the next refresh"


def test_a_goal_handed_out_between_remakes_on_a_big_map_ranks_by_true_distance_until_the_next():
    cache = DistanceCache(np.zeros((50, 50), dtype=bool))  # 2,500 free cells
    assert cache.tables.free_cells > WEIGH_NEW_GOALS_CELLS
    guidance = CongestionGuidance(cache, refresh=1)
    guidance.observe([(0, 0)])
    guidance.tables([1])  # the remake takes over
    assert np.array_equal(guidance.tables([7])[0], cache.tables.tables([7])[0])
    guidance.observe([(0, 0)])
    assert not np.array_equal(guidance.tables([7])[0], cache.tables.tables([7])[0])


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


def test_a_step_numbered_twice_is_counted_once():
    guidance = CongestionGuidance(DistanceCache(np.zeros((3, 3), dtype=bool)), refresh=8)
    for step in (1, 1, 2):  # two shields sharing the guidance advance on step 1
        guidance.observe([(0, 0)], step)
    guidance.observe([(0, 0)])  # unnumbered: always counted
    assert guidance.steps == 3 and guidance.occupancy[0] == 3


def test_pibt_ranks_a_class_nearest_first_on_weighted_tables():
    # From (0, 0) of an open 3x3 to the corner (2, 2): east and north are both closer, but robots were seen
    # on (1, 1) and (2, 0) one step in eight, which makes every way on from the east cost one more.
    cache = DistanceCache(np.zeros((3, 3), dtype=bool))
    guidance = CongestionGuidance(cache, refresh=8)
    guidance.observe([(1, 1), (2, 0)])
    for _ in range(7):
        guidance.observe([])
    assert guidance.costs()[[4, 2]].tolist() == [BASE + 1, BASE + 1]
    east, north = guidance.values([8, 8], np.array([cache.tables.slot[1], cache.tables.slot[3]]))
    assert east == north + 1 and east < guidance.values([8], np.array([cache.tables.slot[0]]))[0]
    shield = StepShield(np.zeros((3, 3), dtype=bool), [(2, 2)], seed=0, patience=0, guidance=guidance)
    for seed in range(8):
        shield._pibt.rng.seed(seed)
        assert shield.resolve([(0, 0)], None)[0][0] == NORTH


def test_lacam_plans_on_the_guidance_tables():
    grid = maze_grid(np.random.default_rng(2), 11)
    cache = DistanceCache(grid)
    free = [cache.cell(v) for v in range(cache.size) if cache.free[v]]
    starts, goals = free[:6], free[-6:]
    guidance = CongestionGuidance(cache, refresh=1)
    guidance.observe(free[6:20])
    res = lacam.plan(grid, starts, goals, time_limit=10.0, rotations=False, tables=guidance)
    assert res.solved
    validate_plan(grid, starts, goals, res.paths)
