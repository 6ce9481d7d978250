"""Publishes a known primal_msgs/GridMove until stopped (SIGINT).

Started by tests/test_interfaces.py as a separate process: it checks that
the generated interface crosses a process boundary field for field.
Publishes only once a subscriber is matched, and then at a steady rate, so a
subscriber that matches late still receives messages.
"""

import argparse

import rclpy
from rclpy.executors import ExternalShutdownException

from primal_msgs.msg import GridMove

PROBABILITIES = [0.05, 0.1, 0.6, 0.15, 0.1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--topic", default="grid_move")
    parser.add_argument("--robot-id", default="agv_7")
    parser.add_argument("--period", type=float, default=0.05)
    args = parser.parse_args()

    rclpy.init()
    node = rclpy.create_node("grid_move_publisher")
    publisher = node.create_publisher(GridMove, args.topic, 10)
    step = 0

    def publish() -> None:
        nonlocal step
        if publisher.get_subscription_count() == 0:
            return
        msg = GridMove()
        msg.header.stamp = node.get_clock().now().to_msg()
        msg.header.frame_id = "map"
        msg.robot_id = args.robot_id
        msg.step = step
        msg.action = GridMove.EAST
        msg.probabilities = PROBABILITIES
        msg.source = "primal"
        publisher.publish(msg)
        step += 1

    node.create_timer(args.period, publish)
    print("grid_move_publisher: ready", flush=True)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
