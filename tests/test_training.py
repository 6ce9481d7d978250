"""`primal train` end to end on a tiny network: imitation and RL rounds, checkpoints, resume, curves."""

import csv
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from primal.grid import DELTAS
from primal.instances import TrainingDistribution
from primal.policy.model_io import load_model
from primal.training.demos import expert_demo, load_shard, save_shard

ROOT = Path(__file__).resolve().parents[1]


def make_shard(path, count=6):
    rng = np.random.default_rng(0)
    dist = TrainingDistribution(sizes=(10,), size_weights=(1.0,), num_agents=4)
    demos = []
    while len(demos) < count:
        d = expert_demo(rng, dist, epsilon=2.0, time_limit=2.0, max_steps=64)
        if d is not None:
            demos.append(d)
    save_shard(path, demos)
    return demos


def test_demo_shards_round_trip(tmp_path):
    demos = make_shard(tmp_path / "d.npz", count=3)
    back = load_shard(tmp_path / "d.npz")
    for a, b in zip(demos, back):
        np.testing.assert_array_equal(a.grid, b.grid)
        np.testing.assert_array_equal(a.paths, b.paths)
        np.testing.assert_array_equal(a.goals, b.goals)
        # The expert's actions replay its path exactly.
        from primal.grid import DELTAS

        np.testing.assert_array_equal(a.paths[:-1] + DELTAS[a.actions()], a.paths[1:])


def run_train(config, run_dir, *extra):
    return subprocess.run(
        [
            sys.executable,
            "-m",
            "primal.cli",
            "train",
            "--config",
            str(config),
            "--run-dir",
            str(run_dir),
            "--no-progress",
            *extra,
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )


@pytest.mark.slow
def test_train_resume_and_curves(tmp_path):
    (tmp_path / "demos").mkdir()
    make_shard(tmp_path / "demos" / "d.npz")
    cfg = {
        "seed": 3,
        "net": {"conv1": 8, "conv2": 8, "goal_features": 4, "hidden": 16, "lstm": 8},
        "sizes": [10],
        "size_weights": [1.0],
        "num_agents": 4,
        "num_envs": 2,
        "episode_length": 16,
        "update_every": 8,
        "imitation_probability": 0.5,
        "imitation_warmup_rounds": 1,
        "imitation_batch": 3,
        "demo_dirs": [str(tmp_path / "demos")],
        "demo_workers": 0,
        "rounds": 4,
        "checkpoint_every": 2,
        "eval_every": 4,
        "eval_instances": 1,
        "eval_cells": [[10, 0.2, 2], ["maze", 16, 2]],
        "learning_rate": 1e-3,
        "keep_snapshots": True,
    }
    (tmp_path / "c.yaml").write_text(yaml.safe_dump(cfg))
    run = tmp_path / "run"
    r = run_train(tmp_path / "c.yaml", run, "--rounds", "2")
    assert r.returncode == 0, r.stderr
    assert (run / "checkpoint.pt").exists() and (run / "curves.png").exists()
    r = run_train(tmp_path / "c.yaml", run)
    assert r.returncode == 0, r.stderr
    rows = list(csv.DictReader(open(run / "curves.csv")))
    assert [int(x["round"]) for x in rows] == [1, 2, 3, 4]  # resumed, not restarted
    assert rows[0]["kind"] == "il" and float(rows[0]["loss_bc"]) > 0
    assert {x["kind"] for x in rows} <= {"il", "rl"}
    assert any(x["kind"] == "rl" and x["loss_value"] for x in rows) or all(x["kind"] == "il" for x in rows)
    evals = list(csv.DictReader(open(run / "eval.csv")))
    assert {e["mode"] for e in evals} == {"greedy", "sample", "sample+valid"}
    assert {e["cell"] for e in evals} == {"10/0.2/2", "maze:16/2"}
    net, meta = load_model(run / "model.safetensors")
    assert net.config.hidden == 16 and meta["training"]["round"] == 4
    # Every checkpoint's model is kept; ship_model averages a range of them (SWA).
    snaps = sorted(p.name for p in (run / "snapshots").iterdir())
    assert snaps == ["round-00002.safetensors", "round-00004.safetensors"]
    r = subprocess.run(
        [
            sys.executable,
            str(ROOT / "scripts" / "ship_model.py"),
            str(run),
            "--average-rounds",
            "1:4",
            "--decision-mode",
            "sample",
            "--out",
            str(tmp_path / "shipped"),
        ],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    shipped, shipped_meta = load_model(tmp_path / "shipped" / "primal.safetensors")
    a, b = (load_model(run / "snapshots" / s)[0].state_dict() for s in snaps)
    for k, v in shipped.state_dict().items():
        assert torch.allclose(v, (a[k] + b[k]) / 2, atol=1e-6), k
    assert shipped_meta["averaged_rounds"] == [2, 4] and shipped_meta["decision_rule"]["mode"] == "sample"
    health = list(csv.DictReader(open(run / "health.csv")))
    assert [int(h["round"]) for h in health] == [2, 4]
    assert all(len(h["conv_alive"].split()) == 7 and 0 < float(h["conv_alive_min"]) <= 1 for h in health)
    # A changed config must not silently continue the old run.
    cfg["learning_rate"] = 5e-4
    (tmp_path / "c2.yaml").write_text(yaml.safe_dump(cfg))
    r = run_train(tmp_path / "c2.yaml", run)
    assert r.returncode != 0 and "differs from the config" in r.stderr
    # A fork starts from the run's weights, on a config of its own, and says so when they cannot fit.
    from primal.errors import InputError
    from primal.training.config import TrainConfig
    from primal.training.trainer import Trainer

    for source in (run / "checkpoint.pt", run / "model.safetensors"):
        fork = Trainer(
            TrainConfig.from_dict({**cfg, "init_from": str(source), "num_agents": [2, 6]}),
            tmp_path / f"fork-{source.suffix[1:]}",
        )
        assert fork.round == 0 and all(
            torch.equal(a, b) for a, b in zip(fork.net.state_dict().values(), net.state_dict().values())
        )
    wide = {**cfg, "net": {**cfg["net"], "hidden": 32}, "init_from": str(run / "model.safetensors")}
    with pytest.raises(InputError, match="init_from: network"):
        Trainer(TrainConfig.from_dict(wide), tmp_path / "fork-wide")
    # A fork that adds the path channel decides as its parent until it learns to use it.
    from primal.instances import random_instance
    from primal.policy.rollout import PolicyRunner
    from primal.training.demos import expert_demo

    inst = random_instance(np.random.default_rng(4), 10, 0.3, 4)
    for source in (run / "checkpoint.pt", run / "model.safetensors"):
        fork = Trainer(
            TrainConfig.from_dict({**cfg, "net": {**cfg["net"], "path_channel": True}, "init_from": str(source)}),
            tmp_path / f"fork-path-{source.suffix[1:]}",
        )
        parent, child = PolicyRunner(net), PolicyRunner(fork.net)
        p_maps, p_vecs = parent.observation_builder(inst.grid).build(inst.starts, inst.goals)
        c_maps, c_vecs = child.observation_builder(inst.grid).build(inst.starts, inst.goals)
        assert p_maps.shape[1] == 4 and c_maps.shape[1] == 5 and c_maps[:, 4].any()
        np.testing.assert_allclose(
            child.decide([0, 1, 2, 3], c_maps, c_vecs)[1],
            parent.decide([0, 1, 2, 3], p_maps, p_vecs)[1],
            rtol=1e-5,
            atol=1e-6,
        )
    before = fork.net.conv[0].weight[:, 4].detach().clone()
    fork.rl_round()  # RL and imitation rounds build 5-channel views, and the new weights learn
    demos = [
        d for d in (expert_demo(np.random.default_rng(k), fork.dist, 2.0, 5.0, 256) for k in range(8)) if d is not None
    ]
    fork.imitation_round(demos[:1])
    assert not torch.equal(fork.net.conv[0].weight[:, 4], before)


def test_rl_updates_learn_from_a_drawn_subset_of_a_big_team(tmp_path):
    from primal.training.config import TrainConfig
    from primal.training.trainer import Trainer

    base = {
        "seed": 5,
        "net": {"conv1": 8, "conv2": 8, "goal_features": 4, "hidden": 16, "lstm": 8},
        "sizes": [10],
        "size_weights": [1.0],
        "num_agents": 4,
        "num_envs": 2,
        "episode_length": 8,
        "update_every": 4,
        "demo_workers": 0,
        "imitation_probability": 0.0,
    }
    for limit, seen in ((0, 8), (3, 3), (20, 8)):
        trainer = Trainer(TrainConfig.from_dict({**base, "rl_update_agents": limit}), tmp_path / f"run-{limit}")
        shapes, update = [], trainer._rl_update

        def recording_update(seg, state, shapes=shapes, update=update):
            shapes.append((seg.maps.shape[1], seg.returns.shape[1], state[0].shape[0]))
            return update(seg, state)

        trainer._rl_update = recording_update
        trainer.rl_round()
        assert shapes and all(s == (seen,) * 3 for s in shapes), (limit, shapes)


def shielded_rl_config(lifelong: float) -> dict:
    return {
        "seed": 4,
        "net": {"conv1": 8, "conv2": 8, "goal_features": 4, "hidden": 16, "lstm": 8},
        "sizes": [10],
        "size_weights": [1.0],
        "num_agents": 16,  # a crowd on a 10x10 map: the paper's rule would fail many moves
        "num_envs": 3,
        "episode_length": 40,
        "update_every": 16,
        "demo_workers": 0,
        "imitation_probability": 0.0,
        "rl_shield_patience": 8,
        "rl_lifelong": lifelong,
    }


def recorded_rl_episodes(cfg: dict, run_dir, seed: int = 0):
    """RLEpisodes of ``cfg`` acted out by a fresh network, with every world's goals and step results
    recorded at each step."""
    from primal.training.config import TrainConfig
    from primal.training.rollouts import RLEpisodes
    from primal.training.trainer import Trainer

    tc = TrainConfig.from_dict(cfg)
    trainer = Trainer(tc, run_dir)
    rng = np.random.default_rng(seed)
    episodes = RLEpisodes([trainer.dist.sample(rng) for _ in range(tc.num_envs)], tc, rng)
    steps: list[list] = [[] for _ in episodes.worlds]
    for w, log in zip(episodes.worlds, steps):

        def recording_step(*a, _world=w, _step=w.step, _log=log, **k):
            goals, cells = _world.goals.copy(), _world.positions.copy()
            result = _step(*a, **k)
            _log.append((goals, cells, result))
            return result

        w.step = recording_step
    segments = list(episodes.segments_of(trainer.net))
    return episodes, segments, steps


def test_rl_worlds_under_the_shield_execute_every_move_they_take(tmp_path):
    """Shielded RL worlds step by the collision shield's joint move: no move fails, nobody shares a cell,
    and the sampling filter lets a robot ask for a cell another one is leaving."""
    episodes, segments, steps = recorded_rl_episodes(shielded_rl_config(lifelong=0.0), tmp_path)
    assert max(len(log) for log in steps) > 1
    assert all(not r.failed.any() for log in steps for _, _, r in log)
    for w in episodes.worlds:
        assert len({tuple(p) for p in w.positions.tolist()}) == w.num_agents
    # Asking for a cell another robot stands on (it may be leaving) is a valid move under the shield.
    valid = np.concatenate([s.valid for s in segments])
    mask = np.concatenate([s.mask for s in segments]) > 0
    cells = steps[0][0][1]
    taken = {tuple(c) for c in cells.tolist()}
    asks_taken = [
        valid[0, i, a] for i, c in enumerate(cells.tolist()) for a in range(1, 5) if tuple(c + DELTAS[a]) in taken
    ]
    assert asks_taken and all(asks_taken) and (valid[mask][:, 0] == 1).all()


def test_lifelong_rl_worlds_hand_out_goals_reward_each_arrival_and_reset_its_lstm_state(tmp_path):
    episodes, segments, steps = recorded_rl_episodes(shielded_rl_config(lifelong=1.0), tmp_path)
    rollout = episodes.rollout(segments)
    assert rollout.lifelong.all() and not rollout.done.any()
    assert (rollout.ended_at == 40).all() and all(len(log) == 40 for log in steps)
    reset = np.concatenate([s.reset for s in segments])  # (40 steps, every world's agents)
    spans = np.cumsum([0, *rollout.agents])
    for e, log in enumerate(steps):
        goals = np.array([g for g, _, _ in log])  # (40, agents, 2): the goals each step was decided for
        changed = np.any(goals[1:] != goals[:-1], axis=2)  # handed a new goal after step t
        # Each arrival's reset shows at the next step, in the agent's own column, and nowhere else.
        np.testing.assert_array_equal(reset[1:, spans[e] : spans[e + 1]], changed)
        assert not reset[0].any() and rollout.arrivals[e] >= changed.sum()
    assert rollout.arrivals.sum() > 0
    assert np.concatenate([s.returns for s in segments]).max() > 10.0  # an arrival's reward reaches the returns


def test_a_lifelong_shielded_rl_round_logs_the_arrival_rate(tmp_path):
    from primal.training.config import TrainConfig
    from primal.training.trainer import Trainer

    trainer = Trainer(TrainConfig.from_dict(shielded_rl_config(lifelong=1.0)), tmp_path / "run")
    row = trainer.rl_round()
    assert row["episode_length"] == 40.0 and "success" not in row and 0 < row["arrivals_per_agent_step"] < 1
    trainer = Trainer(TrainConfig.from_dict(shielded_rl_config(lifelong=0.0)), tmp_path / "one-shot")
    row = trainer.rl_round()
    assert "success" in row and "arrivals_per_agent_step" not in row


def test_a_run_with_a_wall_time_limit_stops_and_checkpoints_the_round_it_reached(tmp_path):
    from primal.training.config import TrainConfig
    from primal.training.trainer import Trainer

    cfg = {
        "seed": 6,
        "net": {"conv1": 8, "conv2": 8, "goal_features": 4, "hidden": 16, "lstm": 8},
        "sizes": [10],
        "size_weights": [1.0],
        "num_agents": 2,
        "num_envs": 1,
        "episode_length": 8,
        "update_every": 4,
        "demo_workers": 0,
        "imitation_probability": 0.0,
        "rounds": 1000,
        "checkpoint_every": 50,
    }
    trainer = Trainer(TrainConfig.from_dict(cfg), tmp_path / "run")
    trainer.run(progress=False, minutes=0.0)  # the limit is checked after each round: exactly one
    assert trainer.round == 1
    resumed = Trainer(TrainConfig.from_dict(cfg), tmp_path / "run")
    assert resumed.round == 1 and len(list(csv.DictReader(open(tmp_path / "run" / "curves.csv")))) == 1


def test_team_sizes_drawn_log_uniformly_within_the_free_space_cap():
    from primal.instances import TrainingDistribution

    dist = TrainingDistribution(sizes=(10, 40), size_weights=(1.0, 1.0), num_agents=(4, 48), team_share_max=0.15)
    rng = np.random.default_rng(0)
    teams = {10: [], 40: []}
    for _ in range(300):
        inst = dist.sample(rng)
        n, free = len(inst.starts), int((~inst.grid).sum())
        assert 4 <= n <= 48 and (n == 4 or n <= 0.15 * free)
        teams[inst.grid.shape[0]].append(n)
    assert max(teams[10]) <= 15 and max(teams[40]) > 32  # the cap keeps 10-worlds' crowds to their size
    small = np.mean([n <= 12 for n in teams[40]])
    assert 0.25 < small < 0.6  # log-uniform: 4-12 drawn about as often as 12-48 (a uniform draw: 0.2)


def test_map_kinds_mix_mazes_and_warehouses_into_the_worlds():
    from primal.errors import InputError
    from primal.instances import TrainingDistribution, connected_components
    from primal.training.config import TrainConfig

    dist = TrainingDistribution(
        sizes=(20, 40),
        size_weights=(1.0, 1.0),
        num_agents=(4, 24),
        team_share_max=0.15,
        map_kinds=("random", "maze", "warehouse"),
        map_kind_weights=(1.0, 1.0, 1.0),
    )
    rng = np.random.default_rng(1)
    mazes = warehouses = 0
    for _ in range(60):
        inst = dist.sample(rng)
        labels = connected_components(inst.grid)
        assert all(labels[s[::-1]] == labels[g[::-1]] >= 0 for s, g in zip(inst.starts, inst.goals))  # cells are (x, y)
        grid = inst.grid
        # A maze has walls all round, a warehouse a free margin with shelves inside; random
        # worlds of these sides (density up to 0.5) almost never look like either.
        if grid[0].all() and grid[-1].all() and grid[:, 0].all() and grid[:, -1].all():
            mazes += 1
        elif not (grid[0].any() or grid[-1].any() or grid[:, 0].any() or grid[:, -1].any()) and grid.any():
            warehouses += 1
    assert 10 <= mazes <= 30 and 10 <= warehouses <= 30
    with pytest.raises(InputError, match="map_kinds"):
        TrainConfig.from_dict({"map_kinds": ["random", "forest"], "map_kind_weights": [1.0, 1.0]})
    with pytest.raises(InputError, match="map_kind_weights"):
        TrainConfig.from_dict({"map_kinds": ["random", "maze"]})
    for bad in ([["forest", 32, 16]], [[10, 0.3]], [[10, 1.5, 8]], [["maze", 32, 0]]):
        with pytest.raises(InputError, match="eval_cells"):
            TrainConfig.from_dict({"eval_cells": bad})
    TrainConfig.from_dict({"eval_cells": [[10, 0.3, 8], ["warehouse", 48, 32]]})


def test_conv_activity_finds_a_dead_layer():
    import torch

    from primal.policy.network import NetConfig, PrimalNet

    torch.manual_seed(0)
    net = PrimalNet(NetConfig(conv1=8, conv2=8, goal_features=4, hidden=16, lstm=8))
    rng = np.random.default_rng(0)
    maps = torch.from_numpy((rng.random((32, 4, 10, 10)) < 0.3).astype(np.float32))
    assert min(net.conv_activity(maps)) > 0.5  # He initialisation: (nearly) every unit fires somewhere
    with torch.no_grad():
        net.conv[9].bias.fill_(-100.0)  # the second convolution of stage 2 never fires: blind from there on
    alive = net.conv_activity(maps)
    assert alive[4] == 0.0 and alive[:4] == net.conv_activity(maps)[:4] and min(alive[:4]) > 0.5


@pytest.mark.slow
def test_bad_config_is_one_line(tmp_path):
    (tmp_path / "bad.yaml").write_text("rounds: 3\nlearning_rat: 0.1\n")
    r = run_train(tmp_path / "bad.yaml", tmp_path / "run")
    assert r.returncode != 0
    assert "unknown fields ['learning_rat']" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def shielded_dagger_demo(expert, time_limit, lifelong):
    """A demonstration of ``expert`` from where an untrained policy, through the shield, left 10 agents in a
    12x12 maze after 12 steps."""
    from primal.policy.rollout import PolicyRunner

    dist = TrainingDistribution(sizes=(12,), size_weights=(1.0,), num_agents=10, map_kinds=("maze",))
    runner = PolicyRunner.from_file(None, mode="sample", seed=0)
    demo = None
    rng = np.random.default_rng(3)
    while demo is None:
        demo = expert_demo(rng, dist, 2.0, time_limit, 256, runner, 12, expert, shield_patience=8, lifelong=lifelong)
    return demo


@pytest.mark.slow
@pytest.mark.parametrize("lifelong", [False, True])
def test_a_dagger_demonstration_starts_where_the_shielded_policy_left_the_team(lifelong):
    from primal.plans import validate_plan

    demo = shielded_dagger_demo("lacam", 5.0, lifelong)
    starts = [tuple(c) for c in demo.paths[0].tolist()]
    goals = [tuple(c) for c in demo.goals.tolist()]
    validate_plan(demo.grid, starts, goals, [[tuple(c) for c in demo.paths[:, i].tolist()] for i in range(10)])
    assert len(set(goals)) == 10


@pytest.mark.slow
def test_a_windowed_lns_demonstration_follows_a_lifelong_prefix_and_keeps_the_goals_it_stops_short_of(tmp_path):
    from primal.planners.window_lns import DEFAULT_HORIZON
    from window_checks import check_window

    demo = shielded_dagger_demo("lns", 0.2, lifelong=True)
    assert len(demo.paths) == DEFAULT_HORIZON + 1
    configs = [[tuple(c) for c in config] for config in demo.paths.tolist()]
    check_window(demo.grid, configs, configs[0])
    assert (demo.paths[-1] != demo.goals).any(), "a 16-step window in a lifelong maze ends short of some goals"
    assert all(not demo.grid[y, x] for x, y in demo.goals.tolist())
    save_shard(tmp_path / "w.npz", [demo])
    (back,) = load_shard(tmp_path / "w.npz")
    np.testing.assert_array_equal(back.goals, demo.goals)
    np.testing.assert_array_equal(back.paths, demo.paths)


@pytest.mark.slow
def test_ray_workers_make_the_same_demonstrations_whatever_their_count(local_ray, tmp_path):
    from primal.workers import RayTrainingWorkers

    dist = TrainingDistribution(sizes=(10,), size_weights=(1.0,), num_agents=4)

    def first(workers: int, count: int = 5) -> list:
        stream = RayTrainingWorkers(
            workers, None, 7, dist, 2.0, 2.0, 64, out_dir=str(tmp_path / f"w{workers}"), shard_size=2
        )
        try:
            demos = []
            while len(demos) < count:
                d = stream.get(timeout=60.0)
                assert d is not None, "no demonstration in 60 s"
                demos.append(d)
        finally:
            stream.close()
        return demos

    one, two = first(1), first(2)
    for a, b in zip(one, two):
        np.testing.assert_array_equal(a.grid, b.grid)
        np.testing.assert_array_equal(a.paths, b.paths)
    assert len({d.grid.tobytes() + d.paths.tobytes() for d in one}) == 5  # five different worlds
    shards = sorted((tmp_path / "w2").iterdir())  # saved here, where the learner runs, 2 a shard
    assert len(shards) == 2 and [len(load_shard(s)) for s in shards] == [2, 2]


@pytest.mark.slow
def test_train_with_two_ray_workers_checkpoints_and_resumes(local_ray, tmp_path):
    """The learner here, the expert on 2 workers of the session's Ray: imitation rounds on their
    demonstrations, a checkpoint, and a resumed run that carries on from it."""
    from primal.cli import main

    cfg = {
        "seed": 5,
        "net": {"conv1": 8, "conv2": 8, "goal_features": 4, "hidden": 16, "lstm": 8},
        "sizes": [10],
        "size_weights": [1.0],
        "num_agents": 3,
        "num_envs": 2,
        "episode_length": 16,
        "update_every": 8,
        "imitation_probability": 1.0,
        "imitation_warmup_rounds": 4,
        "imitation_batch": 2,
        "demo_workers": 0,
        "rounds": 4,
        "checkpoint_every": 2,
        "eval_every": 0,
        "learning_rate": 1e-3,
    }
    (tmp_path / "c.yaml").write_text(yaml.safe_dump(cfg))
    run = tmp_path / "run"
    base = ["train", "--config", str(tmp_path / "c.yaml"), "--run-dir", str(run), "--no-progress", "--workers", "2"]
    assert main([*base, "--rounds", "2"]) == 0
    assert main(base) == 0
    assert local_ray.is_initialized()  # the session's runtime, neither replaced nor stopped
    rows = list(csv.DictReader(open(run / "curves.csv")))
    assert [(int(r["round"]), r["kind"]) for r in rows] == [(1, "il"), (2, "il"), (3, "il"), (4, "il")]
    assert load_model(run / "model.safetensors")[1]["training"]["round"] == 4


# A small RL-and-imitation config for the learner's placement tests.
def placement_config(tmp_path, imitation: float) -> dict:
    demos = tmp_path / "demos"
    if imitation and not demos.exists():
        demos.mkdir()
        make_shard(demos / "d.npz", count=4)
    return {
        "seed": 3,
        "net": {"conv1": 8, "conv2": 8, "goal_features": 4, "hidden": 16, "lstm": 8},
        "sizes": [10],
        "size_weights": [1.0],
        "num_agents": 4,
        "num_envs": 3,
        "episode_length": 24,
        "update_every": 8,
        "imitation_probability": imitation,
        "imitation_batch": 2,
        "demo_dirs": [str(demos)] if imitation else [],
        "demo_workers": 0,
        "rounds": 4,
        "checkpoint_every": 2,
        "eval_every": 0,
        "learning_rate": 1e-3,
    }


def trained(cfg: dict, run_dir, **trainer_args) -> tuple[list[dict], dict]:
    """The curves' rows (less the wall time) and final weights of a run of ``cfg``."""
    from primal.training.config import TrainConfig
    from primal.training.trainer import Trainer

    trainer = Trainer(TrainConfig.from_dict(cfg), run_dir, **trainer_args)
    trainer.run(progress=False)
    rows = [{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader(open(run_dir / "curves.csv"))]
    return rows, {k: v.cpu() for k, v in trainer.net.state_dict().items()}


def test_a_learner_acting_through_a_copy_of_its_network_trains_exactly_as_one_network(tmp_path):
    """The learner on a GPU acts through a CPU copy, synchronised after every update: on the CPU the same
    run with and without the copy must agree to the bit (a copy not kept in step would act with stale
    weights and log other rollouts)."""
    cfg = placement_config(tmp_path, imitation=0.5)
    one, one_weights = trained(cfg, tmp_path / "one", device="cpu", actor_copy=False)
    copied, copied_weights = trained(cfg, tmp_path / "copy", device="cpu", actor_copy=True)
    assert {r["kind"] for r in one} == {"il", "rl"}, one  # both kinds of round ran
    assert copied == one
    assert all(torch.equal(copied_weights[k], w) for k, w in one_weights.items())


def test_an_unusable_learner_device_is_one_line(tmp_path):
    (tmp_path / "c.yaml").write_text(yaml.safe_dump(placement_config(tmp_path, imitation=0.0)))
    runs = [("meta", "the learner runs on cpu or cuda"), ("nonsense", "is not a device")]
    if not torch.cuda.is_available():
        runs.append(("cuda", "sees no CUDA device"))
    for device, message in runs:
        r = run_train(tmp_path / "c.yaml", tmp_path / "run", "--device", device)
        assert r.returncode == 2 and message in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr


@pytest.mark.slow
@pytest.mark.parametrize("options", [{}, {"rl_shield_patience": 8, "rl_lifelong": 0.5}], ids=["paper", "shield"])
def test_rl_rollouts_on_ray_workers_are_the_same_whatever_their_count(local_ray, tmp_path, options):
    """RL rounds with their worlds acted out on 1 worker (all three in lockstep) and on 2 (one, and two in
    lockstep): the same episodes, and the same losses and weights up to float rounding (a batch of another
    size takes other kernels).  Lone agents on small maps, so that some worlds end early and their
    segments are padded; with the shield, half of the worlds lifelong (their LSTM resets merged too)."""
    cfg = {**placement_config(tmp_path, imitation=0.0), "num_agents": 1, "episode_length": 64, "rounds": 3, **options}
    one, one_weights = trained(cfg, tmp_path / "w1", workers=1)
    two, two_weights = trained(cfg, tmp_path / "w2", workers=2)
    assert [r["kind"] for r in one] == ["rl"] * 3
    assert any(float(r["episode_length"]) < 64 for r in one), "no world ended early: padding untested"
    episode = ("round", "episodes", "kind", "episode_length", "success", "on_goal_fraction", "arrivals_per_agent_step")
    assert [[r[k] for k in episode] for r in two] == [[r[k] for k in episode] for r in one]
    for a, b in zip(one, two):
        for k in ("loss_value", "loss_policy", "entropy", "loss_valid", "loss_blocking"):
            assert float(a[k]) == pytest.approx(float(b[k]), rel=1e-5), k
    assert all(torch.allclose(two_weights[k], w, atol=1e-6) for k, w in one_weights.items())
    assert local_ray.is_initialized()
