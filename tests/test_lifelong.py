"""Lifelong runs: POGEMA's counting rule, goal sources, the task file's errors, every planner's paths."""

import json

import numpy as np
import pytest

from primal.errors import InputError
from primal.grid import movingai_to_world
from primal.instances import maze_grid
from primal.lifelong.command import drawn_starts
from primal.lifelong.run import ShieldPlanner, WindowPlanner, count_arrivals, distinct_goals, run_lifelong
from primal.lifelong.tasks import DrawnGoals, GoalSequences, read_tasks
from primal.movingai import read_map, write_map
from primal.plans import validate_moves
from test_solve_cli import primal

CORRIDOR = np.zeros((1, 6), dtype=bool)  # one row, x = 0..5


def _pibt(grid):
    return lambda goals: ShieldPlanner(grid, goals)


def test_an_arrival_counts_at_its_step_and_the_next_goal_applies_at_once():
    # goals 2, 2 (the same again), 4, then the sequence is exhausted and 4 stays the goal
    goals = GoalSequences([[(2, 0), (2, 0), (4, 0)]])
    res = run_lifelong(CORRIDOR, [(0, 0)], goals, 7, _pibt(CORRIDOR))
    assert [c[0] for c in res.paths[0]] == [0, 1, 2, 2, 3, 4, 4, 4]
    # step 2 reaches 2; step 3 counts the repeated 2 (it waited there); 5 reaches 4; 6 and 7 count it again
    assert res.arrivals == [(2, 0), (3, 0), (5, 0), (6, 0), (7, 0)]
    assert res.goals_reached == [5] and res.throughput == pytest.approx(5 / 7)


def test_step_zero_never_counts_and_an_agent_starting_on_its_goal_counts_at_step_one():
    goals = GoalSequences([[(0, 0), (3, 0)]])
    res = run_lifelong(CORRIDOR, [(0, 0)], goals, 4, _pibt(CORRIDOR))
    assert res.arrivals == [(1, 0), (4, 0)]  # on its goal at step 1 (it waited), then 3 steps east
    assert len(res.paths[0]) == 5


def test_an_arrival_resets_the_agents_priority_as_in_pibt():
    # The world hands out the next goal in place; the shield must still see that the goal changed.
    goals = GoalSequences([[(2, 0), (5, 0)], [(4, 0)]])
    waited = []
    planner = ShieldPlanner(CORRIDOR, goals.first_goals())
    run_lifelong(
        CORRIDOR,
        [(0, 0), (3, 0)],
        goals,
        4,
        lambda _: planner,
        on_step=lambda t, w: waited.append(planner.shield.waited.tolist()),
    )
    # agent 0 reaches (2, 0) at step 2 and waits afresh for (5, 0)
    assert [w[0] for w in waited] == [1, 0, 1, 2]


def test_drawn_goals_repeat_for_a_seed_and_never_equal_the_current_cell():
    grid = maze_grid(np.random.default_rng(4), 15)
    starts = drawn_starts(grid, 20, seed=7)
    assert starts == drawn_starts(grid, 20, seed=7) and starts != drawn_starts(grid, 20, seed=8)
    a, b = DrawnGoals(grid, starts, seed=3), DrawnGoals(grid, starts, seed=3)
    assert a.first_goals() == b.first_goals() != DrawnGoals(grid, starts, seed=4).first_goals()
    assert all(g != s for g, s in zip(a.first_goals(), starts))
    here = a.first_goals()[5]
    for _ in range(200):
        nxt = a.next_goal(5, here)
        assert nxt != here and not grid[nxt[1], nxt[0]]
        assert nxt == b.next_goal(5, here)
        here = nxt


@pytest.mark.parametrize("search,window", [(None, None), ("lacam", 1), ("lacam", 16), ("lns", 1), ("lns", 4)])
def test_paths_are_valid_and_the_count_replays_from_them(search, window):
    grid = maze_grid(np.random.default_rng(1), 13)
    starts = drawn_starts(grid, 24, seed=2)
    factory = (
        _pibt(grid)
        if search is None
        else (lambda goals: WindowPlanner(grid, goals, window=window, time_limit=0.2, search=search))
    )
    res = run_lifelong(grid, starts, DrawnGoals(grid, starts, 5), 60, factory)
    validate_moves(grid, starts, res.paths)
    assert all(len(p) == 61 for p in res.paths)
    assert res.goals_reached == count_arrivals(res.paths, DrawnGoals(grid, starts, 5))
    assert sum(res.goals_reached) > 5, "a crowd of 24 on a 13x13 maze reaches goals in 60 steps"


def test_the_first_goals_tables_are_made_before_step_one_and_reported_apart():
    from primal.planners.astar import distance_cache

    grid = maze_grid(np.random.default_rng(7), 17)  # a map of its own: its tables store starts empty
    starts = drawn_starts(grid, 20, seed=3)
    tables = distance_cache(grid).tables
    searched_at_steps = []

    class Recording(ShieldPlanner):
        def step(self, world):
            searched_at_steps.append(tables.searched)
            return super().step(world)

    goals = DrawnGoals(grid, starts, 4)
    first = {tuple(g) for g in goals.first_goals()}
    res = run_lifelong(grid, starts, goals, 3, lambda g: Recording(grid, g))
    assert searched_at_steps[0] == len(first)  # every first goal's table, and only those, before step 1
    assert res.setup_s > 0 and len(res.step_times_s) == 3


def test_a_shared_goal_goes_to_the_nearest_agent_and_the_others_get_spare_cells_near_it():
    grid = np.zeros((3, 7), dtype=bool)
    cells = [(0, 1), (5, 1), (6, 1)]
    out = distinct_goals(grid, cells, [(4, 1), (4, 1), (4, 1)])
    assert out[1] == (4, 1)  # the nearest keeps it
    assert len(set(out)) == 3 and all(abs(x - 4) + abs(y - 1) == 1 for x, y in (out[0], out[2]))


@pytest.mark.slow
def test_the_policy_follows_changing_goals_under_both_step_rules():
    pytest.importorskip("torch")
    from primal.lifelong.policy import PolicyPlanner, RepairedPlanner
    from primal.policy.rollout import PolicyRunner

    grid = maze_grid(np.random.default_rng(1), 13)
    starts = drawn_starts(grid, 16, seed=3)
    runner = PolicyRunner.from_file(None, seed=0)
    for patience in (None, 8):
        policy = lambda goals, p=patience: PolicyPlanner(runner, grid, goals, p)  # noqa: E731
        res = run_lifelong(grid, starts, DrawnGoals(grid, starts, 1), 40, policy)
        validate_moves(grid, starts, res.paths)
        assert res.goals_reached == count_arrivals(res.paths, DrawnGoals(grid, starts, 1))
        assert sum(res.goals_reached) > 0
    made = []

    def repaired(goals):
        made.append(
            RepairedPlanner(PolicyPlanner(runner, grid, goals, 8), WindowPlanner(grid, goals, 4, 0.2, search="lns"))
        )
        return made[-1]

    res = run_lifelong(grid, starts, DrawnGoals(grid, starts, 1), 40, repaired)
    validate_moves(grid, starts, res.paths)
    assert res.goals_reached == count_arrivals(res.paths, DrawnGoals(grid, starts, 1))
    assert made[0].rescue.plans >= 10, "a repair every 4 steps"
    assert 0 < made[0].proposed_share < 1, "the LNS keeps some of the policy's moves and changes others"


@pytest.mark.slow
def test_the_policys_imagined_steps_are_its_shielded_moves_and_change_no_count():
    pytest.importorskip("torch")
    from primal.guidance import CongestionGuidance
    from primal.lifelong.policy import PolicyPlanner
    from primal.planners.astar import distance_cache
    from primal.planners.pibt import leader_first_order
    from primal.policy.rollout import PolicyRunner
    from primal.world import GridWorld

    grid = maze_grid(np.random.default_rng(1), 13)
    starts = drawn_starts(grid, 16, seed=3)
    goals = DrawnGoals(grid, starts, 1).first_goals()
    guidance = CongestionGuidance(distance_cache(grid))
    planner = PolicyPlanner(PolicyRunner.from_file(None, seed=0), grid, goals, 8, 0, guidance)
    world = GridWorld(grid, starts, goals)
    waited = planner.shield.waited.copy()
    configs = planner.imagine(world, 4)
    assert len(configs) == 5 and configs[0] == [tuple(map(int, p)) for p in world.positions]
    assert all(leader_first_order(a, b) is not None for a, b in zip(configs, configs[1:]))
    assert (planner.shield.waited == waited).all() and guidance.steps == 0
    # the first imagined step is the policy's step from the same state (the LSTM state starts from zero both times)
    planner.runner.reset()
    actions, order = planner.step(world)
    world.step(actions, order=order)
    assert [tuple(map(int, p)) for p in world.positions] == configs[1]


# -- the task file -----------------------------------------------------------------------------------


def _task_file(tmp_path, agents, **top):
    grid = np.zeros((4, 5), dtype=bool)
    grid[2, 2] = True  # world (2, 2) = MovingAI [2, 1]
    write_map(tmp_path / "m.map", grid)
    doc = {"map": "m.map", "max_steps": 20, "agents": agents, **top}
    path = tmp_path / "t.json"
    path.write_text(json.dumps(doc))
    return path, read_map(tmp_path / "m.map")


def test_a_task_file_reads_in_the_world_frame_and_ignores_metadata(tmp_path):
    path, grid = _task_file(
        tmp_path, [{"start": [0, 0], "goals": [[4, 3], [1, 1]]}], source="hand-written", notes=["x"]
    )
    tasks = read_tasks(path, grid)
    assert tasks.starts == [movingai_to_world((0, 0), 4)] == [(0, 3)]
    assert tasks.goals == [[(4, 0), (1, 2)]] and tasks.max_steps == 20
    assert tasks.map_path() == str(tmp_path / "m.map")


@pytest.mark.parametrize(
    "agents, where, what",
    [
        ([{"start": [2, 1], "goals": [[0, 0]]}], "agents[0].start", "obstacle"),
        ([{"start": [0, 0], "goals": [[9, 0]]}], "agents[0].goals[0]", "outside"),
        ([{"start": [0, 0], "goals": [[1, 0]]}, {"start": [0, 0], "goals": [[3, 3]]}], "agents[1].start", "agent 0"),
        ([{"start": [0, 0], "goals": [[1, 0], [2, 1]]}], "agents[0].goals[1]", "obstacle"),
        ([{"start": [0, 0]}], "agents[0]", "missing 'goals'"),
        ([{"start": [0, 0], "goals": []}], "agents[0].goals", "non-empty"),
        ([{"start": [0, 0], "goals": [[1, "a"]]}], "agents[0].goals[0]", "two integers"),
    ],
)
def test_each_task_file_error_names_the_file_the_agent_and_the_field(tmp_path, agents, where, what):
    path, grid = _task_file(tmp_path, agents)
    with pytest.raises(InputError) as e:
        read_tasks(path, grid)
    assert str(e.value).startswith(f"{path}: {where}:") and what in str(e.value)
    assert "\n" not in str(e.value)


def test_an_unreachable_goal_is_named(tmp_path):
    grid = np.zeros((3, 3), dtype=bool)
    grid[:, 1] = True  # a wall splits the map
    write_map(tmp_path / "m.map", grid)
    path = tmp_path / "t.json"
    path.write_text(json.dumps({"map": "m.map", "max_steps": 5, "agents": [{"start": [0, 0], "goals": [[2, 2]]}]}))
    with pytest.raises(InputError, match=r"t.json: agents\[0\].goals\[0\]: \[2, 2\] is unreachable"):
        read_tasks(path, read_map(tmp_path / "m.map"))


# -- the command -------------------------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize(
    "planner, guidance, ranked_by",
    [("pibt", None, "none"), ("lacam", None, "none"), ("lns", None, "congestion"), ("lns", "none", "none"),
     ("primal+shield", None, "congestion"), ("primal+shield", "none", "none"), ("pibt", "congestion", "congestion"),
     ("primal+shield+rescue", None, "congestion")],
)  # fmt: skip
def test_the_command_writes_run_json_in_movingai_coordinates(tmp_path, planner, guidance, ranked_by):
    agents = [{"start": [0, 0], "goals": [[4, 3], [0, 0]]}, {"start": [4, 0], "goals": [[0, 3]]}]
    path, grid = _task_file(tmp_path, agents)
    out = tmp_path / "run.json"
    res = primal("lifelong", "--map", str(tmp_path / "m.map"), "--tasks", str(path), "--planner", planner,
                 *(["--guidance", guidance] if guidance else []), "--no-progress", "--out", str(out))  # fmt: skip
    assert res.returncode == 0, res.stderr
    doc = json.loads(out.read_text())
    assert doc["planner"] == planner and doc["guidance"] == ranked_by
    assert doc["steps"] == 20 and len(doc["paths"]) == 2
    assert all(len(p) == 21 for p in doc["paths"]) and doc["paths"][0][0] == [0, 0]
    tasks = read_tasks(path, grid)
    world_paths = [[movingai_to_world(tuple(c), 4) for c in p] for p in doc["paths"]]
    validate_moves(grid, tasks.starts, world_paths)
    assert doc["goals_reached"] == count_arrivals(world_paths, GoalSequences(tasks.goals))
    assert doc["throughput"] == pytest.approx(sum(doc["goals_reached"]) / 20)
    assert set(doc["step_time_ms"]) == {"median", "p95", "max"} and doc["setup_s"] > 0
    if planner == "primal+shield+rescue":
        assert 0 <= doc["policy_step_share"] <= 1 and doc["repairs"] >= 20 // 4


def test_bad_input_to_the_command_is_one_line_and_exit_2(tmp_path):
    path, _ = _task_file(tmp_path, [{"start": [2, 1], "goals": [[0, 0]]}])
    res = primal("lifelong", "--map", str(tmp_path / "m.map"), "--tasks", str(path), "--planner", "pibt",
                 "--out", str(tmp_path / "r.json"))  # fmt: skip
    assert res.returncode == 2 and res.stderr.strip() == f"{path}: agents[0].start: [2, 1] is an obstacle"
    res = primal("lifelong", "--map", str(tmp_path / "m.map"), "--agents", "0", "--planner", "pibt",
                 "--out", str(tmp_path / "r.json"))  # fmt: skip
    assert res.returncode == 2 and res.stderr.strip() == "--agents: must be at least 1, got 0"
