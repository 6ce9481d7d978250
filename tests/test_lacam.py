"""LaCAM and its PIBT configuration generator: valid plans, completeness, timeouts, scale."""

import itertools
import random
import time

import numpy as np
import pytest

from primal.instances import random_instance
from primal.planners import lacam
from primal.planners.astar import INF, distance_cache
from primal.planners.pibt import PIBT, distance_views, has_rotation
from primal.plans import validate_plan


def _corridor_swap(length: int = 4) -> tuple[np.ndarray, list, list]:
    """A 1-wide dead-end corridor whose two agents must swap: no solution."""
    grid = np.zeros((1, length), dtype=bool)
    return grid, [(0, 0), (1, 0)], [(1, 0), (0, 0)]


def _successors(nbrs, config, rotations):
    """Every legal joint move from ``config`` (brute force, the test's oracle)."""
    options = [list(nbrs[v]) + [v] for v in config]
    for nxt in itertools.product(*options):
        if len(set(nxt)) < len(nxt):
            continue
        where = {v: i for i, v in enumerate(config)}
        if any(where.get(w, i) != i and nxt[where[w]] == config[i] for i, w in enumerate(nxt)):
            continue  # a swap
        if not rotations and has_rotation(config, nxt):
            continue
        yield nxt


def _solvable(grid, starts, goals, rotations=True) -> bool:
    cache = distance_cache(grid)
    start = tuple(cache.index(c) for c in starts)
    goal = tuple(cache.index(c) for c in goals)
    seen, todo = {start}, [start]
    while todo:
        config = todo.pop()
        if config == goal:
            return True
        for nxt in _successors(cache.nbrs, config, rotations):
            if nxt not in seen:
                seen.add(nxt)
                todo.append(nxt)
    return False


@pytest.mark.parametrize("seed", range(12))
def test_solves_random_instances(seed):
    rng = np.random.default_rng(seed)
    size, density, agents = [(10, 0.3, 8), (20, 0.3, 32), (20, 0.0, 64), (40, 0.1, 128)][seed % 4]
    inst = random_instance(rng, size, density, agents)
    res = lacam.plan(inst.grid, inst.starts, inst.goals, time_limit=30.0, seed=seed)
    assert res.solved and res.reason is None
    validate_plan(inst.grid, inst.starts, inst.goals, res.paths)


def test_no_solution_when_two_agents_must_swap_in_a_dead_end():
    grid, starts, goals = _corridor_swap()
    res = lacam.plan(grid, starts, goals, time_limit=10.0)
    # proved in a handful of configurations (6 today), however loaded the machine
    assert not res.solved and res.reason == "no_solution" and res.expanded <= 100


def test_goal_in_another_region_has_no_solution():
    grid = np.zeros((3, 3), dtype=bool)
    grid[:, 1] = True
    res = lacam.plan(grid, [(0, 0)], [(2, 0)], time_limit=5.0)
    assert res.reason == "no_solution"


def test_unsolvable_pocket_beside_a_busy_room_is_proved_quickly():
    # A corridor swap in its own region next to a room full of agents: the
    # joint space is huge, but each region is searched alone.
    grid = np.zeros((9, 12), dtype=bool)
    grid[:, 8] = True  # wall between the room (x < 8) and the corridor (x = 9)
    grid[:, 10:] = True
    grid[4:, 9] = True  # corridor cells (9, 0..3)
    rng = np.random.default_rng(0)
    room = [(x, y) for x in range(8) for y in range(9)]
    starts = [room[k] for k in rng.permutation(len(room))[:40]] + [(9, 0), (9, 1)]
    goals = [room[k] for k in rng.permutation(len(room))[:40]] + [(9, 1), (9, 0)]
    res = lacam.plan(grid, starts, goals, time_limit=10.0)
    # the pocket's own configurations (6 today), not the room's
    assert res.reason == "no_solution" and res.expanded <= 100


@pytest.mark.slow
def test_times_out_within_ten_percent_on_a_hard_instance():
    # The 15-puzzle: a full 4x4 room but one cell, two agents to exchange.
    # Without rotations every step moves agents along a chain into the empty
    # cell, which keeps the permutation's parity: no solution, but proving it
    # means visiting about 10^13 configurations.
    grid = np.zeros((4, 4), dtype=bool)
    cells = [(x, y) for y in range(4) for x in range(4)][:15]
    goals = [cells[1], cells[0]] + cells[2:]
    limit = 3.0
    t0, c0 = time.perf_counter(), time.process_time()
    res = lacam.plan(grid, cells, goals, time_limit=limit, rotations=False)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    assert res.reason == "timeout" and not res.solved
    waited = max(0.0, wall - cpu)  # time spent waiting for a core on a loaded machine
    assert limit <= wall <= 1.1 * limit + waited


@pytest.mark.parametrize("rotations", [True, False])
def test_complete_on_tiny_instances(rotations):
    """Solved exactly when a brute-force search over configurations finds the goal."""
    rng = np.random.default_rng(7)
    verdicts = set()
    for k in range(40):
        h, w = (2, 3) if k % 2 else (3, 3)
        grid = rng.random((h, w)) < 0.2
        free = [(x, y) for y in range(h) for x in range(w) if not grid[y, x]]
        n = int(rng.integers(2, 4))
        if len(free) < n + 1:
            continue
        starts = [free[i] for i in rng.permutation(len(free))[:n]]
        goals = [free[i] for i in rng.permutation(len(free))[:n]]
        res = lacam.plan(grid, starts, goals, time_limit=10.0, seed=k, rotations=rotations)
        expected = _solvable(grid, starts, goals, rotations)
        assert res.solved == expected, (grid, starts, goals, res.reason)
        verdicts.add(res.reason)
        if res.solved:
            validate_plan(grid, starts, goals, res.paths)
    assert verdicts == {None, "no_solution"}  # both kinds of answer were exercised


def test_rotation_free_plans_have_no_cycles():
    # A 2x2 block of four agents that each want the next cell clockwise: a
    # rotation is the one-step plan; without rotations it takes detours.
    grid = np.zeros((3, 3), dtype=bool)
    starts = [(0, 0), (1, 0), (1, 1), (0, 1)]
    goals = [(1, 0), (1, 1), (0, 1), (0, 0)]
    with_rot = lacam.plan(grid, starts, goals, time_limit=10.0)
    assert with_rot.solved
    res = lacam.plan(grid, starts, goals, time_limit=10.0, rotations=False)
    assert res.solved
    validate_plan(grid, starts, goals, res.paths)
    cache = distance_cache(grid)
    length = max(len(p) for p in res.paths)
    padded = [p + [p[-1]] * (length - len(p)) for p in res.paths]
    for t in range(1, length):
        before = [cache.index(p[t - 1]) for p in padded]
        after = [cache.index(p[t]) for p in padded]
        assert not has_rotation(before, after)


def _check_step(grid, cache, config, nxt, constraints, rotations):
    assert len(set(nxt)) == len(nxt), "vertex conflict"
    where = {v: i for i, v in enumerate(config)}
    for i, (v, w) in enumerate(zip(config, nxt)):
        assert w == v or w in cache.nbrs[v], "not a move"
        j = where.get(w)
        assert j is None or j == i or nxt[j] != v, "swap"
    for i, v in constraints:
        assert nxt[i] == v
    if not rotations:
        assert not has_rotation(config, nxt)


@pytest.mark.parametrize("rotations", [True, False])
def test_pibt_step_never_conflicts(rotations):
    rng = np.random.default_rng(3)
    pyrng = random.Random(3)
    for k in range(30):
        inst = random_instance(rng, 12, 0.2, int(rng.integers(10, 60)))
        cache = distance_cache(inst.grid)
        goals = [cache.index(g) for g in inst.goals]
        gen = PIBT(cache, goals, seed=k, rotations=rotations, swap=bool(k % 2))
        config = tuple(cache.index(s) for s in inst.starts)
        n = len(config)
        for _ in range(20):
            order = list(range(n))
            pyrng.shuffle(order)
            constraints = []
            for i in order[: pyrng.randrange(4)]:
                constraints.append((i, pyrng.choice(list(cache.nbrs[config[i]]) + [config[i]])))
            nxt = gen.step(config, order, constraints)
            if nxt is None:
                assert constraints  # plain PIBT always finds a step
                continue
            _check_step(inst.grid, cache, config, nxt, constraints, rotations)
            config = nxt


def test_pibt_distance_views_equal_the_cache():
    rng = np.random.default_rng(5)
    inst = random_instance(rng, 17, 0.3, 12)
    cache = distance_cache(inst.grid)
    goals = [cache.index(g) for g in inst.goals]
    slot = cache.tables.slot_list
    for g, table in zip(goals, distance_views(cache, goals)):
        exact = cache.dist(g)
        for v in range(cache.size):
            if exact[v] < INF:
                assert table[slot[v]] == exact[v]
            else:
                assert table[slot[v]] > cache.size


def test_scales_to_hundreds_of_agents():
    rng = np.random.default_rng(11)
    inst = random_instance(rng, 40, 0.1, 256)
    res = lacam.plan(inst.grid, inst.starts, inst.goals, time_limit=60.0)
    assert res.solved and res.expanded <= 2_000  # 73 configurations today (0.07 s alone on one core)
    validate_plan(inst.grid, inst.starts, inst.goals, res.paths)
