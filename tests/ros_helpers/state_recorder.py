"""Writes every primal_msgs/FleetState it receives as one JSON line: the step and each robot's cell and status.

Started by tests/test_partition.py inside the sim's network namespace, where
the test process itself cannot discover the fleet. Stops on SIGINT.

    python tests/ros_helpers/state_recorder.py --out states.jsonl
"""

import argparse
import json

import rclpy
from rclpy.executors import ExternalShutdownException

from primal_msgs.msg import FleetState
from primal_ros.interface import STATE_QOS, robot_views


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True)
    args = parser.parse_args()
    rclpy.init()
    node = rclpy.create_node("state_recorder")
    out = open(args.out, "a", encoding="utf-8")

    def on_state(msg: FleetState) -> None:
        robots = {r.robot_id: [r.cell[0], r.cell[1], int(r.status)] for r in robot_views(msg)}
        out.write(json.dumps({"step": int(msg.step), "robots": robots}) + "\n")
        out.flush()

    node.create_subscription(FleetState, "fleet/state", on_state, STATE_QOS)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        out.close()
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
