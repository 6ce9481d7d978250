"""A whole fleet scene, as ``fleet_bringup`` starts it, for a ROS 2 install with ``ros2 launch``.

    ros2 launch primal_bringup fleet.launch.py map:=maps/random-20-30.map scen:=maps/random-20-30.scen agents:=8
    ros2 launch primal_bringup fleet.launch.py map:=... scen:=... fleet_planner:=true summary:=/tmp/summary.json
    ros2 launch primal_bringup fleet.launch.py map:=... tasks:=tasks.json lifelong_steps:=128

sim_node, and one planner_node per robot (``planners_per_process:=K``: the
per-robot planner nodes K to a planner_container process; or one
fleet_planner_node with ``fleet_planner:=true``), with the parameters fleet_bringup gives them
(``primal_bringup.bringup.node_parameters``); the launch ends when the sim ends
its episode.  Planners, bridges and emulated AGVs that exit are restarted after
``respawn_delay`` seconds (``respawn:=false``: not); the sim is not (a restarted
sim must resume from its event log, which only ``fleet_bringup`` does), and its
exit ends the launch.  Defaults are the nodes' own (``primal_ros.parameters``), as in
primal_sim's config/sim.yaml and primal_planner's config/planner.yaml.
"""

import os

from launch import LaunchDescription
from launch.actions import (
    DeclareLaunchArgument,
    EmitEvent,
    OpaqueFunction,
    RegisterEventHandler,
    SetEnvironmentVariable,
)
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from primal_bringup.supervisor import RespawnPolicy
from primal_ros.parameters import POLICY, RESCUE_PLANNER, SIM_NODE

ARGUMENTS = {
    "map": ("", "MovingAI .map or Nav2 map .yaml"),
    "scen": ("", "MovingAI .scen with the robots' starts and goals"),
    "tasks": ("", "lifelong scene: a task file's robots and goal sequences (in place of scen)"),
    "lifelong": (str(SIM_NODE["lifelong"].default).lower(), SIM_NODE["lifelong"].description),
    "lifelong_steps": (str(SIM_NODE["lifelong_steps"].default), SIM_NODE["lifelong_steps"].description),
    "agents": ("0", "the scenario's first N agents (0: all)"),
    "max_steps": (str(SIM_NODE["max_steps"].default), SIM_NODE["max_steps"].description),
    "seed": ("0", "seed of the sim's move order and of sampled decisions"),
    "summary": ("", "episode summary JSON path"),
    "event_log": ("", "per-step event log JSONL path"),
    "model": ("", "model file (empty: the shipped model)"),
    "decision_mode": ("", "greedy or sample (empty: the model's)"),
    "step_timeout": (str(SIM_NODE["step_timeout_s"].default), SIM_NODE["step_timeout_s"].description + ", seconds"),
    "step_resolution": (
        "",
        SIM_NODE["step_resolution"].description
        + f" (empty: shield with planner pibt, else {SIM_NODE['step_resolution'].default})",
    ),
    "guidance": ("", SIM_NODE["guidance"].description),
    "planner": ("primal", POLICY["planner"].description),
    "fleet_planner": (
        "false",
        "batched fleet_planner_node processes instead of one planner_node per robot: true (one) or their number",
    ),
    "planners_per_process": ("1", "per-robot planner nodes per planner_container process (1: a planner_node each)"),
    "physical": ("0", "the first K robots are physical: an emulated_agv and an agv_bridge each"),
    "rescue": ("false", "run the rescue planner: LaCAM finishes the scene when the policy stalls"),
    "stall_steps": (
        str(RESCUE_PLANNER["stall_steps"].default),
        "with rescue: " + RESCUE_PLANNER["stall_steps"].description,
    ),
    "rescue_timeout": (
        str(SIM_NODE["rescue_timeout_s"].default),
        SIM_NODE["rescue_timeout_s"].description + ", seconds",
    ),
    "respawn": ("true", "restart a planner, bridge or emulated AGV that exits (not the sim)"),
    "respawn_delay": (str(RespawnPolicy().delay_s), "seconds before such a restart"),
}


def _fleet_planners(value: str) -> int:
    """The ``fleet_planner`` argument as a number of fleet planner processes."""
    flags = {"true": 1, "false": 0}
    return flags[value.lower()] if value.lower() in flags else int(value)


def _nodes(context):
    from primal_bringup.bringup import (
        DDS_PROFILE_ENV,
        container_arguments,
        dds_profile,
        is_container,
        node_executable,
        node_parameters,
    )

    arg = {name: LaunchConfiguration(name).perform(context) for name in ARGUMENTS}
    nodes = node_parameters(
        arg["map"],
        arg["scen"],
        int(arg["agents"]),
        fleet_planner=_fleet_planners(arg["fleet_planner"]),
        planners_per_process=int(arg["planners_per_process"]),
        max_steps=int(arg["max_steps"]),
        seed=int(arg["seed"]),
        model_path=arg["model"],
        decision_mode=arg["decision_mode"],
        summary_path=arg["summary"],
        event_log_path=arg["event_log"],
        step_timeout_s=float(arg["step_timeout"]),
        step_resolution=arg["step_resolution"],
        guidance=arg["guidance"],
        planner=arg["planner"],
        physical=int(arg["physical"]),
        rescue=arg["rescue"].lower() in ("true", "1"),
        stall_steps=int(arg["stall_steps"]),
        rescue_timeout_s=float(arg["rescue_timeout"]),
        tasks_path=arg["tasks"],
        lifelong=arg["lifelong"].lower() in ("true", "1"),
        lifelong_steps=int(arg["lifelong_steps"]),
    )
    sim = Node(
        package=node_executable("sim_node")[0],
        executable="sim_node",
        name="sim_node",
        parameters=[nodes.pop("sim_node")],
        output="screen",
    )
    respawn = arg["respawn"].lower() in ("true", "1")
    # A container's node goes unnamed here (its own remap names it), so launch_ros gives its parameters to
    # every node of its process.
    planners = [
        Node(
            package=node_executable(name)[0],
            executable=node_executable(name)[1],
            name=None if is_container(name) else name,
            ros_arguments=container_arguments(name) if is_container(name) else None,
            parameters=[params],
            output="screen",
            respawn=respawn,
            respawn_delay=float(arg["respawn_delay"]),
        )
        for name, params in nodes.items()
    ]
    # The sim exits when its episode ends: so does the scene.
    stop = RegisterEventHandler(
        OnProcessExit(target_action=sim, on_exit=[EmitEvent(event=Shutdown(reason="episode ended"))])
    )
    # The caller's Fast DDS profile, if any; else the fleet's (see config/fastdds.xml).
    profile = SetEnvironmentVariable(DDS_PROFILE_ENV, os.environ.get(DDS_PROFILE_ENV) or dds_profile())
    return [profile, sim, *planners, stop]


def generate_launch_description():
    return LaunchDescription(
        [
            DeclareLaunchArgument(name, default_value=default, description=description)
            for name, (default, description) in ARGUMENTS.items()
        ]
        + [OpaqueFunction(function=_nodes)]
    )
