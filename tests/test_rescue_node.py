"""rescue_planner as a real process, with the sim and the planners over DDS.

A scene whose policy always stays (a real PrimalNet, its policy head biased
towards STAY) must be finished by the rescue; a scene that progresses by
itself must see nothing from it.
"""

import json
import re

import numpy as np
import pytest

from fleet_helpers import DATA, executable, share
from primal.grid import EAST, STAY
from primal.movingai import write_map
from ros_helpers import require_ros_env, robot_states, wait_until

BRINGUP = executable("primal_bringup", "fleet_bringup")
SIM_NODE = executable("primal_sim", "sim_node")
RESCUE = executable("primal_planner", "rescue_planner")
MAP, SCEN = DATA / "sparse-20.map", DATA / "sparse-20.scen"


@pytest.fixture(autouse=True)
def _ros_env():
    require_ros_env()


def write_stay_model(path):
    """A real small PRIMAL net whose policy head always prefers STAY: a policy that stalls at once."""
    import torch

    from primal.policy.model_io import save_model
    from primal.policy.network import NetConfig, PrimalNet

    torch.manual_seed(0)
    net = PrimalNet(NetConfig(conv1=8, conv2=16, goal_features=4, hidden=32, lstm=32, distance_scale=20.0))
    with torch.no_grad():
        net.policy.weight.zero_()
        net.policy.bias.copy_(torch.tensor([10.0, 0.0, 0.0, 0.0, 0.0]))
    save_model(path, net, {"observation": {"distance_cap": 75.0, "fov": 10}, "decision_mode": "greedy"})
    return path


def test_a_stalled_policy_is_finished_by_the_rescue_planner(ros_processes, tmp_path):
    model = write_stay_model(tmp_path / "stay.safetensors")
    proc = ros_processes.start(
        [
            BRINGUP,
            "--map",
            MAP,
            "--scen",
            SCEN,
            "--agents",
            "6",
            "--max-steps",
            "100",
            "--fleet-planner",
            "--model",
            model,
            "--rescue",
            "--stall-steps",
            "3",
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
    assert "and the rescue planner" in proc.stdout()
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["solved"] and summary["on_goal"] == 6, summary
    assert summary["failed_moves"] == 0 and summary["rejected_moves"] == 0 and summary["missing_moves"] == 0
    rescue = summary["rescues"][0]
    assert rescue["reason"] == "stall" and rescue["step"] == 3 and rescue["planned_steps"] > 0
    assert sorted(rescue["robots"]) == sorted(r["robot_id"] for r in summary["robots"])
    assert 0 < summary["policy_step_share"] < 1

    events = [json.loads(line) for line in (tmp_path / "events.jsonl").read_text().splitlines()]
    steps = [e for e in events if e["event"] == "step"]
    sources = [{r["source"] for r in e["robots"]} for e in steps]
    # The policy (which stays) until the claim takes effect, then the rescue alone: one commander a step.
    first = next(i for i, s in enumerate(sources) if "rescue" in s)
    assert all(s == {"primal"} for s in sources[:first]) and all(s == {"rescue"} for s in sources[first:])
    assert any(r["executed"] != STAY for e in steps[first:] for r in e["robots"])
    assert not any(r["failed"] for e in steps for r in e["robots"])
    # One plan, never drifted from (the sim ends on the solved state, before any hand-back).
    assert [e["reason"] for e in events if e["event"] == "rescue"] == ["stall"]
    # Every step went through the sim's safety checks: no shared cell, no swap.
    for e in steps:
        cells = [(r["to"]["x"], r["to"]["y"]) for r in e["robots"]]
        assert len(set(cells)) == len(cells)


def test_a_fleet_that_progresses_gets_nothing_from_the_rescue_planner(ros_node, ros_executor, ros_processes, tmp_path):
    from primal_msgs.msg import FleetRescue, FleetState, GridMove
    from primal_ros.interface import MOVE_QOS, RESCUE_TOPIC, STATE_QOS

    grid = np.zeros((3, 5), dtype=bool)
    write_map(tmp_path / "m.map", grid)
    (tmp_path / "fleet.yaml").write_text(
        "robots:\n  - {robot_id: a, cell: [1, 0], goal: [4, 0]}\n  - {robot_id: b, cell: [0, 2], goal: [4, 2]}\n"
    )
    claims, states = [], {}
    ros_node.create_subscription(FleetRescue, RESCUE_TOPIC, claims.append, STATE_QOS)
    ros_node.create_subscription(FleetState, "fleet/state", lambda m: states.setdefault(m.step, m), STATE_QOS)
    rescue = ros_processes.start([RESCUE, "--ros-args", "-p", "stall_steps:=5"], name="rescue_planner")
    # The rescue planner is in the graph before the fleet starts, so it sees every state.
    wait_until(
        lambda: ros_node.count_publishers(RESCUE_TOPIC) > 0,
        "the rescue planner",
        executor=ros_executor,
        processes=[rescue],
        timeout=30,
    )
    sim = ros_processes.start(
        [
            SIM_NODE,
            "--ros-args",
            "--params-file",
            share("primal_sim", "config", "sim.yaml"),
            "-p",
            f"map_path:={tmp_path / 'm.map'}",
            "-p",
            f"fleet_path:={tmp_path / 'fleet.yaml'}",
            "-p",
            f"event_log_path:={tmp_path / 'events.jsonl'}",
            "-p",
            f"summary_path:={tmp_path / 'summary.json'}",
            "-p",
            "step_timeout_s:=10.0",
        ],
        name="sim_node",
    )
    pubs = {rid: ros_node.create_publisher(GridMove, f"{rid}/move", MOVE_QOS) for rid in "ab"}
    wait_until(
        lambda: ros_node.count_subscribers(RESCUE_TOPIC) > 0 and all(p.get_subscription_count() for p in pubs.values()),
        "the sim",
        executor=ros_executor,
        processes=[sim],
        timeout=30,
    )
    for step in range(4):  # a arrives at step 3, b at step 4: never 5 steps without progress
        wait_until(lambda step=step: step in states, f"fleet state {step}", executor=ros_executor, processes=[sim])
        for r in robot_states(states[step]):
            action = STAY if (r.cell.x, r.cell.y) == (r.goal.x, r.goal.y) else EAST
            pubs[r.robot_id].publish(GridMove(robot_id=r.robot_id, step=step + 1, action=action, source="primal"))
    wait_until(lambda: sim.returncode is not None, "sim_node to exit", timeout=30)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["solved"] and summary["steps"] == 4 and summary["rescues"] == []
    assert summary["rejected_moves"] == 0 and summary["policy_step_share"] == 1.0
    events = [json.loads(line) for line in (tmp_path / "events.jsonl").read_text().splitlines()]
    assert not [e for e in events if e["event"] == "rescue"]
    assert all(r["source"] == "primal" for e in events if e["event"] == "step" for r in e["robots"])
    rescue.assert_running()
    assert claims == [] and "rescue (" not in rescue.stderr()


def test_a_killed_rescue_planner_s_robots_go_back_to_their_planners(ros_node, ros_executor, ros_processes, tmp_path):
    """SIGKILL of the rescue planner while it commands the whole fleet: the sim hands the robots back after
    rescue_timeout_s, the planners move them again, the scene goes on, and a rescue planner started again
    finishes it; every step of the log passes the replay check."""
    import os
    import signal
    import subprocess
    import sys

    import psutil

    from primal_msgs.msg import FleetState
    from primal_ros.interface import RESCUE_TOPIC, STATE_QOS
    from ros_helpers import clean_fastdds_shm

    states = {}
    ros_node.create_subscription(FleetState, "fleet/state", lambda m: states.setdefault(m.step, m), STATE_QOS)
    model = write_stay_model(tmp_path / "stay.safetensors")
    summary_path, events_path = tmp_path / "summary.json", tmp_path / "events.jsonl"
    # A step at least every 0.4 s: the rescue's plan takes seconds, time to kill it halfway.
    proc = ros_processes.start(
        [
            BRINGUP,
            "--map",
            MAP,
            "--scen",
            SCEN,
            "--agents",
            "6",
            "--max-steps",
            "150",
            "--fleet-planner",
            "--model",
            model,
            "--rescue",
            "--stall-steps",
            "3",
            "--step-timeout",
            "2",
            "--step-period",
            "0.4",
            "--rescue-timeout",
            "1.5",
            "--summary",
            summary_path,
            "--event-log",
            events_path,
            "--rrd",
            tmp_path / "run.rrd",
            "--no-respawn",  # the test restarts the rescue planner itself
        ],
        name="fleet_bringup",
    )

    def commanding():  # a state in which rescue moves were executed (the policy only ever stays)
        return next(
            (
                k
                for k, m in states.items()
                if any(r.planner == "rescue" and r.last_action != STAY for r in robot_states(m))
            ),
            None,
        )

    try:
        wait_until(
            lambda: commanding() is not None, "rescue moves", executor=ros_executor, processes=[proc], timeout=120
        )
        # fleet_viz (with the sim, fleet/rescue's other subscriber) in the graph: it records the hand-back on.
        wait_until(
            lambda: ros_node.count_subscribers(RESCUE_TOPIC) >= 2,
            "fleet_viz",
            executor=ros_executor,
            processes=[proc],
            timeout=30,
        )
        rescue = next(c for c in psutil.Process(proc.pid).children() if str(RESCUE) in " ".join(c.cmdline()))
        os.kill(rescue.pid, signal.SIGKILL)
        killed_at = max(states)
        assert not robot_states(states[killed_at]) or not all(
            (r.cell.x, r.cell.y) == (r.goal.x, r.goal.y) for r in robot_states(states[killed_at])
        )
        wait_until(
            lambda: any(
                k > killed_at and all(r.planner != "rescue" for r in robot_states(m)) for k, m in states.items()
            ),
            "the robots handed back",
            executor=ros_executor,
            processes=[proc],
            timeout=30,
        )
        again = ros_processes.start([RESCUE, "--ros-args", "-p", "stall_steps:=3"], name="rescue_planner_again")
        wait_until(
            lambda: proc.returncode is not None,
            "fleet_bringup to finish",
            executor=ros_executor,
            processes=[again],
            timeout=120,
        )
    finally:
        clean_fastdds_shm()  # the killed planner's shared memory
    assert proc.returncode == 0, proc.describe()
    assert "warning: rescue_planner exited with status -9; the scene goes on without it" in proc.stdout()
    summary = json.loads(summary_path.read_text())
    assert summary["solved"] and summary["rescue_timeouts"] == 1, summary
    assert summary["failed_moves"] == 0

    events = [json.loads(line) for line in events_path.read_text().splitlines()]
    claims = [e for e in events if e["event"] == "rescue"]
    (timeout,) = [e for e in claims if e["reason"] == "timeout"]
    ids = sorted(r["robot_id"] for r in summary["robots"])
    # Silent past rescue_timeout_s; the log rounds to the millisecond, so 1.5004 s reads 1.5.
    assert claims[0]["reason"] == "stall" and sorted(timeout["handed_back"]) == ids and timeout["silent_s"] >= 1.5
    assert timeout["fleet_step"] >= killed_at
    # Step by step (which step ran whose moves around the hand-back) depends on process timing here; the
    # exact semantics are tested on FleetSim in test_fleet_rescue.py. What must hold: after the hand-back
    # the planners' moves came back, and the restarted rescue planner commanded again.
    steps = {e["step"]: e for e in events if e["event"] == "step"}
    after = [r for k, e in steps.items() if k > timeout["fleet_step"] + 1 for r in e["robots"]]
    assert any(r["source"] == "primal" for r in after) and any(r["source"] == "rescue" for r in after)
    # The Rerun view: a line per change of the robots under rescue between two states, as the sim's event log
    # has them: the last claim (or its own hand-back) the sim got at state k shows in the states from k + 1 on.
    # The viewer learns it from them, claim seen or not; the sim waited for it (bringup --rrd), so it has all.
    from test_fleet_viz import read

    applied = {e["fleet_step"] + 1: e for e in claims}
    recorded = read(tmp_path / "run.rrd", "/fleet/robots")["step"]
    assert recorded == list(range(max(steps) + 1))
    want, before, under, reason = [], set(), set(), None
    for k in range(max(steps) + 1):
        if k in applied:
            under, reason = set(applied[k]["robots"]), applied[k]["reason"]
        if k in recorded and under != before:
            want.append((k, sorted(under), reason))
            before = under
    reasons = [reason for *_, reason in want]
    assert "timeout" in reasons and "stall" in reasons[reasons.index("timeout") :], (recorded, want)
    # By log time: a row per line, in the order logged (by step, two lines of one step would be one row).
    rrd = read(tmp_path / "run.rrd", "/fleet/rescue", index="log_time")
    lines = [t[0] for t in rrd["TextLog:text"]]
    line_re = r"rescue (?:ended )?\((.+?)\) at step (\d+)(?:.* for \d+ robots?: (\w+(?:, \w+)*))?.*"
    parsed = [re.fullmatch(line_re, line) for line in lines]
    assert all(parsed), lines
    got = [(int(m[2]), m[3].split(", ") if m[3] else [], m[1]) for m in parsed]
    assert [(s, r) for s, r, _ in got] == [(s, r) for s, r, _ in want], lines
    assert rrd["step"] == [s for s, *_ in want], lines
    # A claim the viewer missed, or that came more than a state late (then at /fleet/rescue/detail), leaves
    # its line without a reason; the sim's own hand-back never has a claim.
    for (*_, reason), (*_, wanted) in zip(got, want):
        assert reason in ({"the sim took them back"} if wanted == "timeout" else {wanted, "claim not seen"}), lines
    under_rescue = read(tmp_path / "run.rrd", "/metrics/under_rescue", index="log_time")
    assert [v[0] for v in under_rescue["Scalars:scalars"]] == [len(r) for _, r, _ in want]
    check = subprocess.run(
        [
            sys.executable,
            str(DATA.parents[1] / "scripts" / "check_event_log.py"),
            str(events_path),
            "--summary",
            str(summary_path),
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert check.returncode == 0 and ", 0 violations" in check.stdout, check.stdout + check.stderr
