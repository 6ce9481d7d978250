#!/usr/bin/env python3
"""What the fleet's messages cost in one process, per step, at each robot count: no DDS, no nodes.

For ``fleet/state``: the sim building a FleetState from its robots and
serializing it, a planner deserializing it and reading the robots
(``primal_ros.interface.robot_views``). For the moves: one FleetMoves for
every robot against one GridMove per robot, built and serialized, then
deserialized and read as the sim reads them. Best of ``--repeat`` runs, in ms.

    source scripts/env.sh
    python scripts/bench_fleet_messages.py --counts 64 256 1024 10000
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from builtin_interfaces.msg import Time
from rclpy.serialization import deserialize_message, serialize_message

from primal.fleet import Robot, RobotKind
from primal.policy.fleet_decider import Decision
from primal_msgs.msg import FleetMoves, FleetState, GridMove
from primal_planner.policy_node import move_msg
from primal_ros.interface import fleet_moves, fleet_moves_msg, fleet_state_msg, robot_views


def best_ms(fn, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best * 1e3


def row(n: int, rng: np.random.Generator, repeat: int) -> str:
    cells = rng.integers(0, 500, size=(n, 4))
    robots = [
        Robot(f"robot_{i}", RobotKind.SIMULATED, (int(c[0]), int(c[1])), (int(c[2]), int(c[3])), 0, planner="primal")
        for i, c in enumerate(cells)
    ]
    raw = serialize_message(fleet_state_msg(7, robots))
    build = best_ms(lambda: serialize_message(fleet_state_msg(7, robots)), repeat)
    read = best_ms(lambda: robot_views(deserialize_message(raw, FleetState)), repeat)
    probs = rng.random((n, 5)).astype(np.float32)
    decisions = [Decision(r.robot_id, 8, int(a), p) for r, a, p in zip(robots, rng.integers(0, 5, n), probs)]

    def batched():
        msg = fleet_moves_msg(8, [d.robot_id for d in decisions], [d.action for d in decisions], probs, "primal")
        fleet_moves(deserialize_message(serialize_message(msg), FleetMoves))

    def per_robot():
        for d in decisions:
            msg = deserialize_message(serialize_message(move_msg(d, Time())), GridMove)
            (msg.robot_id, int(msg.action), msg.probabilities)

    return (
        f"| {n} | {build:.2f} | {len(raw)} | {read:.2f} | {best_ms(batched, repeat):.2f} | "
        f"{best_ms(per_robot, max(3, repeat // 5)):.2f} |"
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--counts", type=int, nargs="+", default=[64, 256, 1024, 10000])
    parser.add_argument("--repeat", type=int, default=20)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    print("| robots | state build+serialize | state bytes | state deserialize+read | FleetMoves | N x GridMove |")
    print("|---:|---:|---:|---:|---:|---:|")
    for n in args.counts:
        print(row(n, rng, args.repeat))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
