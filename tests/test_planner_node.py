"""planner_node and fleet_planner_node as real processes, against the core policy in the test process.

The test process plays the sim: it publishes ``map`` (transient local) before
the planner exists, so the planner gets it only as a late joiner, then fleet
states; each GridMove that comes back must equal PolicyRunner.decide on the
same observation, with the LSTM state carried step to step.
"""

import signal

import numpy as np
import pytest

from fleet_helpers import assert_each_fails_in_one_line, executable, share, write_tiny_model
from ros_helpers import require_ros_env, wait_for_publishers, wait_for_subscribers, wait_until

PLANNER_NODE = executable("primal_planner", "planner_node")
FLEET_PLANNER_NODE = executable("primal_planner", "fleet_planner_node")
PLANNER_CONTAINER = executable("primal_planner", "planner_container")
CONFIG = share("primal_planner", "config")  # the shipped parameter files

GRID = np.zeros((12, 12), dtype=bool)
GRID[5, 2:9] = True
GRID[0:3, 7] = True


@pytest.fixture(autouse=True)
def _ros_env():
    require_ros_env()


@pytest.fixture(scope="module")
def model(tmp_path_factory):
    return write_tiny_model(tmp_path_factory.mktemp("model") / "tiny.safetensors", decision_mode="sample")


class FakeSim:
    """The sim's side of the topics, in the test process."""

    def __init__(self, node, executor, proc):
        from nav_msgs.msg import OccupancyGrid

        from primal_msgs.msg import FleetState
        from primal_ros.interface import MAP_QOS, STATE_QOS, grid_to_map_msg

        self.node, self.executor, self.proc = node, executor, proc
        self.map_pub = node.create_publisher(OccupancyGrid, "map", MAP_QOS)
        self.map_pub.publish(grid_to_map_msg(GRID))
        self.state_pub = node.create_publisher(FleetState, "fleet/state", STATE_QOS)
        self.moves = []
        self.subs = {}

    def listen(self, robot_id):
        from primal_msgs.msg import GridMove
        from primal_ros.interface import MOVE_QOS

        self.subs[robot_id] = self.node.create_subscription(GridMove, f"{robot_id}/move", self.moves.append, MOVE_QOS)

    def listen_batched(self):
        """fleet/moves, each FleetMoves entry kept as a GridMove would be."""
        from types import SimpleNamespace

        from primal_msgs.msg import FleetMoves
        from primal_ros.interface import MOVE_QOS, fleet_moves

        def on_moves(msg):
            for rid, action, probs in fleet_moves(msg):
                self.moves.append(
                    SimpleNamespace(robot_id=rid, step=msg.step, action=action, probabilities=probs, source=msg.source)
                )

        self.subs["fleet/moves"] = self.node.create_subscription(FleetMoves, "fleet/moves", on_moves, MOVE_QOS)

    def wait_matched(self, robot_ids):
        wait_for_subscribers(self.state_pub, processes=[self.proc])
        for rid in robot_ids:
            wait_for_publishers(self.subs[rid], processes=[self.proc])

    def publish_bad_map(self):
        from primal_ros.interface import grid_to_map_msg

        msg = grid_to_map_msg(GRID)
        msg.info.width = 13  # data no longer width x height
        self.map_pub.publish(msg)

    def publish_state(self, step, robots):
        from primal.fleet import RobotView
        from primal_ros.interface import fleet_state_msg

        self.state_pub.publish(fleet_state_msg(step, [RobotView(rid, c, g) for rid, c, g in robots]))

    def wait_moves(self, count):
        wait_until(lambda: len(self.moves) >= count, f"{count} moves", executor=self.executor, processes=[self.proc])


def core_decisions(runner, robots, mine, step):
    """What the core policy decides for robots ``mine`` of the state ``robots`` at ``step``."""
    builder = runner.observation_builder(GRID)
    ids = [r[0] for r in robots]
    maps, vectors = builder.build([r[1] for r in robots], [r[2] for r in robots], agents=[ids.index(m) for m in mine])
    actions, probs = runner.decide(mine, maps, vectors, step=step)
    return dict(zip(mine, zip(actions.tolist(), probs)))


def assert_move(msg, step, expected):
    action, probs = expected
    assert msg.step == step and msg.action == action and msg.source == "primal", (msg, expected)
    np.testing.assert_allclose(np.array(msg.probabilities), probs, atol=1e-5)


def test_planner_move_equals_the_core_policy_and_a_late_planner_gets_the_map(
    ros_node, ros_executor, ros_processes, model
):
    from primal.policy.rollout import PolicyRunner

    sim = FakeSim(ros_node, ros_executor, None)  # the map is out before the planner starts
    proc = ros_processes.start(
        [
            PLANNER_NODE,
            "--ros-args",
            "--params-file",
            CONFIG / "planner.yaml",
            "-p",
            "robot_id:=r0",
            "-p",
            f"model_path:={model}",
            "-p",
            "seed:=7",
        ],
        name="planner_node",
    )
    sim.proc = proc
    sim.listen("r0")
    sim.wait_matched(["r0"])
    runner = PolicyRunner.from_file(model, "sample", 7)  # the model's own decision mode

    scene = [
        [("r1", (3, 3), (9, 9)), ("r0", (4, 3), (1, 10)), ("r2", (5, 4), (6, 0))],
        [("r1", (3, 2), (9, 9)), ("r0", (4, 4), (1, 10)), ("r2", (5, 3), (6, 0))],
        # A malformed entry is left out (and logged); the planner keeps deciding.
        [("r1", (3, 2), (9, 9)), ("r0", (4, 4), (1, 10)), ("bad", (40, 4), (1, 1))],
    ]
    for step, robots in enumerate(scene):
        if step == 2:
            sim.publish_bad_map()  # logged and ignored: the planner keeps the map it has
        sim.publish_state(step, robots)
        if step == 1:
            sim.publish_state(step, robots)  # the same step again: not decided twice
        sim.wait_moves(step + 1)
        valid = [r for r in robots if r[1][0] < 12]
        assert_move(sim.moves[step], step + 1, core_decisions(runner, valid, ["r0"], step)["r0"])
    # A state without its robot: no move; its memory is dropped, so it starts afresh when back.
    sim.publish_state(3, [("r1", (3, 2), (9, 9))])
    sim.publish_state(4, scene[0])
    sim.wait_moves(4)
    runner.reset()
    assert_move(sim.moves[3], 5, core_decisions(runner, scene[0], ["r0"], 4)["r0"])
    assert [m.step for m in sim.moves] == [1, 2, 3, 5] and {m.robot_id for m in sim.moves} == {"r0"}
    assert "robot 'bad': cell (40, 4) is outside the 12x12 map; left out" in proc.stderr()
    wait_until(
        lambda: "ignored a map: map: data holds 144 cells, width x height is 156" in proc.stderr(),
        "the bad map to be logged",
        processes=[proc],
    )
    proc.assert_running()


@pytest.mark.parametrize("batched", [True, False], ids=["fleet-moves", "per-robot-moves"])
def test_fleet_planner_follows_robots_that_join_and_leave(ros_node, ros_executor, ros_processes, model, batched):
    from primal.policy.rollout import PolicyRunner

    sim = FakeSim(ros_node, ros_executor, None)
    proc = ros_processes.start(
        [
            FLEET_PLANNER_NODE,
            "--ros-args",
            "--params-file",
            CONFIG / "fleet_planner.yaml",
            "-p",
            f"model_path:={model}",
            "-p",
            "decision_mode:=greedy",
            "-p",
            f"batched_moves:={str(batched).lower()}",
        ],
        name="fleet_planner_node",
    )
    sim.proc = proc
    if batched:
        sim.listen_batched()
    else:
        for rid in ("r0", "r1", "r2"):
            sim.listen(rid)
    wait_for_subscribers(sim.state_pub, processes=[proc])
    runner = PolicyRunner.from_file(model, "greedy", 0)

    scene = [
        [("r0", (4, 3), (1, 10)), ("r1", (3, 3), (9, 9))],
        [("r0", (4, 4), (1, 10)), ("r1", (3, 2), (9, 9)), ("r2", (10, 10), (0, 0))],  # r2 joins
        [("r0", (4, 4), (1, 10)), ("r2", (10, 9), (0, 0))],
    ]  # r1 leaves
    count = 0
    for step, robots in enumerate(scene):
        sim.publish_state(step, robots)
        count += len(robots)
        sim.wait_moves(count)  # a joining robot's move waits until its topic is matched, so none is lost
        got = {m.robot_id: m for m in sim.moves[count - len(robots) :]}
        expected = core_decisions(runner, robots, [r[0] for r in robots], step)
        runner.reset([rid for rid in ("r0", "r1", "r2") if rid not in got])
        assert set(got) == set(expected)
        for rid, msg in got.items():
            assert msg.robot_id == rid
            assert_move(msg, step + 1, expected[rid])
    proc.assert_running()


def test_planner_without_a_robot_id_or_model_exits_with_one_line(ros_processes, tmp_path):
    runs = [
        ([], "robot_id: parameter is required"),
        (["-p", "robot_id:=r0", "-p", f"model_path:={tmp_path / 'none.safetensors'}"], "model file not found"),
    ]
    assert_each_fails_in_one_line(ros_processes, [PLANNER_NODE, "--ros-args"], runs, "planner_node")


def test_a_container_with_a_bad_parameter_exits_with_one_line(ros_processes, tmp_path):
    runs = [
        ([], "robot_ids: parameter is required"),
        (["-p", "robot_ids:=[r0, r1, r0]"], "robot_ids: lists a robot twice"),
        (["-p", "robot_ids:=[r0, r1]", "-p", f"model_path:={tmp_path / 'none.safetensors'}"], "model file not found"),
        (["-p", "robot_ids:=[r0, r1]", "-p", "torch_threads:=-1"], "torch_threads: must be an integer >= 0"),
    ]
    assert_each_fails_in_one_line(ros_processes, [PLANNER_CONTAINER, "--ros-args"], runs, "planner_container")


def test_a_container_runs_a_node_per_robot_and_stops_cleanly_on_sigint(ros_node, ros_executor, ros_processes, model):
    """Each robot's planner is a node of its own, named as fleet_bringup names a planner_node process;
    the remap renames the container's own node alone."""
    proc = ros_processes.start(
        [
            PLANNER_CONTAINER,
            "--ros-args",
            "-r",
            "planner_container:__node:=planners_a",
            "-p",
            "robot_ids:=[r0, r1, r2]",
            "-p",
            f"model_path:={model}",
        ],
        name="planner_container",
    )
    names = {"planners_a", "planner_r0", "planner_r1", "planner_r2"}
    wait_until(lambda: names <= set(ros_node.get_node_names()), f"nodes {sorted(names)}", processes=[proc], timeout=60)
    for rid in ("r0", "r1", "r2"):
        wait_until(
            lambda rid=rid: ros_node.count_publishers(f"/{rid}/move") == 1, f"a publisher on /{rid}/move", timeout=30
        )
    proc.popen.send_signal(signal.SIGINT)
    wait_until(lambda: proc.returncode is not None, "planner_container to exit", timeout=30)
    assert proc.returncode == 0, proc.describe()


def test_a_planner_with_no_map_and_no_sim_to_ask_says_so(ros_processes, model):
    proc = ros_processes.start(
        [PLANNER_NODE, "--ros-args", "-p", "robot_id:=r0", "-p", f"model_path:={model}", "-p", "map_request_s:=0.5"],
        name="planner_node",
    )
    wait_until(
        lambda: "no map on /map after 1 s, and no fleet/get_map to ask: no moves until a map comes" in proc.stderr(),
        "the planner to say it has no map",
        processes=[proc],
        timeout=60,
    )
