"""fleet_bringup supervises its children: kill -9 of a planner, an AGV bridge, an emulated AGV or the sim
mid-run, and the bring-up restarts it (the sim from its own event log); the fleet finishes, the summary
records every death, and scripts/check_event_log.py passes the log.  A child out of restarts is given up
on and the scene goes on without it; with ``--no-respawn`` a death stops the scene, as it always did.
"""

import psutil
import pytest

import fleet_helpers
from fleet_helpers import DATA, STAND_IN_BRINGUP, executable, scene_args
from primal.fleet import robots_from_scen
from primal.movingai import write_scen
from primal.occupancy import load_map
from primal_bringup.supervisor import EventLogTail
from ros_helpers import clean_fastdds_shm, require_ros_env, wait_until
from test_faults import checked_log, step_records
from test_fleet_viz import read as read_rrd

BRINGUP = executable("primal_bringup", "fleet_bringup")
MAP, SCEN = DATA / "sparse-20.map", DATA / "sparse-20.scen"
AGENTS = 4
# Loose: 2 shared cores, and a restarted planner loads torch and the model again.
RUN_TIMEOUT_S = 300.0


@pytest.fixture(autouse=True)
def _ros_env():
    require_ros_env()
    yield
    clean_fastdds_shm()  # the killed processes' shared memory


def scene(*extra, max_steps=256, step_timeout_s=1.0, step_period_s=0.2) -> list:
    """The scene of these tests; steps of ``step_period_s`` at least, so that a kill timed on the event log
    lands while the fleet is still under way (the stand-in planner decides in a millisecond)."""
    return [
        *scene_args(MAP, SCEN, AGENTS, max_steps, 0, "sample", step_timeout_s),
        *STAND_IN_BRINGUP,
        "--step-period",
        str(step_period_s),
        *extra,
    ]


def kill_when(proc, events_path, what: str, ready, names: list[str]) -> int:
    """SIGKILL the bring-up's children of these node names once ``ready(tail)`` holds for the event log's
    :class:`EventLogTail`; the step it had reached."""
    tail = EventLogTail(str(events_path))

    def reached():
        tail.poll()
        return tail.step is not None and ready(tail)

    wait_until(reached, what, processes=[proc], timeout=120)
    children = psutil.Process(proc.pid).children()
    # A planner_container's own remap names it (planner_container:__node:=NAME).
    victims = [next(c for c in children if any(a.endswith(f"__node:={name}") for a in c.cmdline())) for name in names]
    for v in victims:
        v.kill()
    return tail.step


def kill_at_step(proc, events_path, step: int, names: list[str]) -> int:
    return kill_when(proc, events_path, f"step {step} in the event log", lambda t: t.step >= step, names)


def deaths(summary) -> dict[str, dict]:
    return {d["process"]: d for d in summary["supervision"]["deaths"]}


def process_events(events) -> list[tuple]:
    """(process, what, status) of the event log's process records, in the order the sim logged them; their
    ``seq`` must run 1, 2, ... (each once, none lost)."""
    records = [e for e in events if e["event"] == "process"]
    assert [e["seq"] for e in records] == list(range(1, len(records) + 1)), records
    return [(e["process"], e["what"], e.get("status")) for e in records]


def test_killed_planner_bridge_and_emulated_agv_are_restarted_and_the_fleet_finishes(ros_processes, tmp_path):
    """robot_1's planner is killed while the fleet moves; robot_0 (physical) loses its bridge and its emulated
    AGV once on its goal: one that dies mid-move leaves its robot held, the sim's rule for an unconfirmed move
    (docs/reliability.md)."""
    # robot_0 is 3 cells from its goal, robot_1 about 24 from its: the fleet goes on long after robot_0 arrived.
    grid = load_map(MAP).grid
    r = robots_from_scen(SCEN, grid, 5)
    scen = tmp_path / "scene.scen"
    starts, goals = [r[2].cell, r[4].cell, r[0].cell, r[1].cell], [r[2].goal, r[3].goal, r[0].goal, r[1].goal]
    write_scen(scen, MAP.name, grid, starts, goals)
    goal = goals[0]
    events = tmp_path / "events.jsonl"
    agv = ["agv_bridge_robot_0", "emulated_agv_robot_0"]
    killed = []

    def kill(p):
        killed.append(kill_at_step(p, events, 2, ["planner_robot_1"]))
        kill_when(p, events, "robot_0 on its goal", lambda t: t.cells.get("robot_0") == goal, agv)

    args = scene("--physical", "1")
    args[args.index(SCEN)] = scen
    proc, _, _ = fleet_helpers.run_bringup(ros_processes, tmp_path, args, RUN_TIMEOUT_S, while_running=kill)
    summary, events, _ = checked_log(tmp_path)
    assert summary["solved"], summary
    out = proc.stdout()
    for name in ["planner_robot_1", *agv]:
        assert f"{name} exited with status -9 at step" in out and f"restarted {name} (" in out, out
        d = deaths(summary)[name]
        assert d["status"] == -9 and d["restarted"] and d["step"] >= 2 and d["downtime_s"] > 0, d
    assert len(summary["supervision"]["deaths"]) == 3 and summary["supervision"]["given_up"] == []
    # The event log has them too, each exit before its restart (the last ones may come after the episode ended).
    logged = process_events(events)
    assert all(rec[0] in deaths(summary) and rec[1] in ("exited", "restarted") for rec in logged), logged
    for name in ["planner_robot_1", *agv]:
        mine = [rec for rec in logged if rec[0] == name]
        assert mine in ([(name, "exited", -9), (name, "restarted", None)], [(name, "exited", -9)]), logged
    assert ("planner_robot_1", "restarted", None) in logged  # long before the end: robot_1 needed it back
    # Its planner down, robot_1 had no move for a while: it stayed where it was.
    missing = [
        r
        for (k, rid), r in step_records(events).items()
        if rid == "robot_1" and k > killed[0] and r["move"] == "missing"
    ]
    assert missing and all(r["from"] == r["to"] for r in missing), missing
    # Its bridge silent, robot_0 may have been held STALE: the restarted bridge released it.
    marks = [e["event"] for e in events if e["event"] in ("hold", "release") and e["robot_id"] == "robot_0"]
    assert not marks or marks[-1] == "release", marks


def test_a_killed_planner_container_is_restarted_with_all_its_nodes(ros_processes, tmp_path):
    """4 robots, 2 planner nodes to a container: killing planners_0 (robot_0 and robot_1) mid-run restarts it,
    and the fleet finishes."""
    events = tmp_path / "events.jsonl"
    args = scene("--planners-per-process", "2")
    proc, _, _ = fleet_helpers.run_bringup(
        ros_processes,
        tmp_path,
        args,
        RUN_TIMEOUT_S,
        while_running=lambda p: kill_at_step(p, events, 2, ["planners_0"]),
    )
    summary, _, _ = checked_log(tmp_path)
    assert summary["solved"], summary
    out = proc.stdout()
    assert "planners_0 exited with status -9 at step" in out and "restarted planners_0 (" in out, out
    (death,) = summary["supervision"]["deaths"]
    assert death["process"] == "planners_0" and death["status"] == -9 and death["restarted"], death


def run_killing_mid_move(ros_node, ros_executor, ros_processes, tmp_path, node_name: str):
    """A 2-robot scene, robot_0 physical (8 cells to go): ``node_name`` is killed with SIGKILL while robot_0's
    AGV drives between two cells.  Returns (process, summary, events) once the scene ended, its log checked."""
    from geometry_msgs.msg import PoseStamped

    poses = []
    ros_node.create_subscription(PoseStamped, "robot_0/pose", lambda m: poses.append(m.pose.position), 10)

    def between_cells() -> bool:
        # More than 0.3 of a cell off every cell centre (1 m cells): the AGV is carrying out a command.
        return bool(poses) and max(abs(v % 1.0 - 0.5) for v in (poses[-1].x, poses[-1].y)) > 0.3

    def kill(p):
        wait_until(between_cells, "robot_0 between two cells", executor=ros_executor, processes=[p], timeout=120)
        next(c for c in psutil.Process(p.pid).children() if f"__node:={node_name}" in c.cmdline()).kill()

    args = [*scene_args(MAP, SCEN, 2, 256, 0, "sample", 1.0), *STAND_IN_BRINGUP, "--physical", "1"]
    proc, _, _ = fleet_helpers.run_bringup(ros_processes, tmp_path, args, RUN_TIMEOUT_S, while_running=kill)
    summary, events, _ = checked_log(tmp_path)
    return proc, summary, events


def test_a_bridge_killed_mid_move_leaves_its_robot_held_until_the_restarted_bridge_places_it(
    ros_node, ros_executor, ros_processes, tmp_path
):
    """robot_0's bridge dies while its AGV drives between two cells: the sim undoes the unconfirmed move and
    holds robot_0 stalled where it was; the restarted bridge finds the AGV on the cell it went on to, and the
    sim places robot_0 there and releases it (docs/reliability.md)."""
    proc, summary, events = run_killing_mid_move(ros_node, ros_executor, ros_processes, tmp_path, "agv_bridge_robot_0")
    assert summary["solved"], summary
    assert deaths(summary)["agv_bridge_robot_0"]["restarted"], summary["supervision"]
    marks = [e for e in events if e["event"] in ("hold", "release", "relocate") and e["robot_id"] == "robot_0"]
    relocated = [e for e in marks if e["event"] == "relocate"]
    assert len(relocated) == 1 and marks[-1]["event"] == "release", marks
    held = next(e for e in marks if e["event"] == "hold")
    assert held["status"] == "stalled" and relocated[0]["from"] == held["cell"], marks
    assert "robot_0: its bridge reports it on" in proc.stdout() + proc.stderr()


def test_an_agv_killed_mid_move_while_its_bridge_lives_is_held_stalled_and_released_once_it_is_back(
    ros_node, ros_executor, ros_processes, tmp_path
):
    """robot_0's emulated AGV dies between two cells; its bridge lives on: the move stalls (the pose went
    silent), the sim holds robot_0 stalled on the cell it left, the restarted AGV comes back on that cell,
    the bridge takes it back and the sim releases it; the fleet finishes."""
    _, summary, events = run_killing_mid_move(ros_node, ros_executor, ros_processes, tmp_path, "emulated_agv_robot_0")
    assert summary["solved"], summary
    assert list(deaths(summary)) == ["emulated_agv_robot_0"] and deaths(summary)["emulated_agv_robot_0"]["restarted"]
    marks = [e for e in events if e["event"] in ("hold", "release", "relocate") and e["robot_id"] == "robot_0"]
    stalled = [e for e in marks if e["event"] == "hold" and e["status"] == "stalled"]
    assert stalled and marks[-1]["event"] == "release", marks


def test_a_killed_sim_resumes_from_its_event_log_and_no_step_runs_twice_or_is_lost(ros_processes, tmp_path):
    # Steps of 0.5 s: the resumed sim runs long enough to match fleet/supervision (discovery can take a
    # second or two on a busy machine) and log what it missed.
    proc, _, _ = fleet_helpers.run_bringup(
        ros_processes,
        tmp_path,
        scene(step_period_s=0.5),
        RUN_TIMEOUT_S,
        while_running=lambda p: kill_at_step(p, tmp_path / "events.jsonl", 3, ["sim_node"]),
    )
    summary, events, _ = checked_log(tmp_path)
    assert summary["solved"], summary
    assert "sim_node exited with status -9 at step" in proc.stdout()
    assert "restarting it from its event log" in proc.stdout()
    assert list(deaths(summary)) == ["sim_node"] and deaths(summary)["sim_node"]["restarted"]
    steps = [e["step"] for e in events if e["event"] == "step"]
    assert steps == list(range(1, summary["steps"] + 1)), steps
    assert sum(e["event"] == "start" for e in events) == 2  # two runs, the second resumed
    # The resumed sim logged its predecessor's death and its own start once each (they come to it again
    # on a transient-local topic).
    assert process_events(events) == [("sim_node", "exited", -9), ("sim_node", "restarted", None)]


def test_a_child_out_of_restarts_is_given_up_on_and_the_scene_goes_on(ros_processes, tmp_path):
    killed = []
    proc, summary, _ = fleet_helpers.run_bringup(
        ros_processes,
        tmp_path,
        # Steps of 0.3 s at least: robot_1 is 7 steps from its goal, and its planner must die on the way.
        scene(
            "--max-restarts",
            "0",
            "--rrd",
            str(tmp_path / "run.rrd"),
            max_steps=40,
            step_timeout_s=0.3,
            step_period_s=0.3,
        ),
        RUN_TIMEOUT_S,
        while_running=lambda p: killed.append(kill_at_step(p, tmp_path / "events.jsonl", 2, ["planner_robot_1"])),
    )
    assert "planner_robot_1 exited with status -9 at step" in proc.stdout()
    assert "giving up on it; the scene goes on without it" in proc.stdout()
    assert summary["supervision"]["given_up"] == ["planner_robot_1"]
    assert not deaths(summary)["planner_robot_1"]["restarted"]
    # After its last move robot_1 never moved again: an obstacle where it stood, for the rest of the run.
    # When its planner died is not known to the step (the kill was timed on the event log, which trails
    # the sim, and moves sent before the kill still count), so the check starts after its last move.
    _, events, _ = checked_log(tmp_path)
    records = sorted((k, r) for (k, rid), r in step_records(events).items() if rid == "robot_1")
    last_move = max((k for k, r in records if r["move"] != "missing"), default=0)
    after = [r for k, r in records if k > last_move]
    assert killed and len(after) >= 10, records
    assert all(r["move"] == "missing" and r["from"] == r["to"] for r in after), records
    assert process_events(events) == [("planner_robot_1", "exited", -9), ("planner_robot_1", "given_up", None)]
    # The Rerun view marks both, on the step the supervision saw them.
    lines = read_rrd(tmp_path / "run.rrd", "/fleet/supervision", index="log_time")
    step = deaths(summary)["planner_robot_1"]["step"]
    assert [t[0] for t in lines["TextLog:text"]] == [
        f"planner_robot_1 exited with status -9 at step {step}",
        f"planner_robot_1 given up on at step {step}: it stays down",
    ]
    assert [
        v[0] for v in read_rrd(tmp_path / "run.rrd", "/metrics/processes_down", index="log_time")["Scalars:scalars"]
    ] == [1, 1]


def test_no_respawn_stops_the_scene_when_a_planner_dies(ros_processes, tmp_path):
    proc = ros_processes.start(
        [BRINGUP, *scene("--no-respawn", "--event-log", tmp_path / "events.jsonl")], name="fleet_bringup"
    )
    kill_at_step(proc, tmp_path / "events.jsonl", 2, ["planner_robot_1"])
    wait_until(lambda: proc.returncode is not None, "fleet_bringup to stop", timeout=60)
    assert proc.returncode == 1, proc.describe()
    assert "error: planner_robot_1 exited with status -9; stopping the scene" in proc.stdout()
    assert "restart" not in proc.stdout()


def test_bad_supervision_flags_are_one_line(ros_processes):
    runs = [
        (["--respawn-delay", "-1"], "error: --respawn-delay must be >= 0"),
        (["--max-restarts", "-2"], "error: --max-restarts must be >= 0"),
        (["--restart-window", "0"], "error: --restart-window must be > 0"),
    ]
    procs = [ros_processes.start([BRINGUP, *scene(*args)], name="fleet_bringup") for args, _ in runs]
    for proc, (_, message) in zip(procs, runs):
        wait_until(lambda proc=proc: proc.returncode is not None, "fleet_bringup to exit", timeout=30)
        assert proc.returncode == 2 and proc.stdout().strip() == f"fleet_bringup: {message}", proc.describe()
