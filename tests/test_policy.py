"""The PRIMAL network, model files (safe loading, clear errors) and the policy runner."""

import pickle
from pathlib import Path

import numpy as np
import pytest
import torch

from primal.errors import InputError
from primal.instances import random_instance
from primal.policy.model_io import (
    MODEL_FILE,
    SHIELD_MODEL_FILE,
    average_models,
    default_model_path,
    load_model,
    save_model,
)
from primal.policy.network import NetConfig, PrimalNet, count_parameters
from primal.policy.rollout import PolicyRunner, paper_step_cap, run_episode

SMALL = NetConfig(conv1=8, conv2=16, hidden=32, lstm=16)


def test_paper_network_size_and_shapes():
    assert count_parameters(PrimalNet()) == 4_917_931  # the paper's widths
    assert count_parameters(PrimalNet(NetConfig(conv1=32, conv2=64, hidden=128, lstm=128))) == 307_915
    net = PrimalNet(SMALL)
    logits, value, blocking, (h, c) = net(torch.zeros(3, 4, 10, 10), torch.zeros(3, 3), net.initial_state(3))
    assert logits.shape == (3, 5) and value.shape == (3,) and blocking.shape == (3,) and h.shape == (3, 16)


def test_sequence_unroll_equals_step_by_step():
    torch.manual_seed(0)
    net = PrimalNet(SMALL)
    maps, vecs = torch.rand(6, 2, 4, 10, 10), torch.rand(6, 2, 3)
    seq_logits, _, _, _ = net.forward_sequence(maps, vecs, net.initial_state(2))
    state = net.initial_state(2)
    for t in range(6):
        logits, _, _, state = net(maps[t], vecs[t], state)
        torch.testing.assert_close(logits, seq_logits[t])


def test_a_reset_zeroes_the_recurrent_state_before_its_step():
    """A lifelong robot handed a new goal acts from a zero LSTM state: the learner's unroll with ``reset``
    must match acting step by step with those rows zeroed."""
    torch.manual_seed(2)
    net = PrimalNet(SMALL)
    maps, vecs = torch.rand(6, 3, 4, 10, 10), torch.rand(6, 3, 3)
    reset = torch.zeros(6, 3)
    reset[2, 1] = reset[4, 0] = reset[4, 2] = 1.0
    seq_logits, _, _, _ = net.forward_sequence(maps, vecs, net.initial_state(3), reset=reset)
    state = net.initial_state(3)
    for t in range(6):
        fresh = reset[t].unsqueeze(1) > 0
        state = tuple(torch.where(fresh, torch.zeros_like(s), s) for s in state)
        logits, _, _, state = net(maps[t], vecs[t], state)
        torch.testing.assert_close(logits, seq_logits[t])
    plain, _, _, _ = net.forward_sequence(maps, vecs, net.initial_state(3))
    assert not torch.allclose(plain[2, 1], seq_logits[2, 1])  # the reset took effect
    torch.testing.assert_close(plain[:, :, :][:2], seq_logits[:2])


def test_save_load_round_trip(tmp_path):
    torch.manual_seed(1)
    net = PrimalNet(SMALL)
    save_model(tmp_path / "m.safetensors", net, {"observation": {"distance_cap": 75.0}})
    loaded, meta = load_model(tmp_path / "m.safetensors")
    assert loaded.config == SMALL and meta["observation"]["distance_cap"] == 75.0
    x = (torch.rand(2, 4, 10, 10), torch.rand(2, 3))
    torch.testing.assert_close(net(*x, net.initial_state(2))[0], loaded(*x, loaded.initial_state(2))[0])


def test_the_shield_planners_default_to_the_model_trained_under_the_shield(monkeypatch):
    monkeypatch.delenv("PRIMAL_MODEL", raising=False)
    one_shot, shielded = default_model_path(), default_model_path(shield=True)
    assert one_shot.name == MODEL_FILE and one_shot.is_file()
    assert shielded == one_shot.with_name(SHIELD_MODEL_FILE) and shielded.is_file()
    assert load_model(shield=True)[1]["training"] != load_model()[1]["training"]
    monkeypatch.setenv("PRIMAL_MODEL", "/elsewhere/m.safetensors")  # one named model serves every planner
    assert default_model_path() == default_model_path(shield=True) == Path("/elsewhere/m.safetensors")


def test_model_file_errors(tmp_path):
    with pytest.raises(InputError, match="model file not found"):
        load_model(tmp_path / "missing.safetensors")
    good = tmp_path / "m.safetensors"
    save_model(good, PrimalNet(SMALL))
    data = good.read_bytes()
    (tmp_path / "cut.safetensors").write_bytes(data[: len(data) // 2])
    with pytest.raises(InputError, match="cut.safetensors"):
        load_model(tmp_path / "cut.safetensors")
    # Weights of one width under the config of another.
    other = PrimalNet(NetConfig(conv1=8, conv2=16, hidden=64, lstm=16))
    save_model(tmp_path / "wrong.safetensors", other)
    raw = (tmp_path / "wrong.safetensors").read_bytes()
    patched = raw.replace(b'\\"hidden\\": 64', b'\\"hidden\\": 32')
    assert patched != raw
    (tmp_path / "wrong.safetensors").write_bytes(patched)
    with pytest.raises(InputError, match=r"has shape .* config needs"):
        load_model(tmp_path / "wrong.safetensors")


class _Boom:
    def __reduce__(self):
        import os

        return (os.system, (f"touch {MARKER}",))


MARKER = None


def test_pickle_is_never_executed(tmp_path):
    global MARKER
    MARKER = tmp_path / "pwned"
    evil = tmp_path / "evil.safetensors"
    evil.write_bytes(pickle.dumps(_Boom()))
    with pytest.raises(InputError, match="not a readable safetensors model"):
        load_model(evil)
    torch.save({"x": _Boom()}, tmp_path / "evil.pt")
    with pytest.raises(InputError):
        load_model(tmp_path / "evil.pt")
    assert not MARKER.exists()


@pytest.mark.slow
def test_runner_keeps_state_per_robot_and_sampling_is_per_robot_step():
    torch.manual_seed(2)
    net = PrimalNet(SMALL)
    rng = np.random.default_rng(0)
    maps = rng.random((2, 4, 10, 10)).astype(np.float32)
    vecs = rng.random((2, 3)).astype(np.float32)
    both = PolicyRunner(net, mode="sample", seed=7)
    one_a, one_b = PolicyRunner(net, mode="sample", seed=7), PolicyRunner(net, mode="sample", seed=7)
    for step in range(5):
        acts, probs = both.decide(["a", "b"], maps, vecs, step=step)
        a, pa = one_a.decide(["a"], maps[:1], vecs[:1], step=step)
        b, pb = one_b.decide(["b"], maps[1:], vecs[1:], step=step)
        assert acts.tolist() == [a[0], b[0]]
        np.testing.assert_allclose(probs, np.concatenate([pa, pb]), rtol=1e-5, atol=1e-6)
    # The recurrent state moves the decision: a fresh runner gives other probabilities at step 5.
    _, later = both.decide(["a"], maps[:1], vecs[:1])
    _, fresh = PolicyRunner(net).decide(["a"], maps[:1], vecs[:1])
    assert not np.allclose(later, fresh)


def test_sampling_temperature_sharpens_the_distribution_and_comes_with_the_model(tmp_path):
    torch.manual_seed(5)
    net = PrimalNet(SMALL)
    rng = np.random.default_rng(1)
    maps, vecs = rng.random((3, 4, 10, 10)).astype(np.float32), rng.random((3, 3)).astype(np.float32)
    _, full = PolicyRunner(net, mode="sample").decide([0, 1, 2], maps, vecs)
    _, sharp = PolicyRunner(net, mode="sample", temperature=0.5).decide([0, 1, 2], maps, vecs)
    np.testing.assert_allclose(sharp, full**2 / (full**2).sum(axis=1, keepdims=True), rtol=1e-4, atol=1e-6)
    # Greedy decisions and their probabilities are the network's own, whatever the temperature.
    _, greedy = PolicyRunner(net, mode="greedy", temperature=0.5).decide([0, 1, 2], maps, vecs)
    np.testing.assert_allclose(greedy, full, rtol=1e-5, atol=1e-7)
    save_model(tmp_path / "m.safetensors", net, {"decision_mode": "sample", "temperature": 0.5})
    assert PolicyRunner.from_file(tmp_path / "m.safetensors").rule.temperature == 0.5
    assert PolicyRunner.from_file(tmp_path / "m.safetensors", temperature=1.0).rule.temperature == 1.0
    with pytest.raises(ValueError, match="temperature"):
        PolicyRunner(net, mode="sample", temperature=0.0)


def test_agents_with_no_obstacle_in_view_draw_at_their_own_temperature(tmp_path):
    from primal.observation import AGENTS, OBSTACLES

    torch.manual_seed(5)
    net = PrimalNet(SMALL)
    rng = np.random.default_rng(2)
    maps, vecs = np.zeros((3, 4, 10, 10), dtype=np.float32), rng.random((3, 3)).astype(np.float32)
    maps[:, 2, 7, 8] = 1.0  # every agent sees its goal; agent 0 nothing else (a clear view)
    maps[1, AGENTS, 2, 3] = 1.0  # agent 1 sees another agent: still open floor
    maps[2, OBSTACLES, 0, :] = 1.0  # agent 2 sees a wall
    _, full = PolicyRunner(net, mode="sample").decide([0, 1, 2], maps, vecs)
    _, mixed = PolicyRunner(net, mode="sample", temperature_clear=0.5).decide([0, 1, 2], maps, vecs)
    np.testing.assert_allclose(
        mixed[:2], full[:2] ** 2 / (full[:2] ** 2).sum(axis=1, keepdims=True), rtol=1e-4, atol=1e-6
    )
    np.testing.assert_allclose(mixed[2], full[2], rtol=1e-5, atol=1e-7)
    save_model(
        tmp_path / "m.safetensors", net, {"decision_mode": "sample", "temperature": 0.8, "temperature_clear": 0.3}
    )
    runner = PolicyRunner.from_file(tmp_path / "m.safetensors")
    assert (runner.rule.temperature, runner.rule.clear) == (0.8, 0.3)
    assert PolicyRunner(net, {"temperature": 0.8}).rule.clear == 0.8  # none given: the general one
    with pytest.raises(ValueError, match="temperature_clear"):
        PolicyRunner(net, mode="sample", temperature_clear=1.5)


def test_agents_on_their_goal_draw_at_their_own_temperature(tmp_path):
    from primal.observation import OBSTACLES

    torch.manual_seed(6)
    net = PrimalNet(SMALL)
    rng = np.random.default_rng(3)
    maps, vecs = np.zeros((3, 4, 10, 10), dtype=np.float32), rng.random((3, 3)).astype(np.float32) + 0.5
    maps[:, OBSTACLES, 0, :] = 1.0  # walls in every view: the general temperature applies
    vecs[0] = vecs[2] = 0.0  # agents 0 and 2 stand on their goals (goal distance 0)
    maps[2, OBSTACLES] = 0.0  # agent 2's view is clear too: on goal wins
    _, full = PolicyRunner(net, mode="sample").decide([0, 1, 2], maps, vecs)
    _, mixed = PolicyRunner(net, mode="sample", temperature_clear=0.5, temperature_goal=0.25).decide(
        [0, 1, 2], maps, vecs
    )
    sharp = full[[0, 2]] ** 4 / (full[[0, 2]] ** 4).sum(axis=1, keepdims=True)
    np.testing.assert_allclose(mixed[[0, 2]], sharp, rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(mixed[1], full[1], rtol=1e-5, atol=1e-7)
    save_model(tmp_path / "m.safetensors", net, {"decision_mode": "sample", "temperature_goal": 0.3})
    assert PolicyRunner.from_file(tmp_path / "m.safetensors").rule.temperature_goal == 0.3
    assert PolicyRunner(net, mode="sample").rule.temperature_goal is None  # none given: the view's temperature
    with pytest.raises(ValueError, match="temperature_goal"):
        PolicyRunner(net, mode="sample", temperature_goal=0.0)


def test_the_goal_temperature_with_a_radius_holds_only_while_no_agent_that_near_is_off_its_goal(tmp_path):
    from primal.observation import AGENTS, OBSTACLES, OTHER_GOALS

    torch.manual_seed(8)
    net = PrimalNet(SMALL)
    maps, vecs = np.zeros((4, 4, 10, 10), dtype=np.float32), np.zeros((4, 3), dtype=np.float32)  # all on their goals
    maps[:, OBSTACLES, 0, :] = 1.0  # walls in every view: the general temperature applies unless settled
    maps[1, AGENTS, 5, 6] = 1.0  # next to agent 1 (it sits at view cell 5, 5), off any goal: agent 1 is not settled
    maps[2, [AGENTS, OTHER_GOALS], 4, 5] = 1.0  # next to agent 2, on a goal: agent 2 is settled
    maps[3, AGENTS, 5, 7] = 1.0  # off any goal but two steps from agent 3: out of reach of radius 1
    _, full = PolicyRunner(net, mode="sample").decide([0, 1, 2, 3], maps, vecs)
    _, mixed = PolicyRunner(net, mode="sample", temperature_goal=0.5, goal_radius=1).decide([0, 1, 2, 3], maps, vecs)
    sharp = full**2 / (full**2).sum(axis=1, keepdims=True)
    np.testing.assert_allclose(mixed[[0, 2, 3]], sharp[[0, 2, 3]], rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(mixed[1], full[1], rtol=1e-5, atol=1e-7)
    _, wider = PolicyRunner(net, mode="sample", temperature_goal=0.5, goal_radius=2).decide([0, 1, 2, 3], maps, vecs)
    np.testing.assert_allclose(wider[3], full[3], rtol=1e-5, atol=1e-7)
    save_model(tmp_path / "m.safetensors", net, {"decision_mode": "sample", "temperature_goal": 0.3, "goal_radius": 1})
    assert PolicyRunner.from_file(tmp_path / "m.safetensors").rule.goal_radius == 1
    for bad in (0, 5):
        with pytest.raises(ValueError, match="goal_radius"):
            PolicyRunner(net, mode="sample", temperature_goal=0.3, goal_radius=bad)


def test_an_agent_on_its_goal_that_blocks_gives_way_while_it_has_another_move(tmp_path):
    torch.manual_seed(7)
    net = PrimalNet(SMALL)
    with torch.no_grad():
        net.policy.bias[:] = torch.tensor([6.0, 0.0, 0.0, 0.0, 0.0])  # mostly stay
        net.blocking.bias.fill_(9.0)  # predicts "blocking" for every agent
    rng = np.random.default_rng(5)
    maps, vecs = rng.random((3, 4, 10, 10)).astype(np.float32), rng.random((3, 3)).astype(np.float32) + 0.5
    vecs[0] = vecs[1] = 0.0  # agents 0 and 1 on their goals; agent 2 is not
    valid = np.ones((3, 5), dtype=bool)
    valid[1, 1:] = False  # agent 1 has no move but to stay
    plain = PolicyRunner(net, mode="greedy", action_filter="valid")
    acts, full = plain.decide([0, 1, 2], maps, vecs, valid=valid)
    assert acts.tolist() == [0, 0, 0]
    giving = PolicyRunner(net, mode="greedy", action_filter="valid", yield_blocking=0.5)
    acts, probs = giving.decide([0, 1, 2], maps, vecs, valid=valid)
    assert acts[0] != 0 and acts[1:].tolist() == [0, 0]
    np.testing.assert_allclose(probs[0], np.r_[0.0, full[0, 1:] / full[0, 1:].sum()], rtol=1e-5)
    np.testing.assert_allclose(probs[1:], full[1:], rtol=1e-6)
    with torch.no_grad():
        net.blocking.bias.fill_(-9.0)  # nobody blocks: the rule changes nothing
    np.testing.assert_allclose(
        giving.decide([0, 1, 2], maps, vecs, valid=valid)[1],
        plain.decide([0, 1, 2], maps, vecs, valid=valid)[1],
        rtol=1e-6,
    )
    save_model(tmp_path / "m.safetensors", net, {"yield_blocking": 0.2})
    assert PolicyRunner.from_file(tmp_path / "m.safetensors").rule.yield_blocking == 0.2
    assert PolicyRunner(net).rule.yield_blocking is None
    with pytest.raises(ValueError, match="yield_blocking"):
        PolicyRunner(net, yield_blocking=1.0)


def _corridor_view():
    """A view walled but for an east-west corridor through the agent (view row 5) and a pocket north of it."""
    from primal.observation import OBSTACLES

    maps = np.zeros((1, 4, 10, 10), dtype=np.float32)
    maps[0, OBSTACLES] = 1.0
    maps[0, OBSTACLES, 5, :] = 0.0
    maps[0, OBSTACLES, 6, 5] = 0.0  # the pocket: view row 6 is one step north of the agent
    return maps


def test_passage_cuts_find_the_agent_that_holds_the_only_way_between_a_waiting_agent_and_a_free_goal():
    from primal.grid import EAST, NORTH
    from primal.observation import AGENTS, OTHER_GOALS
    from primal.policy.rollout import passage_cuts

    maps = np.repeat(_corridor_view(), 5, axis=0)
    maps[:, AGENTS, 5, 2] = 1.0  # an agent three cells west
    maps[0, OTHER_GOALS, 5, 8] = 1.0  # view 0: a free goal east of the agent: it holds the passage
    maps[1, OTHER_GOALS, 5, 1] = 1.0  # view 1: the free goal is on the waiting agent's side
    maps[2, OTHER_GOALS, 5, 2] = 1.0  # view 2: the agent west stands on a goal: no one waits
    maps[2, OTHER_GOALS, 5, 8] = 1.0
    maps[3, OTHER_GOALS, 6, 5] = 1.0  # view 3: the free goal is in the pocket
    maps[4, OTHER_GOALS, 5, 8] = 1.0  # view 4: as view 0, but the corridor is open round the agent
    maps[4, 0, 4, 4:7] = maps[4, 0, 6, 4:7] = 0.0
    cut, away = passage_cuts(maps)
    assert cut.tolist() == [True, False, False, True, False]
    assert np.flatnonzero(away[0]).tolist() == [NORTH, EAST]  # into the pocket or on east, not towards the agent
    assert np.flatnonzero(away[3]).tolist() == [NORTH, EAST]


def test_an_agent_on_its_goal_that_holds_the_passage_gives_way_stepping_aside(tmp_path):
    from primal.grid import NORTH, STAY, WEST
    from primal.observation import AGENTS, OTHER_GOALS

    torch.manual_seed(9)
    net = PrimalNet(SMALL)
    with torch.no_grad():
        net.policy.bias[:] = torch.tensor([6.0, 0.0, 0.0, 0.0, 3.0])  # mostly stay, else west
    maps = np.repeat(_corridor_view(), 2, axis=0)
    maps[:, AGENTS, 5, 2] = 1.0
    maps[:, OTHER_GOALS, 5, 8] = 1.0
    vecs = np.zeros((2, 3), dtype=np.float32)
    vecs[1] = (1.0, 0.0, 3.0)  # agent 1 is off its goal: the rule leaves it be
    valid = np.zeros((2, 5), dtype=bool)
    valid[:, [STAY, NORTH, 2, WEST]] = True
    plain = PolicyRunner(net, mode="greedy", action_filter="valid")
    acts, full = plain.decide([0, 1], maps, vecs, valid=valid)
    assert acts.tolist() == [STAY, STAY]
    giving = PolicyRunner(net, mode="greedy", action_filter="valid", yield_passage=True)
    acts, probs = giving.decide([0, 1], maps, vecs, valid=valid)
    assert acts[1] == STAY and probs[0, [STAY, WEST]].sum() == 0.0 and probs[0].sum() == pytest.approx(1.0)
    np.testing.assert_allclose(probs[1], full[1], rtol=1e-6)
    save_model(tmp_path / "m.safetensors", net, {"yield_passage": True})
    assert PolicyRunner.from_file(tmp_path / "m.safetensors").rule.yield_passage and not plain.rule.yield_passage


def test_averaging_models_of_different_networks_fails_naming_the_file(tmp_path):
    save_model(tmp_path / "a.safetensors", PrimalNet(SMALL))
    save_model(tmp_path / "b.safetensors", PrimalNet(NetConfig(conv1=8, conv2=16, hidden=32, lstm=8)))
    with pytest.raises(InputError, match="b.safetensors.*differs"):
        average_models([tmp_path / "a.safetensors", tmp_path / "b.safetensors"])
    with pytest.raises(InputError, match="no model files"):
        average_models([])


@pytest.mark.slow
def test_episode_paths_follow_the_rules():
    inst = random_instance(np.random.default_rng(3), 10, 0.2, 4)
    runner = PolicyRunner(PrimalNet(SMALL), mode="sample", seed=0)
    res = run_episode(runner, inst.grid, inst.starts, inst.goals, max_steps=30, seed=1)
    assert res.steps <= 30 and all(len(p) == res.steps + 1 for p in res.paths)
    for t in range(1, res.steps + 1):
        cells = [p[t] for p in res.paths]
        assert len(set(cells)) == len(cells)
        for p in res.paths:
            assert abs(p[t][0] - p[t - 1][0]) + abs(p[t][1] - p[t - 1][1]) <= 1
            assert not inst.grid[p[t][1], p[t][0]]


def test_paper_step_caps():
    assert [paper_step_cap(s) for s in (10, 40, 80, 160)] == [256, 256, 384, 512]


def test_valid_action_filter_never_picks_an_invalid_move():
    from primal.world import GridWorld, valid_action_masks

    torch.manual_seed(4)
    net = PrimalNet(SMALL)
    with torch.no_grad():
        net.policy.bias[:] = torch.tensor([-9.0, 9.0, -9.0, -9.0, -9.0])  # always NORTH if allowed
    grid = np.zeros((3, 3), dtype=bool)
    grid[2, 0] = True  # north of (0, 1)
    world = GridWorld(grid, [(0, 1), (1, 1)], [(2, 2), (2, 0)])
    valid = world.valid_action_masks()
    assert valid[0].tolist() == [True, False, False, True, False]  # north is an obstacle, east is agent 1
    for mode in ("greedy", "sample"):
        runner = PolicyRunner(net, mode=mode, seed=1, action_filter="valid")
        maps, vecs = ObservationBuilderFor(grid).build(world.positions, world.goals)
        acts, probs = runner.decide([0, 1], maps, vecs, step=0, valid=valid)
        assert valid[np.arange(2), acts].all() and np.allclose(probs[~valid], 0.0)
        assert acts[1] == 1  # agent 1 may go north
    # The filter forbids going straight back, like the training world.
    mask = valid_action_masks(grid, np.array([[1, 1]]), np.array([[1, 0]]))
    assert mask[0].tolist() == [True, True, True, False, True]
    unfiltered = PolicyRunner(net, mode="greedy")
    assert (
        unfiltered.rule.action_filter == "none"
        and unfiltered.decide([0], maps[:1], vecs[:1], valid=valid[:1])[0][0] == 1
    )


def ObservationBuilderFor(grid):
    from primal.observation import ObservationBuilder

    return ObservationBuilder(grid, distance_cap=75.0)


@pytest.mark.slow
@pytest.mark.parametrize(
    "config",
    [None, SMALL, NetConfig(conv1=8, conv2=16, hidden=32, lstm=16, fov=11), NetConfig()],
    ids=["shipped", "small", "fov11", "paper"],
)
def test_blocked_convolutions_decide_as_the_plain_path(config):
    """The oneDNN blocked path (the default for batches of 2+) against the plain one, over steps with LSTM state."""
    from primal.policy.rollout import BLOCKED_MIN_BATCH
    from primal.world import GridWorld

    if config is None:
        net, meta = load_model()
    else:
        torch.manual_seed(5)
        net, meta = PrimalNet(config), {"observation": {"distance_cap": 75.0}}
        with torch.no_grad():  # a fresh net's policy is near uniform: sharpen it so that small feature errors show
            net.policy.weight.mul_(50.0)
    inst = random_instance(np.random.default_rng(6), 20, 0.2, 16 if config == NetConfig() else 48)
    keys = [f"r{i}" for i in range(len(inst.starts))]
    plain = PolicyRunner(net, meta, mode="sample", seed=3, blocked=False)
    blocked = PolicyRunner(net, meta, mode="sample", seed=3)
    assert blocked.blocked and len(keys) >= BLOCKED_MIN_BATCH
    world = GridWorld(inst.grid, inst.starts, inst.goals, rng=np.random.default_rng(0))
    builder = plain.observation_builder(inst.grid)
    moved = 0
    for step in range(4):
        maps, vecs = builder.build(world.positions, world.goals)
        acts, probs = plain.decide(keys, maps, vecs, step=step)
        fast_acts, fast_probs = blocked.decide(keys, maps, vecs, step=step)
        np.testing.assert_allclose(fast_probs, probs, rtol=0, atol=1e-5)
        assert fast_acts.tolist() == acts.tolist()
        moved += int((acts != 0).sum())
        assert probs.max() > 0.3  # not uniform (0.2)
        world.step(acts)
    assert moved > 0  # the observations change from step to step


def test_blocked_path_reads_the_current_weights_and_refuses_autograd():
    from primal.policy.network import BLOCKED_CHUNK

    torch.manual_seed(7)
    net = PrimalNet(SMALL)
    maps = (torch.rand(2 * BLOCKED_CHUNK + 5, 4, 10, 10) < 0.2).float()  # in parts, the last one short
    with torch.no_grad():
        before = net.conv_blocked(maps)
        net.conv[0].bias += 1.0  # in place, as an optimiser step: the trainer's runner shares its net
        torch.testing.assert_close(net.conv_blocked(maps), net.conv(maps), rtol=0, atol=1e-6)
        assert not torch.allclose(before, net.conv(maps))
    with pytest.raises(RuntimeError, match="inference only"):
        net.conv_blocked(maps)
