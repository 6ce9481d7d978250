"""The fleet's ROS contract in one place: topic and service names, QoS, and message conversions.

Names are relative, so a whole scene (sim and planners) can run under one
namespace, and remaps apply:

- ``map`` (nav_msgs/OccupancyGrid): reliable, transient local, depth 1, like
  Nav2's map_server, so a planner that joins late still gets it.
- ``fleet/state`` (primal_msgs/FleetState): reliable, volatile, depth 10,
  one message per fleet step.
- ``<robot_id>/move`` (primal_msgs/GridMove): reliable, volatile, depth 10.
- ``<robot_id>/command`` (GridMove, sim -> bridge), ``<robot_id>/report`` (RobotState, bridge -> sim):
  physical robots, same QoS.
- ``fleet/rescue`` (primal_msgs/FleetRescue, rescue planner -> sim): reliable, volatile, depth 10.
- services ``fleet/add_robot``, ``fleet/remove_robot``, ``fleet/set_goal``, ``fleet/load_map``, and
  ``fleet/get_map`` (nav_msgs/GetMap, as Nav2's map_server serves it): the map again, for a planner that
  missed the latched one.
"""

from __future__ import annotations

import array
import math

import numpy as np
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from primal.fleet import RobotKind, RobotStatus, RobotView
from primal.grid import Cell
from primal.occupancy import grid_from_occupancy, occupancy_values

MAP_TOPIC = "map"
STATE_TOPIC = "fleet/state"
RESCUE_TOPIC = "fleet/rescue"
ADD_ROBOT_SERVICE = "fleet/add_robot"
REMOVE_ROBOT_SERVICE = "fleet/remove_robot"
SET_GOAL_SERVICE = "fleet/set_goal"
LOAD_MAP_SERVICE = "fleet/load_map"
APPEND_GOALS_SERVICE = "fleet/append_goals"
GET_MAP_SERVICE = "fleet/get_map"
FRAME_ID = "map"

MAP_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
STATE_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
MOVE_QOS = STATE_QOS
# No QoS-event handlers on the per-robot move topics: each one is an entity the executor adds to its
# wait set on every wake-up, and with 1024 robots that cost most of a step (measured).
MOVE_PUB_EVENTS = PublisherEventCallbacks(use_default_callbacks=False)
MOVE_SUB_EVENTS = SubscriptionEventCallbacks(use_default_callbacks=False)


def move_topic(robot_id: str) -> str:
    return f"{robot_id}/move"


# A physical robot's bridge (agv_bridge) and the sim: the sim sends each move it executed for
# the robot on <robot_id>/command (GridMove, step = the fleet step); the bridge reports the robot's
# confirmed cell and status on <robot_id>/report (RobotState, last_update_step = the step of the last
# command that ended), periodically and when a command ends.  Both MOVE_QOS.
def command_topic(robot_id: str) -> str:
    return f"{robot_id}/command"


def report_topic(robot_id: str) -> str:
    return f"{robot_id}/report"


def grid_to_map_msg(grid: np.ndarray, resolution: float = 1.0, origin=(0.0, 0.0, 0.0), stamp=None):
    """An OccupancyGrid of the bool grid: 100 blocked, 0 free, cell (x, y) at data[y * width + x]."""
    from nav_msgs.msg import OccupancyGrid

    msg = OccupancyGrid()
    msg.header.frame_id = FRAME_ID
    if stamp is not None:
        msg.header.stamp = stamp
    h, w = grid.shape
    msg.info.width, msg.info.height = int(w), int(h)
    msg.info.resolution = float(resolution)
    msg.info.origin.position.x, msg.info.origin.position.y = float(origin[0]), float(origin[1])
    msg.info.origin.orientation.z = math.sin(origin[2] / 2.0)
    msg.info.origin.orientation.w = math.cos(origin[2] / 2.0)
    msg.data = array.array("b", occupancy_values(grid).tobytes())
    return msg


def map_msg_to_grid(msg) -> np.ndarray:
    """The bool grid of an OccupancyGrid (only cells known free, value 0, are free); InputError if malformed."""
    from primal.errors import InputError

    resolution = float(msg.info.resolution)
    if not (math.isfinite(resolution) and resolution > 0):
        raise InputError("map", f"resolution {resolution} must be a positive number")
    return grid_from_occupancy(msg.data, int(msg.info.width), int(msg.info.height), where="map")


def received_map(node, msg, level: str = "warning") -> np.ndarray | None:
    """The bool grid of a map message, or None once the node has logged why it ignored it (at ``level``):
    a malformed map never stops a node, and the map it had stays in use."""
    from primal.errors import InputError

    try:
        return map_msg_to_grid(msg)
    except InputError as e:
        getattr(node.get_logger(), level)(f"ignored a map: {e}")
        return None


def cell_of(msg) -> Cell:
    """The ``(x, y)`` of a primal_msgs/GridCell."""
    return (int(msg.x), int(msg.y))


def _enum(cls, value: int):
    try:
        return cls(int(value))
    except ValueError:  # a sim newer than this reader: keep the number
        return int(value)


def robot_views(msg) -> list[RobotView]:
    """The robots of a primal_msgs/FleetState as the planners, the rescue planner and the viewer read them."""
    return [
        RobotView(
            r.robot_id,
            cell_of(r.cell),
            cell_of(r.goal),
            _enum(RobotKind, r.kind),
            _enum(RobotStatus, r.status),
            r.planner,
            bool(r.last_move_failed),
            int(r.goals_reached),
        )
        for r in msg.robots
    ]


def grid_cell(cell: Cell):
    """The primal_msgs/GridCell of an ``(x, y)``."""
    from primal_msgs.msg import GridCell

    return GridCell(x=int(cell[0]), y=int(cell[1]))


def run_node(make_node, name: str, args=None) -> int:
    """ros2/demos-style main: init, build the node, spin, clean shutdown; returns the exit status.

    ``make_node()`` may raise InputError (a bad parameter, map or model) or
    rclpy's parameter and name errors: logged in one line, exit status 2.  A
    node with a ``finished`` future spins until it completes (the sim ends its
    episode so); one with an ``on_exit`` method has it called before it is
    destroyed.
    """
    import rclpy
    from rclpy.exceptions import NameValidationException, ParameterException
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.impl.implementation_singleton import rclpy_implementation

    RCLError = rclpy_implementation.RCLError

    from primal.errors import InputError

    rclpy.init(args=args)
    node = None
    executor = None
    rc = 0
    try:
        node = make_node()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        finished = getattr(node, "finished", None)
        if finished is not None:
            # Not spin_until_future_complete: this rclpy adds a done callback to the future on every spin
            # (ros2/rclpy#1371), a leak of ~250 B per callback run: 70 KB a step in a 256-robot sim.
            finished.add_done_callback(lambda _: executor.wake())
            while not finished.done():
                executor.spin_once()
        else:
            executor.spin()
    except (InputError, ParameterException, NameValidationException) as e:
        rclpy.logging.get_logger(name).error(" ".join(str(e).split()))
        rc = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RCLError:
        # A signal's shutdown can invalidate the context inside the executor's wait, before rclpy turns it
        # into ExternalShutdownException: that is a clean stop too.
        if rclpy.ok():
            raise
    finally:
        if node is not None:
            on_exit = getattr(node, "on_exit", None)
            if on_exit is not None:
                on_exit()
            if executor is not None:
                executor.remove_node(node)
            node.destroy_node()
        if executor is not None:
            executor.shutdown()
        rclpy.try_shutdown()
    return rc
