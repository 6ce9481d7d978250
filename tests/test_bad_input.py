"""Bad input to real nodes over real DDS, and malformed YAML files: a clear line, and the node keeps going.

- sim_node under a flood of hostile moves (wrong topic, unknown id, past and
  future steps, actions out of range, duplicates): it keeps stepping, executes
  at most one move per robot per step, logs the refusals in a few lines, and
  its event log replays clean against its summary (scripts/check_event_log.py).
- planner_node fed bad maps (data length, zero or huge sizes, resolution 0
  or NaN, values outside -1..100) and a map that changes size: each ignored
  map is one warning, robots outside the new map get no move, and it still
  plans; bad model files stop it at start-up with one error line, exit 2.

The sim does not consume ``map``: it is the map's publisher, from its
``map_path`` parameter; a new map mid-run goes through its ``fleet/load_map``
service (tests/test_faults.py; README, Reliability).
"""

import json
import math
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from fleet_helpers import assert_each_fails_in_one_line, executable, share, write_tiny_model
from primal.errors import InputError
from primal.eventlog import replay
from primal.movingai import write_map
from ros_helpers import call_service, require_ros_env, wait_for_subscribers, wait_until

SIM_NODE = executable("primal_sim", "sim_node")
SIM_CONFIG = share("primal_sim", "config", "sim.yaml")
PLANNER_NODE = executable("primal_planner", "planner_node")
CHECK_EVENT_LOG = Path(__file__).resolve().parents[1] / "scripts" / "check_event_log.py"

# 6 wide, 3 high; column x = 3 is a wall, so the map has two regions.
WALLED = np.zeros((3, 6), dtype=bool)
WALLED[:, 3] = True
FLEET = """robots:
  - {robot_id: a, cell: [0, 0], goal: [2, 2]}
  - {robot_id: b, cell: [4, 0], goal: [5, 2]}
"""
FLOOD_STEPS = 40


def test_sim_node_survives_a_flood_of_hostile_moves_and_its_log_replays(
    ros_node, ros_executor, ros_processes, tmp_path
):
    require_ros_env()
    from primal_msgs.msg import FleetMoves, FleetState, GridCell, GridMove
    from primal_msgs.srv import AddRobot, SetGoal
    from primal_ros.interface import MOVE_QOS, STATE_QOS

    write_map(tmp_path / "w.map", WALLED)
    (tmp_path / "fleet.yaml").write_text(FLEET)
    events, summary = tmp_path / "events.jsonl", tmp_path / "summary.json"
    sim = ros_processes.start(
        [
            SIM_NODE,
            "--ros-args",
            "--params-file",
            SIM_CONFIG,
            "-p",
            f"map_path:={tmp_path / 'w.map'}",
            "-p",
            f"fleet_path:={tmp_path / 'fleet.yaml'}",
            "-p",
            f"summary_path:={summary}",
            "-p",
            f"event_log_path:={events}",
            "-p",
            "step_timeout_s:=0.2",
            "-p",
            "wait_for_planners_s:=60.0",
            "-p",
            "step_period_s:=0.05",
            "-p",
            f"max_steps:={FLOOD_STEPS}",
            "-p",
            "stop_when_solved:=false",
        ],
        name="sim_node",
    )
    latest = [-1]
    ros_node.create_subscription(
        FleetState, "fleet/state", lambda m: latest.__setitem__(0, max(latest[0], m.step)), STATE_QOS
    )
    pubs = {rid: ros_node.create_publisher(GridMove, f"{rid}/move", MOVE_QOS) for rid in "ab"}
    batch_pub = ros_node.create_publisher(FleetMoves, "fleet/moves", MOVE_QOS)
    for pub in [*pubs.values(), batch_pub]:
        wait_for_subscribers(pub, processes=[sim])

    def call(srv_type, name, **fields):
        return call_service(ros_node, ros_executor, srv_type, name, [sim], **fields)

    # Goals in the other region of the map are refused, with the reason.
    answer = call(AddRobot, "fleet/add_robot", robot_id="c", cell=GridCell(x=1, y=1), goal=GridCell(x=5, y=0))
    assert not answer.success and "goal (5, 0) is unreachable from cell (1, 1)" in answer.message, answer
    answer = call(SetGoal, "fleet/set_goal", robot_id="a", goal=GridCell(x=4, y=2))
    assert not answer.success and "unreachable" in answer.message, answer
    wait_until(lambda: latest[0] >= 0, "fleet state 0", executor=ros_executor, processes=[sim])

    # The flood: bounded in count and time, mostly hostile, a valid move now and then so the fleet steps.
    rng = np.random.default_rng(3)
    sent, t0 = 0, time.monotonic()
    # About 1500 a second (what DDS queues beyond depth 10 it drops: the sim's work per tick stays bounded).
    while sim.returncode is None and sent < 6000 and time.monotonic() - t0 < 5.0:
        topic = "ab"[sent % 2]
        step = latest[0] + 1
        kind = rng.integers(8)
        if kind >= 6:  # batched: arrays that disagree in length, or a ghost beside the topic's robot
            ids, actions = ([topic, "ghost"], [int(rng.integers(5))] * (2 if kind == 7 else 3))
            batch_pub.publish(FleetMoves(robot_ids=ids, step=step, actions=actions, source="flood"))
            sent += 1
            continue
        rid, action = topic, int(rng.integers(5))
        if kind == 0:
            rid = "b" if topic == "a" else "a"  # names another robot than its topic's
        elif kind == 1:
            rid = "ghost"
        elif kind == 2:
            step = int(rng.choice([0, max(0, step - 2), step + 3, 2**63]))
        elif kind == 3:
            action = int(rng.choice([5, 9, 255]))
        # kind 4, 5: valid for the next step; after the first, duplicates
        pubs[topic].publish(GridMove(robot_id=rid, step=step, action=action, source="flood"))
        sent += 1
        if sent % 10 == 0:
            ros_executor.spin_once(timeout_sec=0.005)
    flood_s = time.monotonic() - t0
    wait_until(lambda: sim.returncode is not None, "sim_node to end its episode", timeout=30, executor=ros_executor)
    assert sim.returncode == 0, sim.describe()

    report = replay(events, summary)
    assert report.violations == [] and report.steps == FLOOD_STEPS, report
    doc = json.loads(summary.read_text())
    assert doc["steps"] == FLOOD_STEPS and doc["rejected_moves"] == report.rejected_moves > 100, doc
    log = sim.stderr()
    # Each refusal is in the event log; the node's log prints the first few of a tick in one line each (which
    # ones depends on what arrives first) and counts the rest.
    rejected = [json.loads(line) for line in events.read_text().splitlines() if '"rejected_move"' in line]
    assert any(
        e["robot_id"] == "b" and e["reason"] == "message names robot 'b', not the topic's robot" for e in rejected
    ), rejected[:20]
    assert re.search(r"ignored move from '(a|b|ghost)': ", log), log[-2000:]
    assert "more moves (see the event log)" in log
    ignored_lines = sum("ignored" in line for line in log.splitlines())
    assert ignored_lines < report.rejected_moves / 2, (ignored_lines, report.rejected_moves)
    out = subprocess.run(
        [sys.executable, str(CHECK_EVENT_LOG), str(events), "--summary", str(summary)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 0 and f"{FLOOD_STEPS} steps" in out.stdout and "0 violations" in out.stdout, out
    print(f"\nflood: {sent} moves in {flood_s:.1f} s, {report.rejected_moves} rejected, {report.line()}")


def _map(width=12, height=12, resolution=1.0, cells=(12, 12)):
    """A free map of ``cells`` (width, height) whose header then claims ``width`` x ``height``."""
    from primal_ros.interface import grid_to_map_msg

    msg = grid_to_map_msg(np.zeros(cells[::-1], dtype=bool))
    msg.info.width, msg.info.height, msg.info.resolution = width, height, resolution
    return msg


def test_planner_node_ignores_bad_maps_in_one_line_and_keeps_planning(ros_node, ros_executor, ros_processes, tmp_path):
    require_ros_env()
    from nav_msgs.msg import OccupancyGrid

    from primal.fleet import RobotView
    from primal_msgs.msg import FleetState, GridMove
    from primal_ros.interface import MAP_QOS, MOVE_QOS, STATE_QOS, fleet_state_msg

    model = write_tiny_model(tmp_path / "tiny.safetensors")
    proc = ros_processes.start(
        [PLANNER_NODE, "--ros-args", "-p", "robot_id:=r0", "-p", f"model_path:={model}"], name="planner_node"
    )
    map_pub = ros_node.create_publisher(OccupancyGrid, "map", MAP_QOS)
    state_pub = ros_node.create_publisher(FleetState, "fleet/state", STATE_QOS)
    moves = []
    ros_node.create_subscription(GridMove, "r0/move", moves.append, MOVE_QOS)
    wait_for_subscribers(map_pub, processes=[proc])
    wait_for_subscribers(state_pub, processes=[proc])

    out_of_range = _map()
    out_of_range.data[13] = 101
    bad_maps = [
        (_map(width=13), "data holds 144 cells, width x height is 156"),
        (_map(width=0), "width 0 and height 12 must be positive"),
        (_map(width=2**32 - 1, height=2**32 - 1), "width x height is"),
        (_map(resolution=0.0), "resolution 0.0 must be a positive number"),
        (_map(resolution=math.nan), "resolution nan must be a positive number"),
        (out_of_range, "1 values outside -1..100, the first 101 at cell (1, 1)"),
    ]
    for i, (msg, reason) in enumerate(bad_maps, 1):
        # One at a time: the map topic keeps only the last message.
        map_pub.publish(msg)
        wait_until(lambda i=i: proc.stderr().count("ignored a map") == i, f"bad map {i} to be logged", processes=[proc])
        line = [x for x in proc.stderr().splitlines() if "ignored a map" in x][-1]
        assert reason in line, (reason, line)

    def state(step, cell):
        state_pub.publish(fleet_state_msg(step, [RobotView("r0", cell, (0, 0))]))

    state(0, (8, 8))  # no map yet: held until one comes
    map_pub.publish(_map())
    wait_until(lambda: len(moves) == 1, "a move on the good map", executor=ros_executor, processes=[proc])
    # The map shrinks: r0 is now outside it, so it gets no move (the sim keeps it where it is) until back inside.
    map_pub.publish(_map(6, 6, cells=(6, 6)))
    wait_until(lambda: "map 6x6" in proc.stderr(), "the new map", processes=[proc])
    state(1, (8, 8))
    wait_until(lambda: "cell (8, 8) is outside the 6x6 map; left out" in proc.stderr(), "r0 left out", processes=[proc])
    state(2, (2, 2))
    wait_until(lambda: len(moves) == 2, "a move on the new map", executor=ros_executor, processes=[proc])
    assert [m.step for m in moves] == [1, 3]
    assert "Traceback" not in proc.stderr()
    proc.assert_running()


def test_planner_node_refuses_bad_model_files_at_start_up(ros_processes, tmp_path):
    require_ros_env()
    import pickle

    good = write_tiny_model(tmp_path / "good.safetensors")
    data = good.read_bytes()
    (tmp_path / "cut.safetensors").write_bytes(data[: len(data) // 3])
    (tmp_path / "wrong.safetensors").write_bytes(data.replace(b'\\"hidden\\": 32', b'\\"hidden\\": 48'))
    assert (tmp_path / "wrong.safetensors").read_bytes() != data
    marker = tmp_path / "pwned"
    (tmp_path / "evil.safetensors").write_bytes(pickle.dumps(_Evil(str(marker))))
    runs = [
        (["-p", "robot_id:=r0", "-p", f"model_path:={tmp_path / name}"], reason)
        for name, reason in (
            ("cut.safetensors", "cut.safetensors"),
            ("wrong.safetensors", "config needs"),
            ("evil.safetensors", "not a readable safetensors model"),
        )
    ]
    assert_each_fails_in_one_line(ros_processes, [PLANNER_NODE, "--ros-args"], runs, "planner_node")
    for proc in ros_processes.processes:
        assert "Traceback" not in proc.stderr(), proc.describe()
    assert not marker.exists()


class _Evil:
    def __init__(self, path):
        self.path = path

    def __reduce__(self):
        return (Path.touch, (Path(self.path),))


# --- files ------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "text, reason",
    [
        ("", "a mapping with a 'robots' list"),
        ("- 1\n- 2\n", "a mapping with a 'robots' list"),
        ("robots:\n  - {robot_id: a, cell: [0, 0], goal: [1, 1]\n", r"fleet.yaml:\d+: not valid YAML"),
        ("robots: [{robot_id: a, cell: [0, 0, 0], goal: [1, 1]}]", r"robots\[0\].cell: a cell is"),
        (
            "robots: [{robot_id: a, cell: {x: 0}, goal: [1, 1]}]",
            r"robots\[0\].cell: a cell needs exactly the keys x and y",
        ),
        ("robots: [{robot_id: a, cell: [true, 0], goal: [1, 1]}]", "cell coordinates must be integers"),
        ("robots: [{robot_id: a__b, cell: [0, 0], goal: [1, 1]}]", "robot id 'a__b'"),
        ("robots: [7]", r"robots\[0\]: expected a mapping"),
        (b"\xff\xfe\x00robots", "not a text file"),
    ],
)
def test_malformed_fleet_yaml(tmp_path, text, reason):
    from primal.fleet import read_fleet_yaml

    path = tmp_path / "fleet.yaml"
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    with pytest.raises(InputError, match=reason) as err:
        read_fleet_yaml(path)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize(
    "text, reason",
    [
        ("", "a Nav2 map file is a YAML mapping"),
        ("image: m.pgm\nresolution: 0.05\n", "missing 'origin'"),
        ("image: m.pgm\nresolution: .nan\norigin: [0, 0, 0]\n", "resolution: must be a number"),
        ("image: m.pgm\nresolution: 0\norigin: [0, 0, 0]\n", "resolution: must be positive"),
        ("image: m.pgm\nresolution: 0.05\norigin: [0, 0, 0]\nnegate: 2\n", "negate: must be 0 or 1"),
        ("image: [m.pgm]\nresolution: 0.05\norigin: [0, 0, 0]\n", "image: must be a file name"),
        ("image: junk.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n", "junk.pgm: not a readable image"),
        ("image: m.pgm\nresolution: 0.05\norigin: [0, 0, 0\n", r"map.yaml:\d+: not valid YAML"),
    ],
)
def test_malformed_nav2_map_yaml(tmp_path, text, reason):
    from primal.occupancy import load_map

    (tmp_path / "junk.pgm").write_bytes(b"P5\n4 4\n255\n\x00")  # truncated pixel data
    (tmp_path / "map.yaml").write_text(text)
    with pytest.raises(InputError, match=reason) as err:
        load_map(tmp_path / "map.yaml")
    assert "\n" not in str(err.value)


@pytest.mark.parametrize(
    "text, reason",
    [
        ("rounds: [\n", r"c.yaml:\d+: not valid YAML"),
        ("- 1\n", "a training config must be a mapping"),
        ("learning_rat: 0.1\n", "unknown fields"),
        ("num_envs: many\n", "num_envs"),
        ("gamma: 2.0\n", r"gamma must be in \(0, 1\]"),
        ("sizes: [10, 20]\n", "sizes and size_weights must have the same length"),
        ("net: 3\n", "net"),
    ],
)
def test_malformed_training_config_yaml(tmp_path, text, reason):
    from primal.training.config import TrainConfig

    (tmp_path / "c.yaml").write_text(text)
    with pytest.raises(InputError, match=reason) as err:
        TrainConfig.load(tmp_path / "c.yaml")
    assert "\n" not in str(err.value)
