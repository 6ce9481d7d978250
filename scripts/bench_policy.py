#!/usr/bin/env python3
"""Policy decision speed: per-agent latency at batch 1 with LSTM state, and a batched 1024-agent step.

Prints one table; the goal (issue 4) is under 2 ms at batch 1 and under 100 ms
for a whole 1024-agent step (observation + network + world step) on 2 cores.

    python scripts/bench_policy.py [--model models/primal.safetensors] [--threads 2]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch

from primal.instances import random_instance
from primal.policy.model_io import load_model
from primal.policy.network import NetConfig, PrimalNet
from primal.policy.rollout import PolicyRunner
from primal.world import GridWorld


def timed(fn, repeat: int) -> list[float]:
    out = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def bench(runner: PolicyRunner, label: str, repeat: int) -> None:
    rng = np.random.default_rng(0)
    inst = random_instance(rng, 40, 0.1, 8)
    builder = runner.observation_builder(inst.grid)
    pos, goals = np.array(inst.starts), np.array(inst.goals)

    def one_agent():
        maps, vec = builder.build(pos, goals, agents=[0])
        runner.decide(["robot_0"], maps, vec)

    for _ in range(20):
        one_agent()
    lat = timed(one_agent, repeat)

    big = random_instance(rng, 160, 0.0, 1024)
    world = GridWorld(big.grid, big.starts, big.goals, rng=rng)
    big_builder = runner.observation_builder(big.grid)
    keys = list(range(world.num_agents))
    parts = {"observation": [], "network": [], "world step": []}

    def fleet_step():
        t0 = time.perf_counter()
        maps, vec = big_builder.build(world.positions, world.goals)
        t1 = time.perf_counter()
        actions, _ = runner.decide(keys, maps, vec)
        t2 = time.perf_counter()
        world.step(actions)
        t3 = time.perf_counter()
        parts["observation"].append(t1 - t0)
        parts["network"].append(t2 - t1)
        parts["world step"].append(t3 - t2)

    fleet_step()
    for v in parts.values():
        v.clear()
    steps = timed(fleet_step, max(5, repeat // 20))
    ms = lambda xs: f"{1000 * statistics.median(xs):8.2f}"  # noqa: E731
    print(f"\n{label}")
    print(f"  batch 1 decision (obs + net, LSTM state kept): median {ms(lat)} ms   p90 {1000 * sorted(lat)[int(0.9 * len(lat))]:.2f} ms")
    print(f"  1024-agent step, 160x160 empty:               median {ms(steps)} ms")
    for k, v in parts.items():
        print(f"    {k:<12} {ms(v)} ms")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", help="model file (default: the shipped model, if any)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=300)
    ap.add_argument("--paper-size", action="store_true", help="also time an untrained paper-size network (4.9 M parameters)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    print(f"torch {torch.__version__}, {args.threads} threads")
    try:
        net, meta = load_model(args.model)
        bench(PolicyRunner(net, meta), f"shipped model {net.config}", args.repeat)
    except Exception as e:  # noqa: BLE001 - the benchmark goes on with the untrained sizes
        print(f"(no model loaded: {e})")
    if args.paper_size or args.model is None:
        bench(PolicyRunner(PrimalNet(NetConfig())), "paper-size network (untrained)", args.repeat // 3)


if __name__ == "__main__":
    main()
