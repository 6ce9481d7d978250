"""Every node's ROS parameters, declared once: name, default, description, and range where one applies.

The nodes declare theirs from these tables (:func:`declare`), so ``ros2 param
describe`` shows each range; ``fleet_bringup``, the launch file and the
shipped YAML files under each package's ``config/`` read the same defaults.
Parameters are read-only: the nodes read them once, when they start.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass

from primal.errors import InputError
from primal.fleet_rescue import DEFAULT_CAP_MARGIN, DEFAULT_RESCUE_TIMEOUT_S, DEFAULT_STALL_STEPS, DEFAULT_TIME_LIMIT_S
from primal.lifelong.tasks import DEFAULT_DRAWN_STEPS
from primal.rerun_sink import DEFAULT_PORT

# rclpy has no open-ended range: these stand for "no upper bound" (and keep inf out).
_FLOAT_MAX = sys.float_info.max
_INT_MAX = 2**63 - 1


@dataclass(frozen=True)
class Param:
    """One parameter: its default (which fixes its type), what it means, and its range if it has one.

    ``low``/``high`` bound numbers (inclusive; ``high`` None: unbounded);
    ``low_open`` excludes ``low`` itself (rclpy's ranges are closed, so the
    node checks that part after declaring).  ``dynamic_typing``: the value
    may be of another type than the default (a string or a list).
    """

    default: object
    description: str
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    dynamic_typing: bool = False

    def descriptor(self):
        from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

        d = ParameterDescriptor(description=self.description, read_only=True, dynamic_typing=self.dynamic_typing)
        if self.low is not None:
            if isinstance(self.default, float):
                d.floating_point_range = [
                    FloatingPointRange(
                        from_value=float(self.low), to_value=_FLOAT_MAX if self.high is None else float(self.high)
                    )
                ]
            else:
                d.integer_range = [
                    IntegerRange(from_value=int(self.low), to_value=_INT_MAX if self.high is None else int(self.high))
                ]
        return d

    def expected(self) -> str:
        """What a valid value is, in words: ``a number >= 0``, ``an integer >= 1``, ``a number in (0, 0.5]``."""
        kind = "a number" if isinstance(self.default, float) else "an integer"
        if self.high is None:
            return f"{kind} {'>' if self.low_open else '>='} {self.low:g}"
        return f"{kind} in {'(' if self.low_open else '['}{self.low:g}, {self.high:g}]"

    def check(self, name: str, value) -> None:
        """InputError unless ``value`` is in range (the range as :meth:`descriptor` states it, plus finiteness
        and ``low_open``, which rclpy does not check)."""
        if self.low is None:
            return
        ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
        if ok:
            ok = (value > self.low if self.low_open else value >= self.low) and (
                self.high is None or value <= self.high
            )
        if not ok:
            raise InputError(name, f"must be {self.expected()}, got {value!r}")


def declare(node, table: dict[str, Param]) -> dict:
    """Declare every parameter of ``table`` on ``node``; ``{name: value}``, every value in range (else InputError)."""
    from rclpy.exceptions import InvalidParameterValueException

    values = {}
    for name, p in table.items():
        try:
            node.declare_parameter(name, p.default, p.descriptor())
        except InvalidParameterValueException:
            # rclpy refused the value against the descriptor's range: say so as every other bad input is said.
            raise InputError(name, f"must be {p.expected()}") from None
        values[name] = node.get_parameter(name).value
        p.check(name, values[name])
    return values


def defaults(table: dict[str, Param]) -> dict:
    """``{name: default}`` of a table."""
    return {name: p.default for name, p in table.items()}


_NON_NEGATIVE = {"low": 0.0}
_POSITIVE = {"low": 0.0, "low_open": True}

SIM_NODE = {
    "map_path": Param("", "MovingAI .map or Nav2 map .yaml (required)"),
    "resolution": Param(1.0, "metres per cell of a MovingAI map", **_POSITIVE),
    "scen_path": Param("", "MovingAI .scen to spawn robots from"),
    "agents": Param(0, "robots from scen_path: its first N agents; 0: all", low=0),
    "robot_id_prefix": Param("robot_", "ids of scen robots: <prefix><index>"),
    "fleet_path": Param("", "fleet YAML (robots: robot_id, kind, cell, goal) to spawn robots from"),
    "seed": Param(0, "seed of the order moves execute in"),
    "step_resolution": Param(
        "random_order",
        "how a step's moves are resolved: random_order (the paper's rule: one "
        "by one in a random order, a move into an occupied cell fails) or shield (the collision "
        "shield: one conflict-free joint move from every robot's move and distribution)",
    ),
    "guidance": Param(
        "",
        "the shield's ranking (step_resolution shield): congestion (distances weighted by the traffic so far, "
        "remade every 16 steps) or none (true distance); empty: congestion in a lifelong run, else none",
    ),
    "step_timeout_s": Param(
        1.0, "longest wait for the robots' moves of a step; a missing move is STAY", **_NON_NEGATIVE
    ),
    "step_period_s": Param(0.0, "shortest time between two steps", **_NON_NEGATIVE),
    "per_robot_moves": Param(
        True,
        "take moves on each robot's <robot_id>/move as well as on fleet/moves; false: fleet/moves only "
        "(every planner batches its moves), which saves the sim a subscription per robot",
    ),
    "stale_after_missing": Param(
        3,
        "a robot whose planner sent no move for this many steps in a row shows STALE until it answers "
        "(cut off or dead); 0: never",
        low=0,
    ),
    "wait_for_planners_s": Param(30.0, "longest wait for every robot's first move (before step 1)", **_NON_NEGATIVE),
    "wait_for_subscribers": Param(
        "",
        "comma-separated node names (e.g. fleet_viz) that step 1 waits for on "
        "fleet/state, as long as wait_for_planners_s allows, so that a recording starts at state 0",
    ),
    "max_steps": Param(256, "end the episode after this many steps (a lifelong run lasts lifelong_steps)", low=0),
    "stop_when_solved": Param(True, "end the episode when every robot is on its goal (not in a lifelong run)"),
    "tasks_path": Param(
        "",
        "lifelong task file (JSON: each agent's start and goal sequence, MovingAI cells) to spawn robots "
        "<robot_id_prefix><index> from, in place of scen_path/fleet_path; empty: no task file",
    ),
    "lifelong": Param(False, "lifelong run with drawn goals for the robots of scen_path/fleet_path"),
    "lifelong_seed": Param(0, "seed of the drawn goals (lifelong)"),
    "lifelong_steps": Param(
        0,
        f"steps a lifelong run lasts; 0: the task file's max_steps, or {DEFAULT_DRAWN_STEPS} with drawn goals",
        low=0,
    ),
    "queue_preview": Param(
        8, "lifelong: the first this many of each robot's queued goals published on fleet/goal_queues", low=0
    ),
    "exit_when_done": Param(True, "exit the process once the episode ended"),
    "summary_path": Param("", "episode summary JSON written at the end"),
    "event_log_path": Param("", "JSONL log of every step and fleet change"),
    "resume_from": Param("", "event log of an earlier run: carry on from its last step (its robots, cells, goals)"),
    "physical_robots": Param(
        "", "comma-separated ids of spawned robots that are physical; step 1 waits for their bridges"
    ),
    "physical_timeout_s": Param(
        10.0, "longest wait for a physical robot to arrive; then it is held STALLED where it was", **_NON_NEGATIVE
    ),
    "physical_stale_s": Param(3.0, "a bridged robot with no report for this long is held STALE", **_NON_NEGATIVE),
    "rescue_timeout_s": Param(
        DEFAULT_RESCUE_TIMEOUT_S,
        "robots under rescue go back to their planners when the rescue "
        "planner says nothing for this long (it died or hangs); 0: never",
        **_NON_NEGATIVE,
    ),
}

# Both policy planners (planner_node, fleet_planner_node).
PLANNERS = ("primal", "pibt")  # POLICY's ``planner`` values

POLICY = {
    "planner": Param(
        "primal",
        "primal (the learned policy) or pibt (no model: each robot asks for its shortest-path move; under the "
        "sim's step_resolution shield the fleet steps as plain PIBT, the same moves whatever model is shipped)",
    ),
    "model_path": Param(
        "", "model file (.safetensors); empty: the shipped model (its shield model with step_resolution shield)"
    ),
    "distance_cap": Param(0.0, "goal distance cap of the observation; 0: the model's", **_NON_NEGATIVE),
    "decision_mode": Param("", "greedy or sample; empty: the model's, else greedy"),
    "seed": Param(0, "seed of sampled decisions (drawn per robot and step)"),
    "step_resolution": Param(
        "random_order",
        "the sim's step_resolution: with shield, moves into occupied cells "
        "are not filtered out (the shield lets a robot follow one that makes room)",
    ),
    # One thread: on a shared CPU torch's thread pool costs more than it brings (measured: 2 threads are
    # 2-5x slower on 2 busy cores), and per-robot processes must not fight each other.
    "torch_threads": Param(1, "torch CPU threads; 0: torch's default", low=0),
    "map_request_s": Param(
        5.0,
        "with no map on the latched map topic this long after start, ask the sim for it on fleet/get_map, "
        "again as often until one comes; 0: never ask",
        **_NON_NEGATIVE,
    ),
}
PLANNER_NODE = {
    "robot_id": Param("", "the robot this planner decides for (required)"),
    **POLICY,
}
# planner_container: its own parameter; its planner nodes read PLANNER_NODE's from the same --ros-args.
PLANNER_CONTAINER = {
    "robot_ids": Param(
        "",
        "robots to plan for, one planner node planner_<robot_id> each (a list, or comma-separated; required)",
        dynamic_typing=True,
    ),
}
FLEET_PLANNER_NODE = {
    # Dynamic typing so that both `robot_ids:=all` (a string) and a list are accepted.
    "robot_ids": Param("all", "robot ids to plan for (a list, or 'all' robots in fleet/state)", dynamic_typing=True),
    "batched_moves": Param(
        True, "send a step's moves as one FleetMoves on fleet/moves (false: a GridMove on each <robot_id>/move)"
    ),
    **POLICY,
}

RESCUE_PLANNER = {
    "stall_steps": Param(
        DEFAULT_STALL_STEPS,
        "rescue after this many steps without progress (a new robot on its goal, "
        "or the remaining distance at a new low)",
        low=1,
    ),
    "max_steps": Param(0, "the sim's episode cap (0: unknown); the rescue starts cap_margin steps before it", low=0),
    "cap_margin": Param(DEFAULT_CAP_MARGIN, "steps before max_steps at which the rescue starts regardless", low=0),
    "time_limit_s": Param(DEFAULT_TIME_LIMIT_S, "LaCAM's time limit per plan", **_POSITIVE),
    "seed": Param(0, "LaCAM's tie-breaking seed", low=0),
    "lifelong": Param(
        False,
        "the sim runs lifelong: a stall is a robot without progress to its current goal; "
        "a rescue lasts stall_steps / 2 steps (max_steps does not apply)",
    ),
}

AGV_BRIDGE = {
    "robot_id": Param("", "the robot's fleet id (required)"),
    "pose_topic": Param("", "the robot's pose; default <robot_id>/pose"),
    "pose_type": Param("pose", "pose (geometry_msgs/PoseStamped) or odometry (nav_msgs/Odometry)"),
    "command_mode": Param("waypoint", "waypoint (PoseStamped on goal_topic) or velocity (Twist on cmd_vel_topic)"),
    "goal_topic": Param("", "waypoint commands; default <robot_id>/goal_pose"),
    "cmd_vel_topic": Param("", "velocity commands; default <robot_id>/cmd_vel"),
    "max_speed": Param(0.5, "velocity mode: the commanded speed, m/s", **_POSITIVE),
    "tolerance": Param(
        0.25,
        "how far from a cell's centre a pose still snaps to it, a fraction of the cell",
        low=0.0,
        high=0.5,
        low_open=True,
    ),
    "move_timeout_s": Param(5.0, "a move not finished in this time is STALLED", **_POSITIVE),
    "stale_after_s": Param(1.0, "no pose for this long: STALE", **_POSITIVE),
    "report_period_s": Param(0.2, "report to the sim this often (and whenever a move ends)", **_POSITIVE),
    "join_goal": Param(
        [-1, -1], "[x, y]: add the robot to the fleet with this goal; [-1, -1]: the fleet has it already"
    ),
}

EMULATED_AGV = {
    "robot_id": Param("", "names the default topics (required)"),
    "start_x": Param(0.5, "start position in the map frame, m"),
    "start_y": Param(0.5, "start position in the map frame, m"),
    "max_speed": Param(1.0, "m/s", **_POSITIVE),
    "latency_s": Param(0.1, "delay from a command's arrival to its effect"),
    "pose_noise": Param(0.02, "standard deviation of the published pose, m"),
    "rate_hz": Param(20.0, "pose rate and simulation step", **_POSITIVE),
    "pose_type": Param("pose", "pose (geometry_msgs/PoseStamped) or odometry (nav_msgs/Odometry)"),
    "pose_topic": Param("", "default <robot_id>/pose"),
    "goal_topic": Param("", "waypoints; default <robot_id>/goal_pose"),
    "cmd_vel_topic": Param("", "velocity commands; default <robot_id>/cmd_vel"),
    "cmd_vel_timeout_s": Param(0.5, "stop when no velocity command came for this long"),
    "stall_after_s": Param(-1.0, "fault: stop moving this long after start (negative: never)"),
    "dropout_after_s": Param(-1.0, "fault: stop publishing the pose this long after start (negative: never)"),
    "seed": Param(0, "seed of the pose noise"),
}

FLEET_VIZ = {
    "rrd_path": Param("", "save the recording to this .rrd file (replay: rerun FILE.rrd)"),
    "spawn": Param(False, "spawn a native Rerun viewer and stream to it"),
    "serve": Param(False, "host a gRPC server on port for remote viewers: rerun rerun+http://HOST:PORT/proxy"),
    "port": Param(DEFAULT_PORT, "port of the spawned viewer or of the hosted server"),
    "connect_url": Param("", "stream to a running viewer or server, e.g. rerun+http://127.0.0.1:9876/proxy"),
    "fov": Param("", "whose 10x10 field of view to draw: all, none (empty) or comma-separated robot ids"),
    "trail_length": Param(10, "cells of each robot's trail"),
}

# Node name -> its table: what a params file may set for each (tests check the shipped YAML files against it).
NODES = {
    "sim_node": SIM_NODE,
    "planner_node": PLANNER_NODE,
    "planner_container": PLANNER_CONTAINER,
    "fleet_planner_node": FLEET_PLANNER_NODE,
    "rescue_planner": RESCUE_PLANNER,
    "agv_bridge": AGV_BRIDGE,
    "emulated_agv": EMULATED_AGV,
    "fleet_viz": FLEET_VIZ,
}
