"""sim_node as a real process: the test process plays the planners and calls the services."""

import json

import numpy as np
import pytest

from fleet_helpers import assert_each_fails_in_one_line, executable, share
from primal.grid import EAST, NORTH, STAY
from primal.movingai import write_map
from ros_helpers import (
    require_ros_env,
    robot_states,
    wait_for_publishers,
    wait_for_service,
    wait_for_subscribers,
    wait_until,
)

SIM_NODE = executable("primal_sim", "sim_node")
SIM_CONFIG = share("primal_sim", "config", "sim.yaml")  # the shipped defaults

# 5 wide, 3 high; (2, 1) is an obstacle.
GRID = np.zeros((3, 5), dtype=bool)
GRID[1, 2] = True
FLEET = """robots:
  - {robot_id: a, cell: {x: 0, y: 0}, goal: {x: 2, y: 0}}
  - {robot_id: b, kind: physical, cell: [4, 2], goal: [4, 2]}
"""


@pytest.fixture(autouse=True)
def _ros_env():
    require_ros_env()


def start_sim(ros_processes, tmp_path, *params):
    write_map(tmp_path / "m.map", GRID)
    (tmp_path / "fleet.yaml").write_text(FLEET)
    args = [
        SIM_NODE,
        "--ros-args",
        "--params-file",
        SIM_CONFIG,
        "-p",
        f"map_path:={tmp_path / 'm.map'}",
        "-p",
        f"fleet_path:={tmp_path / 'fleet.yaml'}",
        "-p",
        f"summary_path:={tmp_path / 'summary.json'}",
        "-p",
        f"event_log_path:={tmp_path / 'events.jsonl'}",
    ]
    for p in params:
        args += ["-p", p]
    return ros_processes.start(args, name="sim_node")


def move(robot_id, step, action):
    from primal_msgs.msg import GridMove

    return GridMove(robot_id=robot_id, step=step, action=action, source="test")


def test_steps_follow_the_moves_bad_moves_are_ignored_and_the_summary_is_written(
    ros_node, ros_executor, ros_processes, tmp_path
):
    from primal_msgs.msg import FleetState, GridMove
    from primal_ros.interface import MOVE_QOS, STATE_QOS

    # The step timeout leaves this node time to answer each state, even on a loaded machine; b's silence at
    # step 2 costs one timeout.
    sim = start_sim(ros_processes, tmp_path, "step_timeout_s:=2.0", "wait_for_planners_s:=60.0", "max_steps:=20")
    states = {}
    ros_node.create_subscription(FleetState, "fleet/state", lambda m: states.setdefault(m.step, m), STATE_QOS)
    pubs = {rid: ros_node.create_publisher(GridMove, f"{rid}/move", MOVE_QOS) for rid in "ab"}
    for pub in pubs.values():
        wait_for_subscribers(pub, processes=[sim])
    # State 0 is repeated until the planners answer, so joining after the sim started loses nothing.
    wait_until(lambda: 0 in states, "fleet state 0", executor=ros_executor, processes=[sim])
    robots = {r.robot_id: r for r in robot_states(states[0])}
    assert (robots["a"].cell.x, robots["a"].cell.y, robots["b"].kind) == (0, 0, 1)
    assert states[0].header.frame_id == "map"

    for bad in (move("a", 5, EAST), move("b", 1, EAST), move("a", 1, 9)):
        pubs["a"].publish(bad)
    pubs["a"].publish(move("a", 1, EAST))
    pubs["a"].publish(move("a", 1, NORTH))  # a second move for step 1 (or, if it comes late, for a past step)
    pubs["b"].publish(move("b", 1, STAY))
    wait_until(lambda: 1 in states, "fleet state 1", executor=ros_executor, processes=[sim])
    robots = {r.robot_id: r for r in robot_states(states[1])}
    assert (robots["a"].cell.x, robots["a"].cell.y) == (1, 0) and robots["a"].last_action == EAST

    # b sends nothing for step 2: after step_timeout_s it stays and the step goes on.
    pubs["a"].publish(move("a", 2, EAST))
    # Both on goal: the episode ends, the summary is written and the node exits by itself, maybe before its
    # last state reaches this node (the summary below has the cells).
    wait_until(lambda: sim.returncode is not None, "sim_node to exit", executor=ros_executor, timeout=30)
    assert sim.returncode == 0, sim.describe()

    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["solved"] is True and summary["steps"] == 2 and summary["reason"] == "solved"
    assert summary["robots"][0] == {
        **summary["robots"][0],
        "robot_id": "a",
        "kind": "simulated",
        "cell": {"x": 2, "y": 0},
        "goal": {"x": 2, "y": 0},
    }
    assert summary["robots"][1]["kind"] == "physical" and summary["robots"][1]["cell"] == {"x": 4, "y": 2}
    assert summary["missing_moves"] == 1
    events = [json.loads(line) for line in (tmp_path / "events.jsonl").read_text().splitlines()]
    rejected = [e["reason"] for e in events if e["event"] == "rejected_move"]
    assert len(rejected) == 4 and any("is for step 5" in r for r in rejected)
    assert any("message names robot 'b'" in r for r in rejected) and any("action 9" in r for r in rejected)
    assert [e["step"] for e in events if e["event"] == "step"] == [1, 2]
    log = sim.stderr()
    assert "ignored move from 'a': action 9 is not in 0..4" in log


def test_services_validate_late_subscribers_get_the_map_and_the_node_keeps_running(
    ros_node, ros_executor, ros_processes, tmp_path
):
    from nav_msgs.msg import OccupancyGrid

    from primal_msgs.msg import FleetState, GridCell
    from primal_msgs.srv import AddRobot, RemoveRobot, SetGoal
    from primal_ros.interface import MAP_QOS, STATE_QOS

    sim = start_sim(ros_processes, tmp_path, "wait_for_planners_s:=60.0")
    states = []
    state_sub = ros_node.create_subscription(FleetState, "fleet/state", states.append, STATE_QOS)
    wait_for_publishers(state_sub, processes=[sim])
    # The sim published the map before its fleet state publisher was seen: only transient local brings it now.
    maps = []
    ros_node.create_subscription(OccupancyGrid, "map", maps.append, MAP_QOS)
    wait_until(lambda: maps, "the map", executor=ros_executor, processes=[sim])
    m = maps[0]
    assert (m.info.width, m.info.height, m.header.frame_id) == (5, 3, "map")
    assert [m.data[y * 5 + x] for x, y in ((2, 1), (0, 0), (4, 2))] == [100, 0, 0]

    def call(srv_type, name, **fields):
        client = ros_node.create_client(srv_type, name)
        wait_for_service(client, processes=[sim])
        future = client.call_async(srv_type.Request(**fields))
        wait_until(future.done, f"{name} answer", executor=ros_executor, processes=[sim])
        return future.result()

    cell = lambda x, y: GridCell(x=x, y=y)  # noqa: E731
    for fields, reason in (
        ({"robot_id": "c", "cell": cell(2, 1), "goal": cell(3, 0)}, "cell (2, 1) is an obstacle"),
        ({"robot_id": "c", "cell": cell(0, 0), "goal": cell(3, 0)}, "occupied by robot a"),
        ({"robot_id": "c", "cell": cell(7, 0), "goal": cell(3, 0)}, "outside the 5x3 map"),
        ({"robot_id": "a", "cell": cell(3, 0), "goal": cell(3, 1)}, "already in the fleet"),
        ({"robot_id": "", "cell": cell(3, 0), "goal": cell(3, 1)}, "robot id ''"),
        ({"robot_id": "c", "cell": cell(3, 0), "goal": cell(2, 0)}, "already robot a's goal"),
        ({"robot_id": "c", "kind": 9, "cell": cell(3, 0), "goal": cell(3, 1)}, "kind must be one of"),
    ):
        answer = call(AddRobot, "fleet/add_robot", **fields)
        assert not answer.success and reason in answer.message and "\n" not in answer.message, (fields, answer)
    answer = call(AddRobot, "fleet/add_robot", robot_id="c", cell=cell(3, 0), goal=cell(3, 1))
    assert answer.success, answer.message
    assert not call(SetGoal, "fleet/set_goal", robot_id="ghost", goal=cell(1, 1)).success
    answer = call(SetGoal, "fleet/set_goal", robot_id="c", goal=cell(2, 1))
    assert not answer.success and "is an obstacle" in answer.message
    assert call(SetGoal, "fleet/set_goal", robot_id="c", goal=cell(1, 2)).success
    assert not call(RemoveRobot, "fleet/remove_robot", robot_id="ghost").success
    assert call(RemoveRobot, "fleet/remove_robot", robot_id="b").success
    sim.assert_running()

    # c joins with the next state: once a (the only robot of state 0 left) has moved, step 1 shows the changes.
    from primal_msgs.msg import GridMove
    from primal_ros.interface import MOVE_QOS

    pub = ros_node.create_publisher(GridMove, "a/move", MOVE_QOS)
    wait_for_subscribers(pub, processes=[sim])
    pub.publish(move("a", 1, STAY))

    def robots_now():
        return (
            {r.robot_id: (r.cell.x, r.cell.y, r.goal.x, r.goal.y) for r in robot_states(states[-1])} if states else {}
        )

    wait_until(
        lambda: robots_now() == {"a": (0, 0, 2, 0), "c": (3, 0, 1, 2)},
        "fleet state with robot c",
        executor=ros_executor,
        processes=[sim],
    )

    def events():  # the sim writes a step's line just after publishing its state
        return [json.loads(line)["event"] for line in (tmp_path / "events.jsonl").read_text().splitlines()]

    wait_until(lambda: "step" in events(), "the step in the event log", processes=[sim])
    assert events() == ["add_robot", "add_robot", "start", "add_robot", "set_goal", "remove_robot", "step"]
    assert states[-1].step == 1


def test_bad_parameters_and_maps_fail_in_one_line(ros_processes, tmp_path):
    write_map(tmp_path / "m.map", GRID)
    (tmp_path / "fleet.yaml").write_text("robots: [{robot_id: a, cell: [2, 1], goal: [0, 0]}]\n")
    runs = [
        (["-p", f"map_path:={tmp_path / 'nothing.map'}"], "nothing.map: no such file"),
        (
            ["-p", f"map_path:={tmp_path / 'm.map'}", "-p", f"fleet_path:={tmp_path / 'fleet.yaml'}"],
            "fleet.yaml: a: cell (2, 1) is an obstacle",
        ),
        (["-p", f"map_path:={tmp_path / 'm.map'}", "-p", "step_timeout_s:=-1.0"], "step_timeout_s: must be"),
        ([], "map_path: parameter is required"),
        (
            ["-p", f"map_path:={tmp_path / 'm.map'}", "-p", f"tasks_path:={tmp_path / 'none.json'}"],
            "none.json: no such file",
        ),
        (["-p", f"map_path:={tmp_path / 'm.map'}", "-p", "lifelong:=true"], "lifelong: needs the robots of scen_path"),
        (
            ["-p", f"map_path:={tmp_path / 'm.map'}", "-p", "guidance:=traffic"],
            "guidance: must be one of none, congestion or empty, got 'traffic'",
        ),
    ]
    assert_each_fails_in_one_line(ros_processes, [SIM_NODE, "--ros-args"], runs, "sim_node")
