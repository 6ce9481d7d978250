#!/usr/bin/env python3
"""Policy decision speed: per-agent latency at batch 1 with LSTM state, and a batched 1024-agent step.

Prints one table; the goals are under 2 ms at batch 1 and under 100 ms
for a whole 1024-agent step (observation + network + world step) on 2 cores, and the
collision shield's resolve at most a tenth of the policy's step (it is timed apart).
The 1024-agent step runs on two fleets that start alike, taking turns so that
load on the machine hits both alike: one on the plain convolution path (the
reference), one on the oneDNN blocked path the runner takes by default
(``PrimalNet.conv_blocked``); the table says whether their decisions stayed
identical.  "its CPU time" is the step's wall time less its waits for a core
while other processes crowd the machine.  Then the network's stages, timed
alone on one batch of 1024 observations, the paths again taking turns.
With the path channel, the first step's distance maps of 1024 goals, batched
and one search per goal.

    python scripts/bench_policy.py [--model models/primal.safetensors] [--threads 1] [--repeat 300]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch

from primal.instances import random_instance
from primal.planners.astar import DistanceCache
from primal.policy.model_io import load_model
from primal.policy.network import NetConfig, PrimalNet
from primal.policy.rollout import PolicyRunner
from primal.shield import StepShield
from primal.world import GridWorld

PATHS = ("plain", "blocked")


def timed(fn, repeat: int) -> list[float]:
    out = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def ms(xs: list[float]) -> str:
    return f"{1000 * statistics.median(xs):8.2f}"


def interleaved(fns: dict[str, object], repeat: int) -> dict[str, list[float]]:
    """Seconds per call of each function, the functions taking turns ``repeat`` times."""
    times = {k: [] for k in fns}
    for _ in range(repeat):
        for k, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            times[k].append(time.perf_counter() - t0)
    return times


def network_stages(net: PrimalNet, maps: np.ndarray, vectors: np.ndarray, repeat: int) -> None:
    """The forward's stages on one batch, each path's stage right after the other's."""
    m, v = torch.from_numpy(maps), torch.from_numpy(vectors)
    state = net.initial_state(len(m))
    with torch.no_grad():
        feats = net.features(m, v)
        h, _ = net.lstm(feats, state)
        stages = {
            "conv trunk": {"plain": lambda: net.conv(m), "blocked": lambda: net.conv_blocked(m)},
            "conv + goal + fc": {p: (lambda p=p: net.features(m, v, blocked=p == "blocked")) for p in PATHS},
            "LSTM": {p: (lambda: net.lstm(feats, state)) for p in PATHS},
            "heads": {p: (lambda: net.heads(h)) for p in PATHS},
            "whole forward": {p: (lambda p=p: net(m, v, state, blocked=p == "blocked")) for p in PATHS},
        }
        for fns in stages.values():
            for fn in fns.values():
                fn()
        print(f"  network stages alone, batch {len(m)} (median of {repeat}):      plain    blocked")
        for name, fns in stages.items():
            t = interleaved({f"{name}/{p}": fn for p, fn in fns.items()}, repeat)
            print(f"    {name:<18} {ms(t[f'{name}/plain'])} {ms(t[f'{name}/blocked'])} ms")


def bench(net: PrimalNet, meta: dict | None, label: str, repeat: int, steps: int) -> None:
    rng = np.random.default_rng(0)
    inst = random_instance(rng, 40, 0.1, 8)
    runner = PolicyRunner(net, meta)
    builder = runner.observation_builder(inst.grid)
    pos, goals = np.array(inst.starts), np.array(inst.goals)

    def one_agent():
        maps, vec = builder.build(pos, goals, agents=[0])
        runner.decide(["robot_0"], maps, vec)

    # the dearest batch-1 case of the decision rule: an agent on its goal in a 1-wide passage, another waiting
    corridor = np.ones((10, 10), dtype=bool)
    corridor[5, :] = corridor[6, 5] = False  # row y=5 and a pocket north of the agent's cell (5, 5)
    passage = runner.observation_builder(corridor)
    c_pos, c_goals = np.array([(5, 5), (2, 5)]), np.array([(5, 5), (8, 5)])

    def agent_in_passage():
        maps, vec = passage.build(c_pos, c_goals, agents=[0])
        runner.decide(["robot_0"], maps, vec, valid=np.ones((1, 5), dtype=bool))

    for _ in range(20):
        one_agent()
        agent_in_passage()
    lat = timed(one_agent, repeat)
    lat_passage = timed(agent_in_passage, repeat)

    big = random_instance(rng, 160, 0.0, 1024)
    fleets = {}
    for path in PATHS:
        r = PolicyRunner(net, meta, seed=0, blocked=path == "blocked")  # same seed: same draws on both paths
        fleets[path] = (
            r,
            GridWorld(big.grid, big.starts, big.goals, rng=np.random.default_rng(1)),
            r.observation_builder(big.grid),
        )
    keys = list(range(len(big.starts)))
    parts = {
        p: {
            "observation": [],
            "network (decide)": [],
            "world step": [],
            "whole step": [],
            "its CPU time": [],
            "shield (resolve)": [],
        }
        for p in PATHS
    }
    shields = {p: StepShield(big.grid, big.goals) for p in PATHS}
    last = {}

    def fleet_step(path):
        runner, world, builder = fleets[path]
        cpu0, t0 = time.process_time(), time.perf_counter()
        maps, vec = builder.build(world.positions, world.goals)
        t1 = time.perf_counter()
        actions, probs = runner.decide(keys, maps, vec)
        t2 = time.perf_counter()
        world.step(actions)
        t3, cpu3 = time.perf_counter(), time.process_time()
        # What the collision shield would add to the step (primal+shield), timed apart from the paper's step.
        shields[path].resolve(world.positions, probs, actions)
        t4 = time.perf_counter()
        for k, t in zip(parts[path], (t1 - t0, t2 - t1, t3 - t2, t3 - t0, cpu3 - cpu0, t4 - t3)):
            parts[path][k].append(t)
        last[path] = (actions, probs, maps, vec)

    identical, max_diff = True, 0.0
    for i in range(steps + 1):
        for path in PATHS:
            fleet_step(path)
        if i == 0:  # warm-up
            for p in PATHS:
                for v in parts[p].values():
                    v.clear()
        identical &= bool(np.array_equal(last["plain"][0], last["blocked"][0]))
        max_diff = max(max_diff, float(np.abs(last["plain"][1] - last["blocked"][1]).max()))
    print(f"\n{label}")
    print(
        f"  batch 1 decision (obs + net, LSTM state kept): median {ms(lat)} ms   "
        f"p90 {1000 * sorted(lat)[int(0.9 * len(lat))]:.2f} ms"
    )
    print(
        f"  the same, on its goal in a 1-wide passage, another agent waiting: median {ms(lat_passage)} ms"
        f"   (passage rule {'on' if runner.rule.yield_passage else 'off'})"
    )
    print(f"  1024-agent step, 160x160 empty, median of {steps} (paths interleaved):   plain    blocked")
    for k in parts["plain"]:
        print(f"    {k:<18} {ms(parts['plain'][k])} {ms(parts['blocked'][k])} ms")
    print(
        f"    decisions identical on both paths: {'yes' if identical else 'NO'} "
        f"(max |probability difference| {max_diff:.1e})"
    )
    if net.config.path_channel:
        # The first step's true-distance maps of every goal, batched (what the builder does) and
        # one search per goal, on a fresh copy of the map's graph so that nothing is cached.
        cache = DistanceCache(big.grid)
        t0 = time.perf_counter()
        cache.tables.tables([cache.index(g) for g in big.goals])
        t1 = time.perf_counter()
        for g in big.goals:
            cache.dist(cache.index(g), keep=False)
        t2 = time.perf_counter()
        print(f"  first step's distance maps, 1024 goals: batched {t1 - t0:.2f} s, one search per goal {t2 - t1:.2f} s")
    network_stages(net, last["plain"][2], last["plain"][3], max(3, steps // 2))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", help="model file (default: the shipped model, if any)")
    ap.add_argument(
        "--threads",
        type=int,
        default=1,
        help="torch threads (CONTRIBUTING: 1; beside the training run, 2 made the 1024-agent forward 3-4x slower)",
    )
    ap.add_argument("--repeat", type=int, default=300)
    ap.add_argument(
        "--paper-size", action="store_true", help="also time an untrained paper-size network (4.9 M parameters)"
    )
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    print(f"torch {torch.__version__}, {args.threads} threads")
    try:
        net, meta = load_model(args.model)
        bench(net, meta, f"shipped model {net.config}", args.repeat, max(5, args.repeat // 10))
    except Exception as e:  # noqa: BLE001 - the benchmark goes on with the untrained sizes
        print(f"(no model loaded: {e})")
    if args.paper_size or args.model is None:
        bench(PrimalNet(NetConfig()), None, "paper-size network (untrained)", args.repeat // 3, 3)


if __name__ == "__main__":
    main()
