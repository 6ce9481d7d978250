"""Physical robots over real DDS: agv_bridge against a test-played robot, sim_node with an emulated AGV, and
a hybrid fleet_bringup run (emulated physical robots beside simulated ones) that must reach every goal."""

import json
import math

import numpy as np
import pytest

from fleet_helpers import DATA, STAND_IN_BRINGUP, executable
from primal.fleet import RobotStatus
from primal.grid import EAST
from primal.movingai import write_map
from ros_helpers import require_ros_env, robot_states, wait_for_publishers, wait_for_subscribers, wait_until

BRIDGE = executable("primal_sim", "agv_bridge")
AGV = executable("primal_sim", "emulated_agv")
SIM_NODE = executable("primal_sim", "sim_node")
BRINGUP = executable("primal_bringup", "fleet_bringup")


@pytest.fixture(autouse=True)
def _ros_env():
    require_ros_env()


def _map_msg(grid, resolution=1.0, origin=(0.0, 0.0)):
    from primal_ros.interface import grid_to_map_msg

    return grid_to_map_msg(grid, resolution, (*origin, 0.0))


def _pose(x, y):
    from geometry_msgs.msg import PoseStamped

    msg = PoseStamped()
    msg.header.frame_id = "map"
    msg.pose.position.x, msg.pose.position.y = float(x), float(y)
    msg.pose.orientation.w = 1.0
    return msg


def _start_bridge(ros_processes, rid, *params):
    args = [BRIDGE, "--ros-args", "-r", f"__node:=bridge_{rid}", "-p", f"robot_id:={rid}"]
    for p in params:
        args += ["-p", p]
    return ros_processes.start(args, name=f"bridge_{rid}")


def test_bridge_snaps_reports_and_declares_a_move_that_does_not_arrive_stalled(ros_node, ros_executor, ros_processes):
    """Robot 'r' (0.5 m cells, map origin (-1, -1)) takes a waypoint and never moves; robot 'q' sends NaN, an
    off-map pose, then nothing."""
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import OccupancyGrid

    from primal_msgs.msg import GridMove, RobotState
    from primal_ros.interface import MAP_QOS, MOVE_QOS

    procs = [
        _start_bridge(ros_processes, "r", "move_timeout_s:=1.0", "report_period_s:=0.1"),
        _start_bridge(ros_processes, "q", "stale_after_s:=0.5", "report_period_s:=0.1"),
    ]
    grid = np.zeros((4, 6), dtype=bool)
    grid[2, 3] = True
    map_pub = ros_node.create_publisher(OccupancyGrid, "map", MAP_QOS)
    map_pub.publish(_map_msg(grid, 0.5, (-1.0, -1.0)))
    reports = {"r": [], "q": []}
    goals = []
    for rid in reports:
        ros_node.create_subscription(RobotState, f"{rid}/report", lambda m, rid=rid: reports[rid].append(m), MOVE_QOS)
    goal_sub = ros_node.create_subscription(PoseStamped, "r/goal_pose", goals.append, 10)
    pose_pub = {rid: ros_node.create_publisher(PoseStamped, f"{rid}/pose", 10) for rid in reports}
    cmd_pub = ros_node.create_publisher(GridMove, "r/command", MOVE_QOS)
    for pub in (*pose_pub.values(), cmd_pub):
        wait_for_subscribers(pub, executor=ros_executor, processes=procs)
    wait_for_publishers(goal_sub, executor=ros_executor, processes=procs)

    def last(rid):
        return reports[rid][-1] if reports[rid] else None

    def until(rid, status, what, pose=None, timeout=15):
        def check():
            if pose is not None:
                pose_pub[rid].publish(pose)
            m = last(rid)
            return m is not None and m.status == status

        wait_until(check, what, executor=ros_executor, processes=procs, timeout=timeout)
        return last(rid)

    # Cell (2, 1)'s centre is (-1 + 2.5 * 0.5, -1 + 1.5 * 0.5) = (0.25, -0.25); 0.1 m off is 0.2 cells: snaps.
    at = _pose(0.25 + 0.1, -0.25 - 0.05)
    m = until("r", RobotStatus.IDLE, "r idle on a cell", pose=at)
    assert (m.cell.x, m.cell.y, m.kind) == (2, 1, 1)
    cmd_pub.publish(GridMove(robot_id="r", step=7, action=EAST, source="sim"))
    m = until("r", RobotStatus.MOVING, "r moving", pose=at)
    wait_until(lambda: goals, "a waypoint", executor=ros_executor, processes=procs)
    assert (goals[0].header.frame_id, goals[0].pose.position.x, goals[0].pose.position.y) == ("map", 0.75, -0.25)
    m = until("r", RobotStatus.STALLED, "r stalled", pose=at)
    assert (m.cell.x, m.cell.y, m.last_update_step) == (2, 1, 7)  # held where it was, never teleported
    for rid_pose, status in ((_pose(math.nan, 0.0), RobotStatus.LOST), (_pose(5.0, 0.0), RobotStatus.LOST)):
        until("q", status, "q lost", pose=rid_pose)
    until("q", RobotStatus.STALE, "q stale (no pose)")


def test_sim_holds_a_stalled_emulated_agv_in_its_last_confirmed_cell(ros_node, ros_executor, ros_processes, tmp_path):
    """An emulated AGV (odometry) that stalls from the start: the sim sends its approved move, the bridge
    times out, the sim publishes it STALLED where it was and keeps it there."""
    from primal_msgs.msg import FleetState, GridMove
    from primal_ros.interface import MOVE_QOS, STATE_QOS

    grid = np.zeros((3, 5), dtype=bool)
    write_map(tmp_path / "m.map", grid)
    (tmp_path / "fleet.yaml").write_text("robots:\n  - {robot_id: p, cell: [1, 1], goal: [4, 1]}\n")
    procs = [
        ros_processes.start(
            [
                SIM_NODE,
                "--ros-args",
                "-p",
                f"map_path:={tmp_path / 'm.map'}",
                "-p",
                f"fleet_path:={tmp_path / 'fleet.yaml'}",
                "-p",
                "physical_robots:=p",
                "-p",
                "step_timeout_s:=30.0",
                "-p",
                "physical_timeout_s:=10.0",
                "-p",
                f"event_log_path:={tmp_path / 'events.jsonl'}",
            ],
            name="sim_node",
        ),
        ros_processes.start(
            [
                AGV,
                "--ros-args",
                "-p",
                "robot_id:=p",
                "-p",
                "start_x:=1.5",
                "-p",
                "start_y:=1.5",
                "-p",
                "pose_type:=odometry",
                "-p",
                "stall_after_s:=0.0",
            ],
            name="emulated_agv",
        ),
        _start_bridge(ros_processes, "p", "pose_type:=odometry", "move_timeout_s:=1.0"),
    ]
    states = {}
    state_sub = ros_node.create_subscription(
        FleetState, "fleet/state", lambda m: states.setdefault(m.step, m), STATE_QOS
    )
    move_pub = ros_node.create_publisher(GridMove, "p/move", MOVE_QOS)
    wait_for_subscribers(move_pub, executor=ros_executor, processes=procs, timeout=30)
    wait_for_publishers(state_sub, executor=ros_executor, processes=procs, timeout=30)
    wait_until(lambda: 0 in states, "state 0", executor=ros_executor, processes=procs, timeout=30)
    for step in (1, 2):
        move_pub.publish(GridMove(robot_id="p", step=step, action=EAST, source="test"))
        wait_until(
            lambda step=step: step in states, f"state {step}", executor=ros_executor, processes=procs, timeout=30
        )
        (p,) = robot_states(states[step])
        assert (p.kind, p.cell.x, p.cell.y, p.status, p.last_move_failed) == (1, 1, 1, RobotStatus.STALLED, True)
    ros_processes.stop(procs[0])
    events = [json.loads(line) for line in (tmp_path / "events.jsonl").read_text().splitlines()]
    holds = [e for e in events if e["event"] == "hold"]
    assert holds and holds[0]["status"] == "stalled" and holds[0]["cell"] == {"x": 1, "y": 1}
    steps = [e for e in events if e["event"] == "step"]
    assert [r["to"] for e in steps for r in e["robots"]] == [{"x": 1, "y": 1}] * len(steps)


def test_hybrid_fleet_with_emulated_physical_robots_reaches_every_goal_safely(ros_processes, tmp_path):
    proc = ros_processes.start(
        [
            BRINGUP,
            "--map",
            DATA / "sparse-20.map",
            "--scen",
            DATA / "sparse-20.scen",
            "--agents",
            "4",
            "--physical",
            "2",
            "--max-steps",
            "64",
            *STAND_IN_BRINGUP,
            "--step-timeout",
            "10",
            "--summary",
            tmp_path / "summary.json",
            "--event-log",
            tmp_path / "events.jsonl",
        ],
        name="fleet_bringup",
    )
    wait_until(lambda: proc.returncode is not None, "fleet_bringup to finish", timeout=150)
    assert proc.returncode == 0, proc.describe()
    assert "2 of them physical" in proc.stdout()
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["solved"], summary
    assert [r["kind"] for r in summary["robots"]] == ["physical", "physical", "simulated", "simulated"]
    assert all(r["moves"] > 0 for r in summary["robots"][:2])
    events = [json.loads(line) for line in (tmp_path / "events.jsonl").read_text().splitlines()]
    steps = [e for e in events if e["event"] == "step"]
    assert len(steps) == summary["steps"]
    # A start-up hold (a pose late while the planners load torch) must be released before the first step.
    assert all(e["step"] == 0 for e in events if e["event"] == "hold"), events
    held = set()
    for e in events[: events.index(steps[0])]:
        if e["event"] in ("hold", "release"):
            held = held | {e["robot_id"]} if e["event"] == "hold" else held - {e["robot_id"]}
    assert not held, events
    for e in steps:
        before = {r["robot_id"]: (r["from"]["x"], r["from"]["y"]) for r in e["robots"]}
        after = {r["robot_id"]: (r["to"]["x"], r["to"]["y"]) for r in e["robots"]}
        assert len(set(after.values())) == len(after), f"step {e['step']}: a shared cell"
        for a in after:
            for b in after:
                assert not (a != b and after[a] == before[b] and after[b] == before[a]), f"step {e['step']}: swap"
            # A physical robot's cell is entered by nobody in the step it leaves it.
            if a in ("robot_0", "robot_1") and after[a] != before[a]:
                assert before[a] not in [after[b] for b in after if b != a]


def test_velocity_commands_drive_an_emulated_agv_onto_the_next_cells(ros_node, ros_executor, ros_processes, tmp_path):
    from primal_msgs.msg import FleetState, GridMove
    from primal_ros.interface import MOVE_QOS, STATE_QOS

    write_map(tmp_path / "m.map", np.zeros((3, 5), dtype=bool))
    (tmp_path / "fleet.yaml").write_text("robots:\n  - {robot_id: v, cell: [1, 1], goal: [3, 1]}\n")
    procs = [
        ros_processes.start(
            [
                SIM_NODE,
                "--ros-args",
                "-p",
                f"map_path:={tmp_path / 'm.map'}",
                "-p",
                f"fleet_path:={tmp_path / 'fleet.yaml'}",
                "-p",
                "physical_robots:=v",
                "-p",
                "step_timeout_s:=30.0",
                "-p",
                f"summary_path:={tmp_path / 'summary.json'}",
            ],
            name="sim_node",
        ),
        ros_processes.start(
            [
                AGV,
                "--ros-args",
                "-p",
                "robot_id:=v",
                "-p",
                "start_x:=1.5",
                "-p",
                "start_y:=1.5",
                "-p",
                "max_speed:=1.5",
            ],
            name="emulated_agv",
        ),
        _start_bridge(
            ros_processes,
            "v",
            "command_mode:=velocity",
            "max_speed:=1.0",
            "move_timeout_s:=5.0",
            "report_period_s:=0.05",
        ),
    ]
    states = {}
    ros_node.create_subscription(FleetState, "fleet/state", lambda m: states.setdefault(m.step, m), STATE_QOS)
    move_pub = ros_node.create_publisher(GridMove, "v/move", MOVE_QOS)
    wait_for_subscribers(move_pub, executor=ros_executor, processes=procs, timeout=30)
    wait_until(lambda: 0 in states, "state 0", executor=ros_executor, processes=procs, timeout=30)
    move_pub.publish(GridMove(robot_id="v", step=1, action=EAST, source="test"))
    wait_until(lambda: 1 in states, "state 1", executor=ros_executor, processes=procs, timeout=30)
    (v,) = robot_states(states[1])
    assert (v.cell.x, v.cell.y, v.last_move_failed) == (2, 1, False), v
    # Step 2 solves the scene: the sim may exit before its last state reaches this node, so the cell it
    # ended on is read from its summary.
    move_pub.publish(GridMove(robot_id="v", step=2, action=EAST, source="test"))
    wait_until(lambda: procs[0].returncode is not None, "the sim to end (solved)", executor=ros_executor, timeout=30)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["solved"] and summary["steps"] == 2, summary
    (v,) = summary["robots"]
    assert (v["cell"]["x"], v["cell"]["y"]) == (3, 1), v
