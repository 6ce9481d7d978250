#!/usr/bin/env python3
"""A bounded soak of the fleet authority: many robots, hundreds of steps, no ROS.

The same FleetSim the sim node wraps and the same FleetDecider the fleet
planner node runs, in one process: every step is checked against the safety
invariant (primal.eventlog.step_violations) and the process's resident memory
is sampled, so growth step over step shows.  Prints one summary; exit 1 on a
violation.  (Through real nodes, 1,024 robots are rclpy-bound: see
scripts/bench_fleet_latency.py.)

    python scripts/soak_fleet.py [--robots 1024] [--size 160] [--density 0.0] [--steps 300]
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np
import psutil
import torch

from primal.eventlog import step_violations
from primal.fleet import FleetSim
from primal.instances import random_instance
from primal.policy.fleet_decider import FleetDecider, RobotView
from primal.policy.rollout import PolicyRunner


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--robots", type=int, default=1024)
    ap.add_argument("--size", type=int, default=160)
    ap.add_argument("--density", type=float, default=0.0)
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--model", help="model file (default: the shipped model)")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    inst = random_instance(np.random.default_rng(args.seed), args.size, args.density, args.robots)
    sim = FleetSim(inst.grid, seed=args.seed)
    for i, (s, g) in enumerate(zip(inst.starts, inst.goals)):
        sim.add_robot(f"robot_{i}", s, g)
    decider = FleetDecider(PolicyRunner.from_file(args.model, seed=args.seed))
    decider.set_map(sim.grid)
    sim.start()
    proc = psutil.Process()
    rss, times, violations, checked = [], [], 0, 0
    while sim.step < args.steps and not sim.solved():
        t0 = time.perf_counter()
        before = {r.robot_id: r.cell for r in sim.state()}
        decisions, _ = decider.decide(sim.step, [RobotView(r.robot_id, r.cell, r.goal) for r in sim.state()])
        for d in decisions:
            sim.submit_move(d.robot_id, d.step, d.action)
        sim.advance()
        sim.pop_events()  # the node writes these to its log; here they would only pile up
        after = {r.robot_id: r.cell for r in sim.state()}
        bad = step_violations(sim.grid, before, after)
        violations += len(bad)
        checked += len(after)
        for line in bad[:3]:
            print(f"step {sim.step}: {line}", file=sys.stderr)
        times.append(time.perf_counter() - t0)
        rss.append(proc.memory_info().rss / 2**20)
        if sim.step % 50 == 0:
            print(f"step {sim.step}: {np.median(times[-50:]) * 1000:.0f} ms/step, RSS {rss[-1]:.0f} MiB, "
                  f"{sum(r.cell == r.goal for r in sim.state())}/{args.robots} on goal", flush=True)
    tenth = max(1, len(rss) // 10)
    growth = np.mean(rss[-tenth:]) - np.mean(rss[tenth : 2 * tenth]) if len(rss) >= 20 else float("nan")
    print(f"soak: {args.robots} robots on {args.size}x{args.size} (density {args.density}), {sim.step} steps, "
          f"{checked} robot-steps checked, {violations} violations; median step {np.median(times) * 1000:.0f} ms; "
          f"RSS {rss[0]:.0f} -> {rss[-1]:.0f} MiB (last tenth minus second tenth: {growth:+.1f} MiB)")
    return 1 if violations else 0


if __name__ == "__main__":
    sys.exit(main())
