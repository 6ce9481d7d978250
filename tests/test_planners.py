"""Centralized planners: optimality against brute force, the epsilon bound, time limits, no-solution proofs."""

from __future__ import annotations

import time

import numpy as np
import pytest

from mapf_bruteforce import optimal
from primal.errors import InputError
from primal.planners import astar as astar_module
from primal.planners import cbs, lacam, odrm, prioritized
from primal.planners.astar import (
    INF,
    Constraints,
    DistanceCache,
    DistanceTables,
    astar,
    distance_cache,
    space_time_astar,
)
from primal.plans import sum_of_costs, validate_plan

PLANNERS = {
    "cbs": lambda g, s, t, limit=10.0: cbs.plan(g, s, t, time_limit=limit),
    "odrm:1": lambda g, s, t, limit=10.0: odrm.plan(g, s, t, time_limit=limit, epsilon=1.0),
    "odrm:2": lambda g, s, t, limit=10.0: odrm.plan(g, s, t, time_limit=limit, epsilon=2.0),
    "prioritized": lambda g, s, t, limit=10.0: prioritized.plan(g, s, t, time_limit=limit),
}


def tiny_instance(rng: np.random.Generator, w: int, h: int, density: float, n: int):
    """A random ``w`` x ``h`` instance, each goal in its start's region (unsolvable ones included)."""
    while True:
        grid = rng.random((h, w)) < density
        cache = DistanceCache(grid)
        free = [cache.cell(v) for v in range(w * h) if cache.free[v]]
        if len(free) < n:
            continue
        starts = [free[i] for i in rng.permutation(len(free))[:n]]
        goals: list = []
        for s in starts:
            region = [
                c for c in free if cache.component[cache.index(c)] == cache.component[cache.index(s)] and c not in goals
            ]
            if not region:
                break
            goals.append(region[rng.integers(len(region))])
        if len(goals) == n:
            return grid, starts, goals


def tiny_instances(count: int, seed: int, agents=(2, 3)):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        w, h = int(rng.integers(2, 5)), int(rng.integers(2, 5))
        out.append(tiny_instance(rng, w, h, 0.2, int(rng.integers(agents[0], agents[1] + 1))))
    return out


TINY = tiny_instances(150, seed=11)
ORACLE = [optimal(g, s, t)[0] for g, s, t in TINY]


def corridor():
    """A closed 1-wide corridor: two agents would have to pass each other."""
    grid = np.ones((3, 8), dtype=bool)
    grid[1, :] = False
    return grid, [(0, 1), (1, 1)], [(1, 1), (0, 1)]


def test_the_oracle_sees_solvable_and_unsolvable_tiny_instances():
    assert sum(o is None for o in ORACLE) >= 3 and sum(o is not None for o in ORACLE) >= 100


@pytest.mark.parametrize("name", ["cbs", "odrm:1"])
def test_optimal_planners_match_brute_force(name):
    for (grid, starts, goals), opt in zip(TINY, ORACLE):
        r = PLANNERS[name](grid, starts, goals)
        if opt is None:
            assert not r.solved and r.reason == "no_solution", (starts, goals, r)
            continue
        assert r.solved, (grid.tolist(), starts, goals, r.reason)
        validate_plan(grid, starts, goals, r.paths)
        assert sum_of_costs(r.paths, goals) == opt, (grid.tolist(), starts, goals)


def test_cbs_with_meta_agents_stays_optimal():
    """Merging at the first conflict runs every conflicting pair through the joint low level."""
    for (grid, starts, goals), opt in zip(TINY[:80], ORACLE[:80]):
        r = cbs.plan(grid, starts, goals, time_limit=10.0, merge_bound=0, prove=opt is None)
        if opt is None:
            assert r.reason == "no_solution"
            continue
        validate_plan(grid, starts, goals, r.paths)
        assert sum_of_costs(r.paths, goals) == opt


@pytest.mark.parametrize("epsilon", [1.5, 2.0, 10.0])
def test_odrm_epsilon_bound_against_brute_force(epsilon):
    for (grid, starts, goals), opt in zip(TINY, ORACLE):
        r = odrm.plan(grid, starts, goals, time_limit=10.0, epsilon=epsilon)
        if opt is None:
            assert r.reason == "no_solution"
            continue
        assert r.solved
        validate_plan(grid, starts, goals, r.paths)
        assert sum_of_costs(r.paths, goals) <= epsilon * opt


@pytest.mark.parametrize("epsilon", [1.5, 3.0])
def test_odrm_epsilon_bound_with_more_agents(epsilon):
    """5-6 agents in 6x6 worlds, where the recursive collision sets nest; CBS gives the optimum."""
    rng = np.random.default_rng(5)
    checked = 0
    for _ in range(12):
        grid, starts, goals = tiny_instance(rng, 6, 6, 0.15, int(rng.integers(5, 7)))
        ref = cbs.plan(grid, starts, goals, time_limit=5.0)
        if not ref.solved:
            continue
        opt = sum_of_costs(ref.paths, goals)
        r = odrm.plan(grid, starts, goals, time_limit=10.0, epsilon=epsilon)
        assert r.solved
        validate_plan(grid, starts, goals, r.paths)
        assert sum_of_costs(r.paths, goals) <= epsilon * opt
        checked += 1
    assert checked >= 8


def test_odrm_greedy_fallback_keeps_the_bound(monkeypatch):
    """With no time for the epsilon search, only a greedy plan within the bound may come back."""
    monkeypatch.setattr(odrm, "FALLBACK_AFTER", 0.0)
    for (grid, starts, goals), opt in zip(TINY, ORACLE):
        r = odrm.plan(grid, starts, goals, time_limit=10.0, epsilon=1.5)
        if r.solved:
            validate_plan(grid, starts, goals, r.paths)
            assert sum_of_costs(r.paths, goals) <= 1.5 * opt
        else:
            assert r.reason == ("no_solution" if opt is None else "timeout")


@pytest.mark.parametrize("name", sorted(PLANNERS))
def test_dead_end_corridor_has_no_solution(name):
    grid, starts, goals = corridor()
    r = PLANNERS[name](grid, starts, goals, 10.0)
    assert (r.solved, r.reason, r.paths) == (False, "no_solution", [])
    assert r.expanded <= 1_000  # proved without searching the joint space: 1-139 nodes today


@pytest.mark.parametrize("name", sorted(PLANNERS))
def test_dead_end_among_other_agents_has_no_solution(name):
    """The corridor swap in a world where two more agents move about freely in a room of their own."""
    grid = np.ones((5, 9), dtype=bool)
    grid[0:3, :] = False  # an open 9x3 room
    grid[4, 0:6] = False  # a closed 1-wide corridor above it, cut off by the wall row y=3
    starts = [(0, 4), (1, 4), (0, 0), (8, 2)]
    goals = [(1, 4), (0, 4), (8, 2), (0, 0)]
    r = PLANNERS[name](grid, starts, goals, 10.0)
    assert (r.solved, r.reason) == (False, "no_solution")
    assert r.expanded <= 1_000  # proved without searching the joint space: 1-139 nodes today


def test_prioritized_fails_where_odrm_and_cbs_succeed():
    """Agent 0 parks on its goal first and walls agent 1 out; agent 0 must first step into the pocket."""
    grid = np.ones((2, 5), dtype=bool)
    grid[0, :] = False  # corridor y=0, x=0..4
    grid[1, 2] = False  # pocket above x=2
    starts, goals = [(1, 0), (0, 0)], [(2, 0), (4, 0)]
    pp = prioritized.plan(grid, starts, goals, time_limit=10.0)
    assert (pp.solved, pp.reason) == (False, "incomplete")
    for name in ("odrm:1", "odrm:2", "cbs"):
        r = PLANNERS[name](grid, starts, goals)
        assert r.solved, name
        validate_plan(grid, starts, goals, r.paths)
    assert sum_of_costs(odrm.plan(grid, starts, goals, 10.0).paths, goals) == sum_of_costs(
        cbs.plan(grid, starts, goals, 10.0).paths, goals
    )


def hard_instance():
    """24 agents crossing an open 8x8 world: hopeless for every planner within seconds."""
    grid = np.zeros((8, 8), dtype=bool)
    cells = [(x, y) for y in range(8) for x in range(8)]
    return grid, cells[:24], cells[-24:][::-1]


@pytest.mark.parametrize("name", sorted(PLANNERS))
def test_time_limit_is_honoured(name):
    grid, starts, goals = hard_instance()
    t0, c0 = time.perf_counter(), time.process_time()
    r = PLANNERS[name](grid, starts, goals, 1.0)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    assert (r.solved, r.reason) == (False, "timeout")
    # At most 0.1 s past the limit, not counting time spent waiting for a core on a loaded machine.
    waited = max(0.0, wall - cpu)
    assert wall <= 1.1 + waited and r.runtime_s <= 1.1 + waited


def test_searches_pause_the_garbage_collector_and_restore_it(monkeypatch):
    """A full collection mid-search would overrun the time limit; the collector must come back after."""
    import gc

    from primal.planners import base

    states = []
    check = base.Budget.check
    monkeypatch.setattr(base.Budget, "check", lambda self: (states.append(gc.isenabled()), check(self))[1])
    grid, starts, goals = hard_instance()
    for planner in (cbs, lacam, odrm, prioritized):
        states.clear()
        planner.plan(grid, starts, goals, time_limit=0.2)
        assert states and not any(states), planner.__name__
        assert gc.isenabled(), planner.__name__
        with pytest.raises(InputError):
            planner.plan(grid, [(0, 0)], [(9, 9)])
        assert gc.isenabled(), planner.__name__


def test_every_planner_checks_its_input():
    grid = np.zeros((3, 3), dtype=bool)
    grid[1, 1] = True
    for fn in PLANNERS.values():
        with pytest.raises(InputError, match="agent 1"):
            fn(grid, [(0, 0), (1, 1)], [(2, 2), (0, 2)])
        with pytest.raises(InputError, match="agent 1"):
            fn(grid, [(0, 0), (2, 0)], [(2, 2), (2, 2)])


def test_planners_solve_medium_instances_validly():
    from primal.instances import random_instance

    rng = np.random.default_rng(3)
    for size, density, n in ((10, 0.3, 6), (20, 0.3, 10), (40, 0.1, 16)):
        inst = random_instance(rng, size, density, n)
        for name in ("cbs", "odrm:2", "prioritized"):
            r = PLANNERS[name](inst.grid, inst.starts, inst.goals, 20.0)
            if r.solved:
                validate_plan(inst.grid, inst.starts, inst.goals, r.paths)
            else:
                assert name == "prioritized" or r.reason == "no_solution", (name, size, r.reason)


# -- single-agent searches ---------------------------------------------------------


def test_astar_lengths_are_true_distances_and_blocked_cells_count():
    rng = np.random.default_rng(0)
    grid = rng.random((12, 12)) < 0.25
    grid[0, 0] = grid[11, 11] = False
    cache = distance_cache(grid)
    free = [cache.cell(v) for v in range(144) if cache.free[v]]
    for a, b in zip(free[::7], free[3::7]):
        path = astar(grid, a, b)
        d = cache.distance(a, b)
        assert (path is None) == (d is None)
        if path is not None:
            assert len(path) - 1 == d and path[0] == a and path[-1] == b
            validate_plan(grid, [a], [b], [path])


def test_the_distance_store_agrees_with_the_search_per_goal_and_keeps_its_budget(monkeypatch):
    monkeypatch.setattr(astar_module, "_BFS_CHUNK", 4)  # several chunks
    rng = np.random.default_rng(0)
    grid = rng.random((12, 12)) < 0.25
    cache = DistanceCache(grid)  # a store of its own
    free = [v for v in range(144) if cache.free[v]]
    blocked = int(np.flatnonzero(grid)[0])
    goals = free[::5] + [free[0], blocked]  # a repeat, an obstacle
    store = DistanceTables(cache, budget=6 * (len(free) + 1) * 2)  # six uint16 tables
    tables = store.tables(goals)
    assert store.searched == len(goals) - 1 and store.nbytes <= store.budget and len(store._kept) == 6
    for goal, table in zip(goals, tables):
        exact = np.array(cache.dist(goal, keep=False))
        assert table.dtype == np.uint16 and table[-1] == 0xFFFF  # the blocked cells' entry
        assert (table[store.slot[free]] == np.where(exact[free] >= INF, 0xFFFF, exact[free])).all()
    # Dropped tables are searched again, alike; kept ones are not.
    again = store.tables(goals[:3])
    assert store.searched == len(goals) - 1 + 3 and store.nbytes <= store.budget
    assert all((a == t).all() for a, t in zip(again, tables))
    store.tables(goals[:3])
    assert store.searched == len(goals) + 2
    # values(): any cells per goal, INF where unreachable and on blocked cells
    cells = np.array([[free[1], blocked], [free[2], free[3]]])
    d = store.values(goals[:2], store.slot[cells])
    for k in range(2):
        exact = cache.dist(goals[k], keep=False)
        assert d[k].tolist() == [exact[v] for v in cells[k]]


def test_astar_with_blocked_cells_detours_or_fails():
    grid = np.zeros((3, 5), dtype=bool)
    grid[1, 1:4] = True  # a block in the middle row
    assert len(astar(grid, (0, 0), (4, 0))) - 1 == 4
    assert len(astar(grid, (0, 0), (4, 0), blocked={(2, 0)})) - 1 == 8  # around the top
    assert astar(grid, (0, 0), (4, 0), blocked={(2, 0), (2, 2)}) is None
    assert astar(grid, (0, 0), (4, 0), blocked={(4, 0)}) is None
    assert astar(grid, (0, 0), (0, 0), blocked={(0, 0)}) == [(0, 0)]  # the start never blocks


def test_space_time_astar_obeys_vertex_edge_and_goal_constraints():
    grid = np.zeros((1, 4), dtype=bool)  # a line x = 0..3
    cache = distance_cache(grid)
    assert space_time_astar(cache, 0, 3) == [0, 1, 2, 3]
    # Vertex constraint: not on x=1 at t=1, so wait first.
    assert space_time_astar(cache, 0, 3, Constraints(vertex={(1, 1)})) == [0, 0, 1, 2, 3]
    # Edge constraint: no move 0 -> 1 arriving at t=1.
    assert space_time_astar(cache, 0, 3, Constraints(edge={(0, 1, 1)})) == [0, 0, 1, 2, 3]
    # Goal constraint at t=6: the path must not end before it, so it steps off and back.
    p = space_time_astar(cache, 0, 3, Constraints(vertex={(3, 6)}))
    assert len(p) - 1 == 7 and p[-1] == 3 and p[6] != 3
    # A goal taken for good by another agent: no path ever.
    assert space_time_astar(cache, 0, 3, Constraints(parked={3: 9})) is None
    # Constraints that wall the agent in for good end the search with None.
    assert space_time_astar(cache, 0, 3, Constraints(parked={1: 0})) is None
