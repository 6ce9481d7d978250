"""Windowed MAPF-LNS: its plans are conflict-free and executable, its costs are right, and it improves PIBT's."""

import numpy as np
import pytest

from primal.instances import maze_grid, random_grid
from primal.lifelong.command import drawn_starts
from primal.lifelong.tasks import DrawnGoals
from primal.planners import window_lns
from primal.planners.astar import distance_cache
from window_checks import check_window


def _cost(grid, configs, goals, horizon) -> int:
    cache = distance_cache(grid)
    total = 0
    for i, goal in enumerate(goals):
        at = [t for t in range(1, horizon + 1) if configs[t][i] == tuple(goal)]
        total += at[0] if at else horizon + cache.distance(configs[horizon][i], goal)
    return total


def _team(grid, n, seed):
    starts = drawn_starts(grid, n, seed)
    return starts, DrawnGoals(grid, starts, seed).first_goals()


@pytest.mark.parametrize(
    "grid", [maze_grid(np.random.default_rng(3), 15), random_grid(np.random.default_rng(2), 16, 0.2)]
)
def test_the_plan_is_executable_its_cost_is_reported_and_never_above_pibts(grid):
    starts, goals = _team(grid, 40, seed=1)
    res = window_lns.plan(grid, starts, goals, time_limit=30.0, horizon=12, seed=3, max_rounds=150)
    assert len(res.configs) == 13
    check_window(grid, res.configs, starts)
    assert res.cost == _cost(grid, res.configs, goals, 12)
    assert res.cost <= res.initial_cost and res.rounds == 150


def test_a_crowded_maze_costs_less_after_the_search_and_a_seed_repeats_it():
    grid = maze_grid(np.random.default_rng(5), 15)
    starts, goals = _team(grid, 50, seed=2)
    a = window_lns.plan(grid, starts, goals, time_limit=30.0, horizon=16, seed=4, max_rounds=200)
    assert a.cost < a.initial_cost and a.accepted > 0
    b = window_lns.plan(grid, starts, goals, time_limit=30.0, horizon=16, seed=4, max_rounds=200)
    assert a.configs == b.configs


def test_a_lone_agent_takes_a_shortest_way_and_its_cost_counts_the_distance_left():
    grid = np.zeros((5, 9), dtype=bool)
    grid[1:4, 4] = True  # a wall to go round
    near = window_lns.plan(grid, [(0, 2)], [(8, 2)], time_limit=5.0, horizon=16, max_rounds=10)
    assert near.cost == 12  # round the wall: 8 across and 2 up and down twice
    assert near.configs[12] == [(8, 2)]
    far = window_lns.plan(grid, [(0, 2)], [(8, 2)], time_limit=5.0, horizon=5, max_rounds=10)
    assert far.cost == 5 + 7  # 5 steps taken, 7 left


def test_an_initial_plan_is_kept_as_the_first_plan_and_pibt_finishes_the_window():
    grid = maze_grid(np.random.default_rng(3), 15)
    starts, goals = _team(grid, 30, seed=6)
    pibt = window_lns.plan(grid, starts, goals, time_limit=30.0, horizon=10, seed=1, max_rounds=0)
    prefix = pibt.configs[:4]
    res = window_lns.plan(grid, starts, goals, time_limit=30.0, horizon=10, seed=2, max_rounds=0, initial=prefix)
    assert res.configs[:4] == prefix and res.cost == res.initial_cost
    check_window(grid, res.configs, starts)
    with pytest.raises(ValueError, match="start from the starts"):
        window_lns.plan(grid, starts, goals, horizon=10, initial=prefix[1:])
