"""The fleet when parts of it fail or change at runtime, over real DDS: a planner killed and restarted,
robots added and removed and goals changed mid-run, physical robots whose pose or bridge goes silent."""

import json

import numpy as np
import pytest

from fleet_helpers import DATA, STAND_IN_PLANNER, STAND_IN_SIM, executable
from primal.fleet import RobotStatus
from primal.grid import EAST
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
PLANNER = executable("primal_planner", "planner_node")
FLEET_PLANNER = executable("primal_planner", "fleet_planner_node")
BRIDGE = executable("primal_sim", "agv_bridge")
AGV = executable("primal_sim", "emulated_agv")
MAP, SCEN = DATA / "sparse-20.map", DATA / "sparse-20.scen"


@pytest.fixture(autouse=True)
def _ros_env():
    require_ros_env()


# Scenes run with step_period_s 0.3, so that the test acts on a fleet still under way, and with the stand-in
# planner (fleet_helpers.STAND_IN_PLANNER).
def start_sim(ros_processes, tmp_path, agents, *params):
    args = [
        SIM_NODE,
        "--ros-args",
        "-p",
        f"map_path:={MAP}",
        "-p",
        f"scen_path:={SCEN}",
        "-p",
        f"agents:={agents}",
        "-p",
        f"summary_path:={tmp_path / 'summary.json'}",
        "-p",
        f"event_log_path:={tmp_path / 'events.jsonl'}",
        "-p",
        STAND_IN_SIM,
    ]
    for p in params:
        args += ["-p", p]
    return ros_processes.start(args, name="sim_node")


def start_planner(ros_processes, rid, *ros_args):
    return ros_processes.start(
        [
            PLANNER,
            "--ros-args",
            "-r",
            f"__node:=planner_{rid}",
            "-p",
            f"robot_id:={rid}",
            "-p",
            STAND_IN_PLANNER,
            *ros_args,
        ],
        name=f"planner_{rid}",
    )


def watch_states(ros_node):
    from primal_msgs.msg import FleetState
    from primal_ros.interface import STATE_QOS

    states = {}
    sub = ros_node.create_subscription(FleetState, "fleet/state", lambda m: states.setdefault(m.step, m), STATE_QOS)
    return states, sub


def cells(msg):
    return {r.robot_id: (r.cell.x, r.cell.y) for r in robot_states(msg)}


def read_run(tmp_path):
    summary = json.loads((tmp_path / "summary.json").read_text())
    events = [json.loads(line) for line in (tmp_path / "events.jsonl").read_text().splitlines()]
    return summary, events


def test_a_killed_planners_robot_stays_an_obstacle_and_a_restarted_one_finishes(
    ros_node, ros_executor, ros_processes, tmp_path
):
    # Steps of 0.8 s: robot_1 must still be on its way when this node, which may trail the sim on a loaded
    # machine, sees state 2 and kills its planner.
    sim = start_sim(ros_processes, tmp_path, 4, "step_timeout_s:=0.4", "max_steps:=150", "step_period_s:=0.8")
    planners = {f"robot_{i}": start_planner(ros_processes, f"robot_{i}") for i in range(4)}
    states, sub = watch_states(ros_node)
    wait_for_publishers(sub, executor=ros_executor, processes=[sim])
    # Any state from 2 on (the sim may have stepped before this subscriber matched).
    wait_until(lambda: states and max(states) >= 2, "state 2", executor=ros_executor, processes=[sim], timeout=60)
    # kill -9 at once: robot_1's goal is 7 cells (5.6 s of steps) away, so it is not there yet
    # however well the policy drives it (a graceful stop could take long enough for it to arrive).
    ros_processes.stop(planners["robot_1"], grace_s=0.0)
    killed_at = max(states)
    wait_until(
        lambda: max(states) >= killed_at + 8,
        "8 steps without robot_1's planner",
        executor=ros_executor,
        processes=[sim],
        timeout=60,
    )
    # The moves it sent before it died may still be executed: this node's view of the steps can trail the
    # sim's on a loaded machine, so robot_1 is judged from two steps after the kill on.
    held = {cells(states[k])["robot_1"] for k in range(killed_at + 2, max(states) + 1)}
    assert len(held) == 1, f"robot_1 moved without a planner: {held}"
    others_moved = any(
        cells(states[k])[r] != cells(states[killed_at])[r]
        for k in range(killed_at + 1, max(states) + 1)
        for r in ("robot_0", "robot_2", "robot_3")
    )
    assert others_moved or all(r.cell == r.goal for r in robot_states(states[killed_at]) if r.robot_id != "robot_1")
    start_planner(ros_processes, "robot_1")
    wait_until(lambda: sim.returncode is not None, "the sim to finish", timeout=120)
    summary, events = read_run(tmp_path)
    assert summary["solved"], summary
    missing = [
        e["step"]
        for e in events
        if e["event"] == "step"
        for r in e["robots"]
        if r["robot_id"] == "robot_1" and r["move"] == "missing"
    ]
    assert len(missing) >= 6
    for e in events:
        if e["event"] == "step":  # the cell of a robot without a planner is entered by nobody
            for r in e["robots"]:
                if r["robot_id"] == "robot_1" and r["move"] == "missing":
                    assert [o for o in e["robots"] if o["to"] == r["from"] and o is not r] == []


def test_a_planner_that_missed_the_latched_map_asks_for_it_and_the_summary_names_a_silent_robot(
    ros_processes, tmp_path
):
    """robot_1's planner hears nothing on ``map`` (remapped away): it asks fleet/get_map and its robot
    finishes.  robot_2 has no planner at all (it starts on its goal, so the fleet still solves)."""
    robots = {"robot_0": ([2, 2], [6, 2]), "robot_1": ([2, 10], [6, 10]), "robot_2": ([15, 15], [15, 15])}
    fleet = {"robots": [{"robot_id": r, "cell": c, "goal": g} for r, (c, g) in robots.items()]}
    (tmp_path / "fleet.yaml").write_text(json.dumps(fleet))  # JSON is YAML
    params = (
        f"map_path:={MAP}",
        f"fleet_path:={tmp_path / 'fleet.yaml'}",
        f"summary_path:={tmp_path / 'summary.json'}",
        f"event_log_path:={tmp_path / 'events.jsonl'}",
        "step_timeout_s:=0.3",
        "wait_for_planners_s:=20.0",
        "max_steps:=100",
        STAND_IN_SIM,
    )
    sim = ros_processes.start([SIM_NODE, "--ros-args", *[a for p in params for a in ("-p", p)]], name="sim_node")
    start_planner(ros_processes, "robot_0")
    deaf = start_planner(ros_processes, "robot_1", "-r", "map:=unheard_map", "-p", "map_request_s:=1.0")
    wait_until(lambda: sim.returncode is not None, "the sim to finish", processes=[deaf], timeout=180)
    assert "map 20x20 from fleet/get_map" in deaf.stderr(), deaf.describe()
    assert "no map on /unheard_map after 1 s: asking fleet/get_map" in deaf.stderr()
    summary, _ = read_run(tmp_path)
    assert summary["solved"], summary
    silent = {r["robot_id"]: r for r in summary["silent_robots"]}
    steps = summary["steps"]
    assert silent["robot_2"] == {
        "robot_id": "robot_2",
        "missing_moves": steps,
        "first_missing_step": 1,
        "last_missing_step": steps,
        "never_answered": True,
    }
    assert not silent.get("robot_1", {}).get("never_answered")
    assert "step 1: gave up waiting for the planners of robot_2 after 20.0 s (wait_for_planners_s)" in sim.stderr()
    assert f"robot_2: no move in {steps} steps (steps 1-{steps}): its planner never answered" in sim.stderr()


def test_robots_added_removed_and_goals_changed_at_runtime_all_finish(ros_node, ros_executor, ros_processes, tmp_path):
    from primal_msgs.msg import GridCell
    from primal_msgs.srv import AddRobot, RemoveRobot, SetGoal

    # robot_2 has no planner: the scene cannot be solved before the test removes it, however fast the others
    # are (a missing move costs a step 0.5 s).
    sim = start_sim(ros_processes, tmp_path, 3, "step_timeout_s:=0.5", "wait_for_planners_s:=10.0", "max_steps:=150")
    ros_processes.start(
        [FLEET_PLANNER, "--ros-args", "-p", "robot_ids:=[robot_0, robot_1, late]", "-p", STAND_IN_PLANNER],
        name="fleet_planner",
    )
    states, sub = watch_states(ros_node)
    clients = {
        srv: ros_node.create_client(t, f"fleet/{srv}")
        for srv, t in (("add_robot", AddRobot), ("remove_robot", RemoveRobot), ("set_goal", SetGoal))
    }
    for c in clients.values():
        wait_for_service(c, executor=ros_executor, processes=[sim])
    wait_until(lambda: states and max(states) >= 2, "state 2", executor=ros_executor, processes=[sim], timeout=60)

    def call(srv, request):
        future = clients[srv].call_async(request)
        wait_until(future.done, srv, executor=ros_executor, processes=[sim])
        assert future.result().success, future.result().message

    call("add_robot", AddRobot.Request(robot_id="late", kind=0, cell=GridCell(x=5, y=10), goal=GridCell(x=8, y=12)))
    call("set_goal", SetGoal.Request(robot_id="robot_0", goal=GridCell(x=16, y=8)))
    call("remove_robot", RemoveRobot.Request(robot_id="robot_2"))
    wait_until(lambda: sim.returncode is not None, "the sim to finish", timeout=120)
    summary, events = read_run(tmp_path)
    assert summary["solved"], summary
    final = {r["robot_id"]: (r["cell"], r["goal"]) for r in summary["robots"]}
    assert sorted(final) == ["late", "robot_0", "robot_1"]
    assert final["robot_0"] == ({"x": 16, "y": 8}, {"x": 16, "y": 8})
    assert final["late"] == ({"x": 8, "y": 12}, {"x": 8, "y": 12})
    assert [e["event"] for e in events if e["event"] in ("set_goal", "remove_robot")] == ["set_goal", "remove_robot"]


def test_physical_robots_whose_pose_or_bridge_goes_silent_are_held_stale(
    ros_node, ros_executor, ros_processes, tmp_path
):
    """'d''s emulated AGV stops publishing its pose (its bridge reports STALE); 's''s bridge is killed (the sim
    hears nothing for physical_stale_s). Both are held where they are, STALE, and their moves do not run."""
    from primal_msgs.msg import GridMove
    from primal_ros.interface import MOVE_QOS

    write_map(tmp_path / "m.map", np.zeros((4, 6), dtype=bool))
    (tmp_path / "fleet.yaml").write_text(
        "robots:\n  - {robot_id: d, cell: [0, 0], goal: [5, 0]}\n  - {robot_id: s, cell: [0, 3], goal: [5, 3]}\n"
    )
    sim = ros_processes.start(
        [
            SIM_NODE,
            "--ros-args",
            "-p",
            f"map_path:={tmp_path / 'm.map'}",
            "-p",
            f"fleet_path:={tmp_path / 'fleet.yaml'}",
            "-p",
            "physical_robots:=d,s",
            "-p",
            "step_timeout_s:=0.3",
            "-p",
            "physical_stale_s:=1.0",
            "-p",
            "max_steps:=100000",
            "-p",
            "stale_after_missing:=0",  # the test sends no moves between its checks: STALE here is the bridges' hold
        ],
        name="sim_node",
    )
    ros_processes.start([AGV, "--ros-args", "-p", "robot_id:=d", "-p", "dropout_after_s:=8.0"], name="agv_d")
    ros_processes.start([AGV, "--ros-args", "-p", "robot_id:=s", "-p", "start_y:=3.5"], name="agv_s")
    ros_processes.start(
        [BRIDGE, "--ros-args", "-r", "__node:=bridge_d", "-p", "robot_id:=d", "-p", "stale_after_s:=0.5"],
        name="bridge_d",
    )
    bridge_s = ros_processes.start(
        [BRIDGE, "--ros-args", "-r", "__node:=bridge_s", "-p", "robot_id:=s"], name="bridge_s"
    )
    states, sub = watch_states(ros_node)
    pubs = {rid: ros_node.create_publisher(GridMove, f"{rid}/move", MOVE_QOS) for rid in "ds"}
    for pub in pubs.values():
        wait_for_subscribers(pub, executor=ros_executor, processes=[sim])
    wait_for_publishers(sub, executor=ros_executor, processes=[sim], timeout=30)
    wait_until(lambda: 0 in states, "state 0", executor=ros_executor, processes=[sim], timeout=30)
    for rid, pub in pubs.items():  # step 1 then waits for the bridges alone
        pub.publish(GridMove(robot_id=rid, step=1, action=0, source="test"))
    wait_until(
        lambda: 1 in states, "state 1 (both bridges reported)", executor=ros_executor, processes=[sim], timeout=30
    )

    def status(rid):
        return next(r.status for r in robot_states(states[max(states)]) if r.robot_id == rid)

    # Until a bridge has a pose it reports STALE too: wait for both to be fine first.
    wait_until(
        lambda: status("d") == RobotStatus.IDLE and status("s") == RobotStatus.IDLE,
        "both robots idle",
        executor=ros_executor,
        processes=[sim],
        timeout=30,
    )
    ros_processes.stop(bridge_s)

    wait_until(
        lambda: status("d") == RobotStatus.STALE and status("s") == RobotStatus.STALE,
        "both robots STALE",
        executor=ros_executor,
        processes=[sim],
        timeout=30,
    )
    k = max(states)
    for rid, pub in pubs.items():
        pub.publish(GridMove(robot_id=rid, step=k + 1, action=EAST, source="test"))
    wait_until(lambda: k + 1 in states, f"state {k + 1}", executor=ros_executor, processes=[sim])
    assert cells(states[k + 1]) == {"d": (0, 0), "s": (0, 3)}
    assert all(r.status == RobotStatus.STALE and r.last_move_failed for r in robot_states(states[k + 1]))


def test_a_restarted_sim_resumes_from_its_event_log_and_nothing_moves_meanwhile(
    ros_node, ros_executor, ros_processes, tmp_path
):
    import os
    import signal
    import time

    from primal_msgs.msg import FleetState
    from primal_ros.interface import STATE_QOS

    log = tmp_path / "events.jsonl"
    # Steps of 1 s until the kill: the scene is solved in about 8 steps, and this node may trail the sim.
    sim = start_sim(ros_processes, tmp_path, 3, "step_timeout_s:=5.0", "max_steps:=150", "step_period_s:=1.0")
    planner = ros_processes.start(
        [FLEET_PLANNER, "--ros-args", "-p", "robot_ids:=all", "-p", STAND_IN_PLANNER], name="fleet_planner"
    )
    seen = []
    sub = ros_node.create_subscription(FleetState, "fleet/state", seen.append, STATE_QOS)
    wait_for_publishers(sub, executor=ros_executor, processes=[sim])
    wait_until(lambda: seen and seen[-1].step >= 3, "state 3", executor=ros_executor, processes=[sim], timeout=60)
    os.kill(sim.pid, signal.SIGKILL)  # no goodbye: the authority is simply gone
    wait_until(lambda: sim.returncode is not None, "the sim to die")
    before = len(seen)
    deadline = time.monotonic() + 1.5
    while time.monotonic() < deadline:
        ros_executor.spin_once(timeout_sec=0.05)
    assert len(seen) == before, "a fleet state without a sim"
    planner.assert_running()
    last_logged = max(json.loads(line)["step"] for line in log.read_text().splitlines() if '"event":"step"' in line)

    resumed = start_sim(
        ros_processes, tmp_path, 3, "step_timeout_s:=5.0", "max_steps:=150", "step_period_s:=0.3", f"resume_from:={log}"
    )
    wait_until(lambda: resumed.returncode is not None, "the resumed sim to finish", executor=ros_executor, timeout=120)
    assert resumed.returncode == 0, resumed.describe()
    summary, events = read_run(tmp_path)
    assert summary["solved"] and summary["steps"] > last_logged, summary
    starts = [i for i, e in enumerate(events) if e["event"] == "start"]
    assert len(starts) == 2  # one log, both runs
    # Judged on the log: a resumed run that solves in a few steps can end before this test's node has
    # matched the new sim's (volatile) state publisher.
    dead_run = [e for e in events[: starts[1]] if e["event"] == "step"]
    resumed_run = [e for e in events[starts[1] :] if e["event"] == "step"]
    assert dead_run[-1]["step"] == last_logged
    assert [e["step"] for e in resumed_run] == list(range(last_logged + 1, last_logged + 1 + len(resumed_run)))
    first = resumed_run[0]
    assert all(r["from"] == r["to"] for r in first["robots"])  # one step in which nobody moved
    # ... from where the dead sim left them
    assert {r["robot_id"]: r["to"] for r in dead_run[-1]["robots"]} == {
        r["robot_id"]: r["from"] for r in first["robots"]
    }
    assert [m.step for m in seen[before:]] == sorted(m.step for m in seen[before:])
