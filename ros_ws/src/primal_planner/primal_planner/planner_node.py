"""``planner_node``: the PRIMAL policy for one robot, as on a real robot.

Subscribes ``map`` and ``fleet/state``; on each new fleet step k in which its
robot is present it publishes ``<robot_id>/move`` for step k + 1.

    ros2 run primal_planner planner_node --ros-args -p robot_id:=robot_0
"""

from __future__ import annotations

import sys

from primal.errors import InputError
from primal.fleet import check_robot_id
from primal_ros.interface import run_node
from primal_ros.parameters import PLANNER_NODE

from .policy_node import PolicyPlannerNode


class PlannerNode(PolicyPlannerNode):
    def __init__(self, node_name: str = "planner_node", share_decisions: bool = False, **kwargs):
        super().__init__(node_name, PLANNER_NODE, share_decisions, **kwargs)

    def setup_robots(self) -> None:
        robot_id = self.p["robot_id"]
        if not robot_id:
            raise InputError("robot_id", "parameter is required (-p robot_id:=<id>)")
        self.robot_id = check_robot_id(robot_id)
        self.publisher(self.robot_id)
        self.get_logger().info(f"planning for {self.robot_id}")

    def controlled(self, robots):
        return (self.robot_id,)


def main(args=None) -> int:
    return run_node(PlannerNode, "planner_node", args)


if __name__ == "__main__":
    sys.exit(main())
