"""PRIMAL first, LaCAM for the laggards: trigger, execution in the world, bookkeeping.

The policies here are real PrimalNets whose policy head is biased so that the
greedy action is always the same one (STAY, or EAST): they make the stall and
the no-stall cases certain without depending on the trained model's quality.
"""

import numpy as np
import pytest
import torch

from primal.grid import EAST, STAY
from primal.instances import random_instance
from primal.planners.pibt import leader_first_order
from primal.plans import agent_cost, validate_plan
from primal.policy.network import NetConfig, PrimalNet
from primal.policy.rollout import PolicyRunner, run_episode
from primal.rescue import DEFAULT_STALL_STEPS, SHIELD_STALL_STEPS, Progress, policy_step_share, run_with_rescue

SMALL = NetConfig(conv1=8, conv2=16, hidden=32, lstm=16)


def fixed_policy(action: int) -> PolicyRunner:
    torch.manual_seed(0)
    net = PrimalNet(SMALL)
    with torch.no_grad():
        net.policy.weight.zero_()
        net.policy.bias.fill_(0.0)
        net.policy.bias[action] = 5.0
    return PolicyRunner(net)


def check_bookkeeping(res, goals):
    assert len(res.paths[0]) == res.steps + 1
    assert res.policy_steps + sum(r["planned_steps"] for r in res.rescues) == res.steps
    steps = [r["step"] for r in res.rescues]
    assert steps == sorted(steps)
    assert 0.0 <= res.policy_step_share <= 1.0


def test_stalled_policy_is_rescued():
    inst = random_instance(np.random.default_rng(4), 10, 0.2, 8)
    off = sum(s != g for s, g in zip(inst.starts, inst.goals))
    res = run_with_rescue(fixed_policy(STAY), inst.grid, inst.starts, inst.goals, max_steps=256, seed=1, stall_steps=5)
    assert res.solved and res.reason is None and res.on_goal == 8
    validate_plan(inst.grid, inst.starts, inst.goals, res.paths)
    assert len(res.rescues) == 1
    rescue = res.rescues[0]
    assert rescue["step"] == 5 and rescue["agents_off_goal"] == off and rescue["reason"] is None
    assert rescue["planned_steps"] == res.steps - 5 and rescue["runtime_s"] > 0
    check_bookkeeping(res, inst.goals)
    # Every agent's first five steps were the policy's; the rest, until its arrival, planned.
    costs = [agent_cost(p, g) for p, g in zip(res.paths, inst.goals)]
    assert res.policy_step_share == pytest.approx(sum(min(5, c) for c in costs) / sum(costs))


def test_policy_that_solves_alone_is_never_rescued():
    # Every goal lies on the east edge of its agent's row, so "always EAST" solves it.
    grid = np.zeros((4, 6), dtype=bool)
    starts = [(2, 0), (4, 1), (3, 2), (5, 3)]
    goals = [(5, 0), (5, 1), (5, 2), (5, 3)]
    runner = fixed_policy(EAST)
    res = run_with_rescue(runner, grid, starts, goals, max_steps=20, seed=3, stall_steps=10)
    assert res.solved and res.rescues == [] and res.policy_step_share == 1.0 and res.steps == 3
    alone = run_episode(runner, grid, starts, goals, max_steps=20, seed=3)
    assert alone.solved and alone.paths == res.paths  # one stepping loop for both


def test_a_train_of_followers_executes_in_the_world():
    # Four agents in a one-wide corridor, each heading four cells east: the plan
    # moves them as a train, which the world executes only leader first.
    grid = np.zeros((1, 8), dtype=bool)
    starts = [(x, 0) for x in range(4)]
    goals = [(x + 4, 0) for x in range(4)]
    for seed in range(5):  # several random orders of the world, never used by planned steps
        res = run_with_rescue(fixed_policy(STAY), grid, starts, goals, max_steps=50, seed=seed, stall_steps=1)
        assert res.solved and res.steps == 5  # one policy step, then four planned ones
        validate_plan(grid, starts, goals, res.paths)


def test_step_cap_triggers_the_rescue():
    inst = random_instance(np.random.default_rng(6), 10, 0.1, 6)
    res = run_with_rescue(fixed_policy(STAY), inst.grid, inst.starts, inst.goals, max_steps=7, seed=0, stall_steps=100)
    assert res.solved and [r["step"] for r in res.rescues] == [7] and res.policy_steps == 7
    validate_plan(inst.grid, inst.starts, inst.goals, res.paths)


@pytest.mark.slow
def test_horizon_hands_back_to_the_policy():
    inst = random_instance(np.random.default_rng(8), 10, 0.2, 8)
    res = run_with_rescue(
        fixed_policy(STAY), inst.grid, inst.starts, inst.goals, max_steps=60, seed=2, stall_steps=3, horizon=2
    )
    assert res.solved and len(res.rescues) >= 2
    assert all(r["planned_steps"] <= 2 for r in res.rescues[:-1])
    validate_plan(inst.grid, inst.starts, inst.goals, res.paths)
    check_bookkeeping(res, inst.goals)


def test_unsolvable_instance_reports_no_solution():
    grid = np.zeros((1, 4), dtype=bool)
    res = run_with_rescue(fixed_policy(STAY), grid, [(0, 0), (1, 0)], [(1, 0), (0, 0)], max_steps=50, stall_steps=2)
    assert not res.solved and res.reason == "no_solution" and res.steps == 2
    assert res.rescues[0]["reason"] == "no_solution" and res.rescues[0]["planned_steps"] == 0


def test_leader_first_order_and_rotations():
    before = [(0, 0), (1, 0), (2, 0), (5, 5)]
    after = [(1, 0), (2, 0), (3, 0), (5, 5)]
    order = leader_first_order(before, after)
    assert order.index(2) < order.index(1) < order.index(0)
    assert leader_first_order([(0, 0), (1, 0), (1, 1), (0, 1)], [(1, 0), (1, 1), (0, 1), (0, 0)]) is None


def test_policy_step_share_counts_until_final_arrival():
    goals = [(2, 0), (0, 1)]
    paths = [[(0, 0), (1, 0), (2, 0), (2, 0)], [(0, 1), (1, 1), (0, 1), (0, 1)]]
    # Agent 0 arrives at t=2, agent 1 leaves its goal and is back at t=2: 4 agent-steps.
    assert policy_step_share(paths, goals, [True, False, False]) == pytest.approx(2 / 4)
    assert policy_step_share([[(2, 0)]], [(2, 0)], []) == 1.0


def solve_with_a_still_policy(tmp_path, planner: str, *options: str, instance=(9, 12, 0.2, 10)) -> dict:
    """``primal solve`` on a random instance (seed, side, density, agents; by default 12x12) with a policy that
    always stays: its PLAN.json, validated."""
    import json

    from primal.cli import main
    from primal.grid import movingai_to_world
    from primal.movingai import write_map, write_scen
    from primal.policy.model_io import save_model

    seed, side, density, agents = instance
    inst = random_instance(np.random.default_rng(seed), side, density, agents)
    write_map(tmp_path / "m.map", inst.grid)
    write_scen(tmp_path / "m.scen", "m.map", inst.grid, inst.starts, inst.goals)
    save_model(tmp_path / "stay.safetensors", fixed_policy(STAY).net)
    out = tmp_path / "PLAN.json"
    files = ["--map", str(tmp_path / "m.map"), "--scen", str(tmp_path / "m.scen"), "--out", str(out)]
    model = ["--model", str(tmp_path / "stay.safetensors")]
    assert main(["solve", *files, "--planner", planner, *model, "--time-limit", "20", *options]) == 0
    doc = json.loads(out.read_text())
    assert doc["planner"] == planner and doc["solved"]
    h = inst.grid.shape[0]
    paths = [[movingai_to_world(tuple(c), h) for c in p] for p in doc["paths"]]
    validate_plan(inst.grid, inst.starts, inst.goals, paths)
    return doc


@pytest.mark.parametrize("planner", ["lacam", "primal+rescue"])
def test_primal_solve_writes_the_plan(tmp_path, planner):
    doc = solve_with_a_still_policy(tmp_path, planner, "--stall-steps", "4")
    if planner == "primal+rescue":
        assert [r["step"] for r in doc["rescues"]] == [4] and 0.0 < doc["policy_step_share"] < 1.0
    else:
        assert "rescues" not in doc and "policy_step_share" not in doc


def test_the_rescue_waits_its_planners_default_stall(tmp_path):
    from primal.grid import movingai_to_world
    from primal.movingai import read_map, read_scen

    doc = solve_with_a_still_policy(tmp_path, "primal+rescue")
    assert doc["rescues"][0]["step"] == DEFAULT_STALL_STEPS
    # Through the shield even a policy that always asks to stay gets closer (the cells nearer its goal rank
    # first), so a team stalls only where the shield circles: on this crowded 8x8 map, after some progress.
    # The rescue comes sooner there: a crowd circles rather than deadlocks.
    doc = solve_with_a_still_policy(tmp_path, "primal+shield+rescue", instance=(9, 8, 0.35, 10))
    grid = read_map(str(tmp_path / "m.map"))
    goals = [t.goal for t in read_scen(str(tmp_path / "m.scen"), grid)]
    paths = [[movingai_to_world(tuple(c), grid.shape[0]) for c in p] for p in doc["paths"]]
    progress = Progress(grid, SHIELD_STALL_STEPS)
    progress.restart(0, [p[0] for p in paths], goals)
    first_stall = next(t for t in range(1, len(paths[0])) if progress.stalled(t, [p[t] for p in paths], goals))
    assert doc["rescues"][0]["step"] == first_stall > SHIELD_STALL_STEPS


def test_a_long_walk_is_progress_and_pacing_is_a_stall():
    # A corridor 40 long: the agent walks east for 39 steps without arriving, then paces.
    grid = np.zeros((1, 40), dtype=bool)
    goal = [(39, 0)]
    by_distance, by_arrivals = Progress(grid, stall_steps=8), Progress(grid, stall_steps=8, mode="arrivals")
    for p in (by_distance, by_arrivals):
        p.restart(0, [(0, 0)], goal)
    walk = [by_distance.stalled(t, [(t, 0)], goal) for t in range(1, 39)]
    arrivals = [by_arrivals.stalled(t, [(t, 0)], goal) for t in range(1, 39)]
    assert not any(walk) and arrivals.index(True) == 7  # arrivals alone call the walk a stall at step 8
    pacing = [by_distance.stalled(t, [(37 + t % 2, 0)], goal) for t in range(39, 60)]
    assert pacing.index(True) == 7  # step 46: 8 steps after the last new low (step 38, one cell away)
    # A changed team measures from its own state.
    by_distance.restart(60, [(10, 0)], goal)
    assert not by_distance.stalled(61, [(10, 0)], goal) and by_distance.stalled(68, [(10, 0)], goal)


def test_the_agent_rule_calls_one_pacing_agent_a_stall_while_the_team_moves():
    # Two corridors 40 long: agent 0 walks east all along its own, agent 1 paces at its start.
    grid = np.zeros((3, 40), dtype=bool)
    grid[1, :] = True
    goals = [(39, 0), (39, 2)]
    team, agent = Progress(grid, stall_steps=8), Progress(grid, stall_steps=8, mode="agent")
    for p in (team, agent):
        p.restart(0, [(0, 0), (5, 2)], goals)
    states = [[(t, 0), (5 + t % 2, 2)] for t in range(1, 39)]
    assert not any(team.stalled(t, s, goals) for t, s in enumerate(states, 1))
    assert [agent.stalled(t, s, goals) for t, s in enumerate(states, 1)].index(True) == 8  # step 9: 8 after its low
    # An agent on its goal is never stuck; a rescue starts every agent's count afresh.
    agent.restart(40, [(39, 0), (6, 2)], goals)
    assert not any(agent.stalled(t, [(39, 0), (7, 2)], goals) for t in range(41, 48))
    assert agent.stalled(49, [(39, 0), (7, 2)], goals)
    with pytest.raises(ValueError, match="progress mode"):
        Progress(grid, 8, mode="distance")
