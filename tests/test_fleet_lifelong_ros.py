"""A lifelong scene through real nodes: fleet_bringup with a task file, sim_node and the fleet planner (the
stand-in planner, so that the counts do not hang on a model) over DDS; goals appended through
``fleet/append_goals`` while it runs."""

import json

import numpy as np
import pytest

from fleet_helpers import STAND_IN_BRINGUP, run_bringup
from primal.movingai import write_map
from ros_helpers import call_service, require_ros_env, wait_until

STEPS = 30
# MovingAI cells (y from the top line) of an open 8x8 map: three robots, each with errands a few cells apart.
TASKS = {
    "map": "open-8.map",
    "max_steps": 100,
    "agents": [
        {"start": [0, 0], "goals": [[2, 0], [2, 2], [0, 2]]},
        {"start": [7, 7], "goals": [[5, 7], [5, 5]]},
        {"start": [7, 0], "goals": [[7, 2], [5, 2], [7, 2], [7, 0]]},
    ],
}


@pytest.fixture(autouse=True)
def _ros_env():
    require_ros_env()


def test_a_lifelong_scene_counts_every_arrival_the_log_records(ros_node, ros_executor, ros_processes, tmp_path):
    from primal_msgs.msg import GoalQueues, GridCell
    from primal_msgs.srv import AppendGoals
    from primal_ros.interface import GOAL_QUEUES_QOS, GOAL_QUEUES_TOPIC, goal_queues

    write_map(tmp_path / "open-8.map", np.zeros((8, 8), dtype=bool))
    (tmp_path / "tasks.json").write_text(json.dumps(TASKS))
    answers, queues = [], []
    ros_node.create_subscription(
        GoalQueues, GOAL_QUEUES_TOPIC, lambda m: queues.append(goal_queues(m)), GOAL_QUEUES_QOS
    )

    def append(proc):
        for goals in ([GridCell(x=3, y=3), GridCell(x=9, y=0)], [GridCell(x=3, y=3)]):
            answers.append(
                call_service(
                    ros_node, ros_executor, AppendGoals, "fleet/append_goals", [proc], robot_id="robot_0", goals=goals
                )
            )
        # The queues go out when they change: the appended errand shows at the end of robot_0's queue.
        wait_until(
            lambda: queues and queues[-1]["robot_0"][-1:] == [(3, 3)], "robot_0's queue with (3, 3)", 30.0, ros_executor
        )

    args = ["--map", tmp_path / "open-8.map", "--tasks", tmp_path / "tasks.json", "--steps", str(STEPS)]
    # Steps of 0.3 s: the stand-in decides in a millisecond, and the scene must outlast the service calls.
    args += [*STAND_IN_BRINGUP, "--fleet-planner", "--step-timeout", "10", "--step-period", "0.3"]
    proc, summary, steps = run_bringup(ros_processes, tmp_path / "out", args, 240.0, while_running=append)

    bad, good = answers
    assert not bad.success and bad.message == "robot_0: goal (9, 0) is outside the 8x8 map", bad.message
    assert good.success, good.message
    assert summary["steps"] == summary["lifelong_steps"] == STEPS and len(steps) == STEPS
    arrivals = [a for e in steps for a in e["arrivals"]]
    per_robot = {r["robot_id"]: r["goals_reached"] for r in summary["robots"]}
    assert per_robot == {rid: sum(a["robot_id"] == rid for a in arrivals) for rid in per_robot}
    assert summary["goals_reached"] == len(arrivals) > 0 and summary["throughput"] == len(arrivals) / STEPS
    assert summary["missing_moves"] == 0 and summary["rejected_moves"] == 0
    # The stand-in's scene steps through the shield, which ranks by congestion guidance in a lifelong run.
    assert (summary["step_resolution"], summary["guidance"]) == ("shield", "congestion")
    assert f"{len(arrivals)} goals reached" in proc.stdout()
    events = [json.loads(line) for line in (tmp_path / "out" / "events.jsonl").read_text().splitlines()]
    assert [e["goals"] for e in events if e["event"] == "append_goals"] == [[{"x": 3, "y": 3}]]
    # robot_2's errands after its first, in the world frame (y from the bottom): whenever a queue was sent,
    # what was left of them, in order.
    rest = [(5, 5), (7, 5), (7, 7)]
    assert queues and all(q["robot_2"] == rest[len(rest) - len(q["robot_2"]) :] for q in queues), queues
    assert all(a != b for a, b in zip(queues, queues[1:]))  # sent when they change, not every step


def test_a_physical_robot_and_the_rescue_in_a_lifelong_scene(ros_processes, tmp_path):
    # robot_0 is an emulated physical robot behind its bridge; a joining robot brings its own errands.
    write_map(tmp_path / "open-8.map", np.zeros((8, 8), dtype=bool))
    (tmp_path / "tasks.json").write_text(json.dumps(TASKS))
    args = ["--map", tmp_path / "open-8.map", "--tasks", tmp_path / "tasks.json", "--steps", str(STEPS)]
    args += ["--physical", "1", "--rescue", "--stall-steps", "4", "--join", "robot_3:3,7:4,7:4,4@5"]
    args += [*STAND_IN_BRINGUP, "--fleet-planner", "--step-timeout", "10"]
    proc, summary, steps = run_bringup(ros_processes, tmp_path / "out", args, 240.0)
    robots = {r["robot_id"]: r for r in summary["robots"]}
    assert robots["robot_0"]["kind"] == "physical" and robots["robot_0"]["goals_reached"] > 0
    arrivals = [a["robot_id"] for e in steps for a in e["arrivals"]]
    assert arrivals.count("robot_0") == robots["robot_0"]["goals_reached"]
    assert summary["steps"] == STEPS and summary["rejected_moves"] == 0
    events = [json.loads(line) for line in (tmp_path / "out" / "events.jsonl").read_text().splitlines()]
    assert [e["goals"] for e in events if e["event"] == "append_goals"] == [[{"x": 4, "y": 4}]]
