"""Faults over real DDS, with nothing lost: a map replaced mid-run, a lossy link on the move topics, kill -9.

- A smaller map loaded mid-run (``fleet/load_map``): the robots it strands
  (cell or goal off the new map) are held LOST where they are, the others
  finish; a bad map file is a one-line refusal and the sim goes on.
- ``ros_helpers/move_relay.py`` between the planners and the sim drops,
  delays and doubles a seeded share of moves: a robot whose move was dropped
  or came late stays that step, a late or second copy is refused, and every
  executed move is the one move of its robot and step.
- A loop of runs (``PRIMAL_KILL_RUNS``, 3 by default; seed ``PRIMAL_KILL_SEED``)
  each SIGKILLs one of the sim, the fleet planner or a robot's planner at a
  random step and restarts it (the sim with ``resume_from`` its own log):
  the run completes, its log replays clean, no state puts two robots on one
  cell, and after ``fastdds shm clean`` the next run starts as well.

Every event log is checked with scripts/check_event_log.py against its summary.
"""

import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from fleet_helpers import DATA, STAND_IN_PLANNER, executable
from primal.fleet import RobotStatus
from primal.movingai import write_map
from primal.occupancy import load_map
from ros_helpers import call_service, clean_fastdds_shm, require_ros_env, robot_states, wait_for_publishers, wait_until
from test_fleet_robustness import cells, start_sim, watch_states

PLANNER = executable("primal_planner", "planner_node")
FLEET_PLANNER = executable("primal_planner", "fleet_planner_node")
RELAY = Path(__file__).parent / "ros_helpers" / "move_relay.py"
CHECK_EVENT_LOG = Path(__file__).resolve().parents[1] / "scripts" / "check_event_log.py"
MAP = DATA / "sparse-20.map"
KILL_RUNS = int(os.environ.get("PRIMAL_KILL_RUNS", "3"))
KILL_SEED = int(os.environ.get("PRIMAL_KILL_SEED", "8"))


@pytest.fixture(autouse=True)
def _ros_env():
    require_ros_env()


def checked_log(run_dir):
    """The run's summary and events, once scripts/check_event_log.py passed them (0 violations)."""
    out = subprocess.run(
        [
            sys.executable,
            str(CHECK_EVENT_LOG),
            str(run_dir / "events.jsonl"),
            "--summary",
            str(run_dir / "summary.json"),
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 0 and "0 violations" in out.stdout, out
    summary = json.loads((run_dir / "summary.json").read_text())
    events = [json.loads(line) for line in (run_dir / "events.jsonl").read_text().splitlines()]
    return summary, events, out.stdout.strip()


def step_records(events):
    """(step, robot id) -> that robot's record of the step."""
    return {(e["step"], r["robot_id"]): r for e in events if e["event"] == "step" for r in e["robots"]}


def test_a_map_that_shrinks_mid_run_holds_the_robots_it_strands_lost_and_the_others_finish(
    ros_node, ros_executor, ros_processes, tmp_path
):
    """The sim is then killed with kill -9 and resumed from its log: on the new map, the same robots lost."""
    from nav_msgs.msg import OccupancyGrid

    from primal_msgs.srv import LoadMap
    from primal_ros.interface import MAP_QOS

    # Columns x >= 16 cut off: robots 0, 1 and 2 have their goal there (0 and 2 their cell too), 3 and 4 not.
    write_map(tmp_path / "cropped.map", load_map(MAP).grid[:, :16])
    (tmp_path / "short.map").write_text("type octile\nheight 3\nwidth 4\nmap\n....\n....\n")
    # robot_4 gets its planner only once the map has changed, so the scene cannot be solved before that (the
    # stand-in planner is fast); meanwhile each step waits step_timeout_s for it.
    params = ("step_timeout_s:=1.0", "wait_for_planners_s:=5.0", "step_period_s:=0.2", "max_steps:=40")
    sim = start_sim(ros_processes, tmp_path, 5, *params)
    ros_processes.start(
        [FLEET_PLANNER, "--ros-args", "-p", "robot_ids:=[robot_0, robot_1, robot_2, robot_3]", "-p", STAND_IN_PLANNER],
        name="fleet_planner",
    )
    states, sub = watch_states(ros_node)
    wait_for_publishers(sub, executor=ros_executor, processes=[sim])
    wait_until(lambda: states and max(states) >= 2, "state 2", executor=ros_executor, processes=[sim], timeout=60)

    for url, reason in (
        (tmp_path / "none.map", "no such file"),
        (tmp_path / "short.map", "short.map"),
        (tmp_path / "m.png", "unknown map format"),
    ):
        answer = call_service(ros_node, ros_executor, LoadMap, "fleet/load_map", [sim], map_url=str(url))
        assert not answer.success and reason in answer.message and "\n" not in answer.message, answer
    answer = call_service(
        ros_node, ros_executor, LoadMap, "fleet/load_map", [sim], map_url=str(tmp_path / "cropped.map")
    )
    assert answer.success and "(16x20, was 20x20)" in answer.message, answer
    assert all(f"robot_{i}" in answer.message for i in (0, 1, 2)), answer
    ros_processes.start(
        [PLANNER, "--ros-args", "-r", "__node:=planner_robot_4", "-p", "robot_id:=robot_4", "-p", STAND_IN_PLANNER],
        name="planner_robot_4",
    )
    maps = []  # subscribed after the load: the one latched map is the new one
    map_sub = ros_node.create_subscription(OccupancyGrid, "map", maps.append, MAP_QOS)
    wait_for_publishers(map_sub, executor=ros_executor, processes=[sim])
    wait_until(lambda: maps, "the republished map", executor=ros_executor, processes=[sim])
    assert [(m.info.width, m.info.height) for m in maps] == [(16, 20)]
    changed_at = max(states)
    wait_until(lambda: max(states) >= changed_at + 2, "2 steps on the new map", executor=ros_executor, processes=[sim])
    os.killpg(sim.pid, signal.SIGKILL)
    wait_until(lambda: sim.returncode is not None, "the sim to die")
    sim = start_sim(ros_processes, tmp_path, 5, *params, f"resume_from:={tmp_path / 'events.jsonl'}")
    wait_until(lambda: sim.returncode is not None, "the resumed sim to finish", executor=ros_executor, timeout=90)
    assert sim.returncode == 0, sim.describe()
    # Its first state is one the planners had not decided yet (else they stay silent and it waits them out).
    assert "no move from" not in sim.stderr(), sim.describe()

    summary, events, line = checked_log(tmp_path)
    change, resumed = [e for e in events if e["event"] == "map"]
    assert {"robot_0", "robot_1", "robot_2"} <= set(change["lost"]) and "robot_3" not in change["lost"], change
    assert resumed["lost"] == change["lost"] and resumed["source"] == str(tmp_path / "cropped.map")
    assert [e["event"] for e in events].count("start") == 2
    assert {e["robot_id"] for e in events if e["event"] == "hold"} == set(change["lost"])
    assert any("outside the new 16x20 map" in e["reason"] for e in events if e["event"] == "hold")
    records = step_records(events)
    for rid in change["lost"]:  # not moved, not teleported: on the cell the change found it on, to the end
        moves = {
            (r["from"]["x"], r["from"]["y"], r["to"]["x"], r["to"]["y"])
            for (step, r_id), r in records.items()
            if r_id == rid and step > change["step"]
        }
        assert len(moves) == 1 and len({m[:2] for m in moves} | {m[2:] for m in moves}) == 1, (rid, moves)
    final = {r["robot_id"]: r for r in summary["robots"]}
    assert all(final[rid]["status"] == "lost" for rid in change["lost"])
    assert all(r.status == RobotStatus.LOST for r in robot_states(states[max(states)]) if r.robot_id in change["lost"])
    assert final["robot_3"]["on_goal"] and final["robot_4"]["on_goal"], summary
    print(
        f"\nmap change at step {change['step']}, sim killed and resumed at {resumed['step']}: "
        f"lost {change['lost']}; {line}"
    )


def test_dropped_late_and_doubled_moves_stay_still_and_no_move_runs_twice(
    ros_node, ros_executor, ros_processes, tmp_path
):
    robots = [f"robot_{i}" for i in range(8)]
    relay_log = tmp_path / "relay.jsonl"
    # A delayed move comes 1.6 s after its planner sent it, past the 0.8 s the sim waits for a step.
    sim = start_sim(ros_processes, tmp_path, len(robots), "step_timeout_s:=0.8", "max_steps:=100")
    relay = ros_processes.python(
        RELAY,
        "--robots",
        ",".join(robots),
        "--drop",
        "0.1",
        "--delay",
        "0.1",
        "--twice",
        "0.1",
        "--delay-s",
        "1.6",
        "--seed",
        "7",
        "--log",
        str(relay_log),
    )
    remaps = [a for rid in robots for a in ("-r", f"{rid}/move:={rid}/move_raw")]
    # Per-robot moves, which the relay's per-robot link carries (a FleetMoves would bypass it).
    planner = ros_processes.start(
        [
            FLEET_PLANNER,
            "--ros-args",
            "-p",
            f"robot_ids:=[{', '.join(robots)}]",
            "-p",
            "batched_moves:=false",
            "-p",
            STAND_IN_PLANNER,
            *remaps,
        ],
        name="fleet_planner",
    )
    wait_until(lambda: sim.returncode is not None, "the sim to finish", timeout=120, processes=[relay, planner])
    assert sim.returncode == 0, sim.describe()
    ros_processes.stop(relay)  # its log is complete

    summary, events, line = checked_log(tmp_path)
    ended = (tmp_path / "summary.json").stat().st_mtime
    steps = [e["step"] for e in events if e["event"] == "step"]
    assert steps == list(range(1, len(steps) + 1))  # each step once, none skipped
    assert summary["solved"], summary
    fates, sent_late = {}, {}
    for entry in map(json.loads, relay_log.read_text().splitlines()):
        key = (entry["step"], entry["robot_id"])
        if entry["fate"] == "sent_late":
            sent_late[key] = entry["time"]
            continue
        assert key not in fates, f"the planner sent {key} twice"
        fates[key] = entry
    rejected = {}
    for e in events:
        if e["event"] == "rejected_move":
            rejected.setdefault((e["move_step"], e["robot_id"]), []).append(e["reason"])
    counts = dict.fromkeys(("forward", "drop", "delay", "twice", "planner_late"), 0)
    for (step, rid), r in step_records(events).items():
        sent = fates.get((step, rid))
        assert sent is not None, f"step {step}: no move of {rid} went through the relay"
        counts[sent["fate"]] += 1
        late = rejected.get((step, rid), [])
        if r["move"] == "accepted":
            assert sent["fate"] in ("forward", "twice") and r["action"] == sent["action"], (step, r, sent)
        else:  # it stayed, and the late copies (those that came before the end) were refused, never run
            assert r["move"] == "missing" and r["from"] == r["to"] and r["executed"] == 0, (step, r, sent)
            if sent["fate"] in ("forward", "twice"):  # the planner itself was late (a load spike)
                counts["planner_late"] += 1
                assert len(late) <= 1 + (sent["fate"] == "twice"), (step, rid, late)
                continue
        # The second copy, or the late one if it reached the sim before the episode ended, is refused once.
        if sent["fate"] == "twice":
            assert len(late) == 1 and ("second move" in late[0] or f"is for step {step}," in late[0]), late
        elif sent["fate"] == "delay":
            well_before_end = sent_late.get((step, rid), ended) < ended - 0.5
            assert well_before_end <= len(late) <= 1 and all(f"is for step {step}," in x for x in late), late
        else:
            assert late == [], (step, rid, late)
    assert all(counts[k] for k in ("drop", "delay", "twice")), counts  # each fault happened
    assert counts["planner_late"] <= counts["forward"] // 4, counts
    print(f"\nrelay: {counts}; {line}")


def test_kill_9_of_any_node_in_a_loop_of_runs_leaves_the_rest_consistent_and_each_run_completes(
    ros_node, ros_executor, ros_processes, tmp_path
):
    rng = random.Random(KILL_SEED)
    planners = {"fleet_planner": ["robot_0", "robot_1"], "planner_robot_2": ["robot_2"]}
    # Every node is the victim once in three runs; the step each run kills at is drawn too.
    order = rng.sample(["sim_node", *planners], 1 + len(planners))
    states, sub = watch_states(ros_node)
    report = []
    for run in range(KILL_RUNS):
        run_dir = tmp_path / f"run{run}"
        run_dir.mkdir()
        states.clear()
        # A step waits up to 1.5 s for the live planners' moves, then the dead one's robots stay (0.6 s was
        # too short for a live planner beside a restarting one on a loaded machine: its moves came late for
        # three steps in a row).
        # At least 0.5 s a step: with a good policy the scene is solved in ~11 steps, which at 0.2 s could
        # end before this test's node matched a restarted run's new sim (seen in a clean clone).
        # Steps of 1 s: this node may trail the sim by seconds on a loaded machine, and the kill must come
        # while the victim's robots are still on their way (the scene is solved in about 8 steps).
        sim_params = ("step_timeout_s:=1.5", "step_period_s:=1.0", "max_steps:=150")
        t0 = time.monotonic()
        commands = {
            "fleet_planner": [
                FLEET_PLANNER,
                "--ros-args",
                "-p",
                "robot_ids:=[robot_0, robot_1]",
                "-p",
                STAND_IN_PLANNER,
            ],
            "planner_robot_2": [
                PLANNER,
                "--ros-args",
                "-r",
                "__node:=planner_robot_2",
                "-p",
                "robot_id:=robot_2",
                "-p",
                STAND_IN_PLANNER,
            ],
        }
        procs = {"sim_node": start_sim(ros_processes, run_dir, 3, *sim_params)}
        procs.update((name, ros_processes.start(cmd, name=name)) for name, cmd in commands.items())
        victim, kill_at = order[run % len(order)], rng.randint(2, 5)
        wait_until(
            lambda kill_at=kill_at: states and max(states) >= kill_at,
            f"run {run}: state {kill_at}",
            executor=ros_executor,
            processes=procs.values(),
            timeout=60,
        )
        os.killpg(procs[victim].pid, signal.SIGKILL)
        wait_until(lambda dying=procs[victim]: dying.returncode is not None, f"{victim} to die")
        killed_at = max(states)
        if victim == "sim_node":
            procs[victim] = start_sim(
                ros_processes, run_dir, 3, *sim_params, f"resume_from:={run_dir / 'events.jsonl'}"
            )
        else:
            # Down for two steps at least: the stand-in planner restarts within a step timeout.
            wait_until(
                lambda killed_at=killed_at, sim=procs["sim_node"]: (
                    max(states) >= killed_at + 2 or sim.returncode is not None
                ),
                f"run {run}: two steps without {victim}",
                executor=ros_executor,
                timeout=60,
            )
            procs[victim] = ros_processes.start(commands[victim], name=victim)
        sim = procs["sim_node"]
        wait_until(
            lambda sim=sim: sim.returncode is not None,
            f"run {run}: the sim to finish",
            executor=ros_executor,
            processes=[p for p in procs.values() if p is not sim],
            timeout=90,
        )
        assert sim.returncode == 0, sim.describe()
        if victim == "sim_node":  # the planners decide the resumed sim's first state at once
            assert "no move from" not in sim.stderr(), sim.describe()

        summary, events, line = checked_log(run_dir)
        assert summary["solved"], summary
        assert [e["event"] for e in events].count("start") == (2 if victim == "sim_node" else 1)
        for k, msg in states.items():
            assert len(set(cells(msg).values())) == len(robot_states(msg)), (
                f"run {run}, state {k}: two robots on a cell"
            )
        if victim != "sim_node":  # its robots stayed while it was down, and the rest went on
            records = step_records(events)
            down = [
                step
                for (step, rid), r in records.items()
                if rid in planners[victim] and r["move"] == "missing" and step > killed_at
            ]
            assert down and all(
                records[s, rid]["from"] == records[s, rid]["to"] for s in down for rid in planners[victim]
            ), down
            others = [rid for rid in ("robot_0", "robot_1", "robot_2") if rid not in planners[victim]]
            assert all(any(records[s, rid]["move"] == "accepted" for s in down) for rid in others), down
        ros_processes.stop(*procs.values())
        clean_fastdds_shm()  # what the SIGKILLed participant left in /dev/shm must not trouble the next run
        report.append(f"run {run} ({time.monotonic() - t0:.0f} s): {victim} killed at state {killed_at}, {line}")
    print("\n" + "\n".join(report))
