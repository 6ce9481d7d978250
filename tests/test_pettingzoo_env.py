"""The core world as a PettingZoo ParallelEnv: PettingZoo's own API and seed tests, the paper's rules and rewards."""

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test

from primal.grid import DELTAS, STAY
from primal.instances import TrainingDistribution
from primal.pettingzoo_env import PrimalEnv
from primal.planners.astar import distance_cache
from primal.world import Rewards

SMALL = TrainingDistribution(sizes=(10,), size_weights=(1.0,))


@pytest.mark.parametrize("lifelong", [False, True])
def test_pettingzoo_api(lifelong):
    parallel_api_test(PrimalEnv(4, SMALL, max_steps=40, lifelong=lifelong, blocking=False), num_cycles=60)


def test_pettingzoo_seeding():
    parallel_seed_test(lambda: PrimalEnv(4, SMALL, max_steps=30, blocking=False), num_cycles=30)


def test_observations_are_the_policys_and_masked_moves_fail_with_the_collision_penalty():
    env = PrimalEnv(6, SMALL, max_steps=50, path_channel=True)
    obs, infos = env.reset(seed=3)
    assert obs["agent_0"]["maps"].shape == (5, 10, 10) and obs["agent_0"]["goal"].shape == (3,)
    world = env.world
    masks = {a: obs[a]["action_mask"] for a in env.agents}
    masked = {a: int(np.flatnonzero(m == 0)[0]) for a, m in masks.items() if m.min() == 0}
    assert masked, "some agent in a 10x10 world of 6 has a move it may not take"
    before = world.positions.copy()
    actions = {a: masked.get(a, STAY) for a in env.agents}
    _, rewards, *_ = env.step(actions)
    for i, a in enumerate(env.possible_agents):
        if a in masked:
            assert (world.positions[i] == before[i]).all()
            assert rewards[a] <= Rewards().collision


def test_a_lifelong_agent_takes_the_finish_reward_and_its_next_goal_on_each_arrival():
    env = PrimalEnv(1, SMALL, max_steps=200, lifelong=True, blocking=False)
    obs, _ = env.reset(seed=1)
    world = env.world
    cache = distance_cache(world.grid)
    arrivals = 0
    while env.agents:
        d = cache.dist(cache.index(tuple(world.goals[0])))
        # along a shortest path, among the moves the mask allows
        allowed = np.flatnonzero(obs["agent_0"]["action_mask"])
        best = min(allowed, key=lambda a: d[cache.index(tuple(world.positions[0] + DELTAS[a]))])
        obs, rewards, terms, truncs, infos = env.step({"agent_0": int(best)})
        if infos["agent_0"]["goals_reached"] > arrivals:
            arrivals += 1
            assert rewards["agent_0"] == pytest.approx(Rewards().move + Rewards().finish)
            assert tuple(world.goals[0]) != tuple(world.positions[0])
        assert not terms["agent_0"]
    assert arrivals >= 5 and truncs["agent_0"]
