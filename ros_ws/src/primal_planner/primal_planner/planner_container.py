"""``planner_container``: several per-robot planner nodes in one process, one executor spinning them all.

One ``planner_node`` (the same class) per robot of the ``robot_ids`` parameter, each a node of its own,
``planner_<robot_id>``, with its own ``robot_id`` parameter, topics, LSTM state and move timing, so it
decides exactly as a ``planner_node`` process does; they share the interpreter, torch and the loaded
network, which a robot computer or a test machine would otherwise pay once per robot, and nodes with the
same model and decision parameters run the network once a step for all their robots
(:class:`primal.policy.fleet_decider.SharedDecider`): a step costs the process about what one
``fleet_planner_node`` for those robots costs, not one network call per node.  The other
parameters (``model_path``, ``seed``, ``decision_mode``, ...) come from the process's ``--ros-args``, as
ROS 2 applies them: ``-p`` and a params file's ``/**`` section to every node of the process, a section
named ``planner_<robot_id>`` to that node alone.  Rename the container itself with a remap that names
it (a bare ``__node:=`` would rename every node of the process):

    ros2 run primal_planner planner_container --ros-args -r planner_container:__node:=planners_a \\
        -p robot_ids:="[robot_0, robot_1, robot_2]" -p seed:=3
"""

from __future__ import annotations

import sys

from rclpy.node import Node
from rclpy.parameter import Parameter

from primal.errors import InputError
from primal_ros.interface import run_node
from primal_ros.parameters import PLANNER_CONTAINER, declare

from .planner_node import PlannerNode
from .policy_node import distinct_robot_ids, robot_id_list


class PlannerContainer(Node):
    """The process's own node: holds ``robot_ids``, the robots its planner nodes are for."""

    def __init__(self, **kwargs):
        super().__init__("planner_container", **kwargs)
        try:
            value = declare(self, PLANNER_CONTAINER)["robot_ids"]
            if not value:
                raise InputError("robot_ids", 'parameter is required (-p robot_ids:="[robot_0, robot_1]")')
            self.robot_ids = distinct_robot_ids(robot_id_list(value, "a non-empty list of robot ids"))
        except BaseException:
            # Never handed to run_node, which destroys the nodes it has; a node left alive past rclpy's
            # shutdown is the suspect of a container that once logged this error and did not exit.
            self.destroy_node()
            raise
        self.get_logger().info(f"{len(self.robot_ids)} planner nodes: {', '.join(self.robot_ids)}")


def planner_nodes():
    """The container node, then one PlannerNode per robot (a generator: run_node destroys those made
    before one fails)."""
    container = PlannerContainer()
    yield container
    for rid in container.robot_ids:
        # An override of this node alone: it wins over a robot_id the process's arguments give every node.
        yield PlannerNode(
            f"planner_{rid}", share_decisions=True, parameter_overrides=[Parameter("robot_id", value=rid)]
        )


def main(args=None) -> int:
    return run_node(planner_nodes, "planner_container", args)


if __name__ == "__main__":
    sys.exit(main())
