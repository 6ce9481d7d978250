"""primal.fleet.FleetSim, the fleet authority the sim node wraps: ROS-free, on hand-built worlds."""

import json
import re

import numpy as np
import pytest

from primal.errors import InputError
from primal.fleet import FleetSim, RobotKind, RobotStatus, read_fleet_yaml, robots_from_scen
from primal.grid import EAST, NORTH, SOUTH, STAY, WEST
from primal.movingai import write_map, write_scen


def grid_from(rows):
    """Rows written top line first; '#' = obstacle."""
    return np.array([[c == "#" for c in row] for row in rows[::-1]], dtype=bool)


OPEN = grid_from(["....", "....", "...."])  # 4 wide, 3 high


def fleet(*robots, seed=0, grid=OPEN, start=True, **options):
    sim = FleetSim(grid, seed=seed, **options)
    for rid, cell, goal in robots:
        sim.add_robot(rid, cell, goal)
    if start:
        sim.start()
    return sim


def record(event, rid):
    return next(r for r in event["robots"] if r["robot_id"] == rid)


def test_steps_count_from_zero_and_moves_are_for_the_next_step():
    sim = fleet(("a", (0, 0), (2, 0)), ("b", (3, 2), (3, 0)))
    assert sim.step == 0 and sorted(sim.waiting_for()) == ["a", "b"]
    sim.submit_move("a", 1, EAST)
    assert sim.waiting_for() == ["b"]
    sim.submit_move("b", 1, SOUTH)
    assert sim.waiting_for() == []
    event = sim.advance()
    assert sim.step == 1 and event["step"] == 1
    assert sim.robots["a"].cell == (1, 0) and sim.robots["b"].cell == (3, 1)
    assert sim.robots["a"].last_update_step == 1 and sim.robots["a"].status == RobotStatus.MOVING
    assert record(event, "a") == {
        "robot_id": "a",
        "from": {"x": 0, "y": 0},
        "to": {"x": 1, "y": 0},
        "action": EAST,
        "executed": EAST,
        "failed": False,
        "move": "accepted",
        "source": "primal",
    }
    assert sorted(sim.waiting_for()) == ["a", "b"]
    sim.submit_move("a", 2, EAST)
    sim.submit_move("b", 2, SOUTH)
    event = sim.advance()
    assert sim.step == 2 and event["solved"] and sim.solved()
    assert sim.robots["a"].status == RobotStatus.ON_GOAL


@pytest.mark.parametrize(
    "args, reason",
    [
        (("a", 0, EAST), "is for step 0, the fleet is at step 0 (expects 1)"),
        (("a", 2, EAST), "is for step 2"),
        (("ghost", 1, EAST), "no such robot"),
        (("a", 1, 5), "action 5 is not in 0..4"),
        (("a", 1, -1), "action -1 is not in 0..4"),
    ],
)
def test_bad_moves_are_refused_in_one_line_and_logged(args, reason):
    sim = fleet(("a", (0, 0), (2, 0)))
    sim.pop_events()
    with pytest.raises(InputError, match=re.escape(reason)) as err:
        sim.submit_move(*args)
    assert "\n" not in str(err.value) and repr(args[0]) in str(err.value)
    assert sim.waiting_for() == ["a"] and sim.rejected_moves == 1
    (event,) = sim.pop_events()
    assert event["event"] == "rejected_move" and event["robot_id"] == args[0] and reason in event["reason"]


def test_topic_must_name_the_robot_of_the_message():
    sim = fleet(("a", (0, 0), (2, 0)), ("b", (3, 2), (3, 0)))
    with pytest.raises(InputError, match="move from 'b': message names robot 'a'"):
        sim.submit_move("a", 1, EAST, topic_robot_id="b")
    sim.submit_move("a", 1, EAST, topic_robot_id="a")
    assert sim.waiting_for() == ["b"]


def test_second_move_for_a_step_is_ignored_and_the_first_stands():
    sim = fleet(("a", (0, 0), (2, 0)))
    sim.submit_move("a", 1, EAST)
    with pytest.raises(InputError, match=r"second move for step 1 ignored \(the first, EAST, stands\)"):
        sim.submit_move("a", 1, NORTH)
    sim.advance()
    assert sim.robots["a"].cell == (1, 0)


def test_moves_before_start_are_refused():
    sim = fleet(("a", (0, 0), (2, 0)), start=False)
    with pytest.raises(InputError, match="has not started"):
        sim.submit_move("a", 1, EAST)


def test_a_missing_move_is_stay():
    sim = fleet(("a", (0, 0), (2, 0)), ("b", (3, 2), (3, 0)))
    sim.submit_move("a", 1, EAST)
    event = sim.advance()
    b = record(event, "b")
    assert b["move"] == "missing" and b["action"] == STAY and b["to"] == b["from"]
    assert sim.robots["b"].cell == (3, 2) and sim.robots["b"].status == RobotStatus.IDLE
    assert sim.summary()["missing_moves"] == 1 and sim.summary()["robots"][1]["missing_moves"] == 1


def test_a_robot_silent_for_steps_in_a_row_shows_stale_until_its_planner_answers():
    sim = fleet(("a", (0, 0), (2, 0)), ("b", (3, 2), (3, 0)), stale_after_missing=2)
    statuses = []
    for step, b_moves in enumerate([True, False, True, False, False, False, True], 1):
        sim.submit_move("a", step, STAY)
        if b_moves:
            sim.submit_move("b", step, STAY)
        sim.advance()
        statuses.append(sim.robots["b"].status)
    stale = RobotStatus.STALE
    assert [s == stale for s in statuses] == [False, False, False, False, True, True, False], statuses
    assert sim.robots["b"].cell == (3, 2) and sim.robots["a"].status == RobotStatus.IDLE


def test_failed_move_stays_and_head_on_robots_never_swap():
    sim = fleet(("a", (0, 0), (3, 0)), ("b", (1, 0), (0, 0)))
    sim.submit_move("a", 1, EAST)
    sim.submit_move("b", 1, WEST)
    event = sim.advance()
    assert sim.robots["a"].cell == (0, 0) and sim.robots["b"].cell == (1, 0)
    assert record(event, "a")["failed"] and record(event, "b")["failed"]
    assert sim.robots["a"].status == RobotStatus.STALLED and sim.robots["a"].last_action == STAY
    # Into an obstacle or off the map: stays too.
    sim.submit_move("a", 2, SOUTH)
    sim.advance()
    assert sim.robots["a"].cell == (0, 0) and sim.robots["a"].last_move_failed


def test_move_order_is_seeded_and_decides_who_gets_a_contested_cell():
    def winner(seed):
        sim = fleet(("a", (0, 1), (3, 2)), ("b", (2, 1), (3, 0)), seed=seed)
        sim.submit_move("a", 1, EAST)
        sim.submit_move("b", 1, WEST)
        event = sim.advance()
        cells = {rid: sim.robots[rid].cell for rid in ("a", "b")}
        assert sorted(cells.values()) != [(1, 1), (1, 1)]
        return event["order"][0], cells

    results = [winner(seed) for seed in range(8)]
    assert results == [winner(seed) for seed in range(8)]  # reproducible
    for first, cells in results:
        assert cells[first] == (1, 1)  # the first in order takes the cell, the other fails
    assert {first for first, _ in results} == {"a", "b"}


@pytest.mark.parametrize(
    "robot_id, cell, goal, kind, reason",
    [
        ("c", (1, 1), (3, 1), 0, "cell (1, 1) is an obstacle"),
        ("c", (4, 0), (3, 1), 0, "cell (4, 0) is outside the 4x3 map"),
        ("c", (0, -1), (3, 1), 0, "outside"),
        ("c", (0, 0), (3, 1), 0, "cell (0, 0) is occupied by robot a"),
        ("c", (2, 0), (1, 1), 0, "goal (1, 1) is an obstacle"),
        ("c", (2, 0), (9, 9), 0, "goal (9, 9) is outside"),
        ("c", (2, 0), (3, 2), 0, "goal (3, 2) is already robot a's goal"),
        ("a", (2, 0), (2, 2), 0, "already in the fleet"),
        ("", (2, 0), (2, 2), 0, "must be a letter"),
        ("7up", (2, 0), (2, 2), 0, "must be a letter"),
        ("a/b", (2, 0), (2, 2), 0, "must be a letter"),
        ("a__b", (2, 0), (2, 2), 0, "single underscores"),
        ("c", (2, 0), (2, 2), 7, "kind must be one of"),
    ],
)
def test_add_robot_validation(robot_id, cell, goal, kind, reason):
    grid = grid_from(["....", ".#..", "...."])
    sim = fleet(("a", (0, 0), (3, 2)), grid=grid)
    with pytest.raises(InputError, match=re.escape(reason)):
        sim.add_robot(robot_id, cell, goal, kind)
    assert sim.robot_ids == ["a"] and sim.world.num_agents == 1


def test_a_robot_added_mid_episode_joins_with_the_next_state():
    sim = fleet(("a", (0, 0), (3, 0)))
    robot = sim.add_robot("late", (0, 2), (3, 2), RobotKind.PHYSICAL)
    assert robot.since_step == 1 and sim.expected() == ["a"] and sim.waiting_for() == ["a"]
    with pytest.raises(InputError, match="joined after step 0: its first move is for step 2"):
        sim.submit_move("late", 1, EAST)
    sim.submit_move("a", 1, EAST)
    event = sim.advance()
    assert record(event, "late")["move"] == "joining" and sim.robots["late"].missing_moves == 0
    assert sim.waiting_for() == ["a", "late"]
    sim.submit_move("late", 2, EAST)
    sim.advance()
    assert sim.robots["late"].cell == (1, 2)
    # Added before the start: in state 0.
    sim2 = fleet(("a", (0, 0), (3, 0)), start=False)
    assert sim2.add_robot("b", (0, 2), (3, 2)).since_step == 0


def test_remove_robot_frees_its_cell_and_drops_its_move():
    sim = fleet(("a", (0, 0), (3, 0)), ("b", (1, 0), (3, 2)))
    sim.submit_move("b", 1, NORTH)
    sim.remove_robot("b")
    assert sim.robot_ids == ["a"] and sim.waiting_for() == ["a"]
    with pytest.raises(InputError, match="no such robot"):
        sim.remove_robot("b")
    sim.submit_move("a", 1, EAST)
    sim.advance()
    assert sim.robots["a"].cell == (1, 0)  # b's old cell is free
    sim.add_robot("b", (0, 0), (3, 2))  # the id can be used again


def test_set_goal_validation_and_effect():
    grid = grid_from(["....", ".#..", "...."])
    sim = fleet(("a", (0, 0), (3, 0)), ("b", (0, 2), (3, 2)), grid=grid)
    for goal, reason in (((1, 1), "is an obstacle"), ((5, 0), "outside"), ((3, 2), "already robot b's goal")):
        with pytest.raises(InputError, match=reason):
            sim.set_goal("a", goal)
    with pytest.raises(InputError, match="no such robot"):
        sim.set_goal("ghost", (2, 2))
    assert sim.robots["a"].goal == (3, 0)
    sim.set_goal("a", (0, 0))
    assert sim.robots["a"].goal == (0, 0) and sim.robots["a"].status == RobotStatus.ON_GOAL
    assert sim.world.goals[0].tolist() == [0, 0]
    sim.set_goal("b", (0, 2))
    assert sim.solved()


def test_summary_lists_every_robot_in_map_frame_cells():
    sim = FleetSim(OPEN, seed=3)
    sim.add_robot("a", (0, 0), (1, 0))
    sim.add_robot("b", (3, 2), (3, 2), RobotKind.PHYSICAL)
    sim.start()
    sim.submit_move("a", 1, EAST)
    sim.submit_move("b", 1, STAY)
    sim.advance()
    s = sim.summary(max_steps=10)
    json.dumps(s)  # serialisable as it stands
    assert s["solved"] is True and s["steps"] == 1 and s["max_steps"] == 10 and s["seed"] == 3
    assert s["on_goal"] == 2 and s["makespan"] == 1 and s["sum_of_costs"] == 1 and s["moves"] == 1
    a, b = s["robots"]
    assert a["robot_id"] == "a" and a["kind"] == "simulated" and a["cell"] == {"x": 1, "y": 0}
    assert a["goal"] == {"x": 1, "y": 0} and a["reached_goal_step"] == 1 and a["planner"] == "primal"
    assert b["kind"] == "physical" and b["cell"] == b["goal"] == {"x": 3, "y": 2} and b["reached_goal_step"] == 0


def test_an_empty_fleet_is_not_solved_and_events_say_what_happened():
    sim = FleetSim(OPEN)
    assert not sim.solved()
    sim.add_robot("a", (0, 0), (1, 0))
    sim.start()
    sim.set_goal("a", (2, 0))
    sim.advance()
    kinds = [e["event"] for e in sim.pop_events()]
    assert kinds == ["add_robot", "start", "set_goal", "step"]
    assert sim.pop_events() == []


def test_fleet_yaml_and_scen_robots(tmp_path):
    path = tmp_path / "fleet.yaml"
    path.write_text(
        "robots:\n"
        "  - {robot_id: agv_1, kind: physical, cell: {x: 1, y: 2}, goal: [3, 0]}\n"
        "  - {robot_id: sim_1, cell: [0, 0], goal: {x: 2, y: 2}}\n"
    )
    specs = read_fleet_yaml(path)
    assert [(s.robot_id, s.kind, s.cell, s.goal) for s in specs] == [
        ("agv_1", RobotKind.PHYSICAL, (1, 2), (3, 0)),
        ("sim_1", 0, (0, 0), (2, 2)),
    ]
    for text, reason in (
        ("robots: [{robot_id: a, cell: [0, 0]}]", r"robots\[0\]: missing 'goal'"),
        (
            "robots: [{robot_id: a, cell: [0, 0.5], goal: [1, 1]}]",
            r"robots\[0\].cell: cell coordinates must be integers",
        ),
        ("robots: [{robot_id: a, cell: [0, 0], goal: [1, 1], speed: 2}]", "unknown keys"),
        ("robots: [{robot_id: a, kind: boat, cell: [0, 0], goal: [1, 1]}]", "kind must be one of"),
        ("robots: [{robot_id: 3, cell: [0, 0], goal: [1, 1]}]", "robot id 3"),
        ("robots: {a: 1}", "a 'robots' list"),
        ("robots: [\n  - a: [", ":2"),
    ):
        path.write_text(text)
        with pytest.raises(InputError, match=reason):
            read_fleet_yaml(path)

    write_map(tmp_path / "m.map", OPEN)
    write_scen(tmp_path / "m.scen", "m.map", OPEN, [(0, 0), (3, 2)], [(1, 0), (0, 2)])
    specs = robots_from_scen(tmp_path / "m.scen", OPEN, 2)
    assert [(s.robot_id, s.cell, s.goal) for s in specs] == [("robot_0", (0, 0), (1, 0)), ("robot_1", (3, 2), (0, 2))]


def test_constants_match_the_messages():
    msg = pytest.importorskip("primal_msgs.msg", reason="needs the ROS environment (scripts/env.sh)")
    import primal.fleet as f

    assert (f.RobotKind.SIMULATED, f.RobotKind.PHYSICAL) == (
        msg.RobotState.KIND_SIMULATED,
        msg.RobotState.KIND_PHYSICAL,
    )
    assert [
        f.RobotStatus.IDLE,
        f.RobotStatus.MOVING,
        f.RobotStatus.ON_GOAL,
        f.RobotStatus.STALLED,
        f.RobotStatus.LOST,
        f.RobotStatus.STALE,
        f.RobotStatus.RESCUE,
    ] == [
        msg.RobotState.STATUS_IDLE,
        msg.RobotState.STATUS_MOVING,
        msg.RobotState.STATUS_ON_GOAL,
        msg.RobotState.STATUS_STALLED,
        msg.RobotState.STATUS_LOST,
        msg.RobotState.STATUS_STALE,
        msg.RobotState.STATUS_RESCUE,
    ]


def test_a_smaller_map_mid_run_holds_the_robots_it_strands_lost_and_the_others_go_on(tmp_path):
    from primal.eventlog import replay
    from primal.fleet import RobotStatus

    big = grid_from(["......", "......", "......", "......"])  # 6 x 4
    small = grid_from([".#..", "....", "...."])  # 4 x 3: (1, 2) becomes an obstacle
    sim = fleet(
        ("out", (5, 3), (5, 0)),
        ("blocked", (1, 2), (0, 2)),
        ("far_goal", (3, 1), (5, 1)),
        ("ok", (0, 0), (3, 0)),
        ("west", (2, 2), (0, 1)),
        grid=big,
    )
    lost = sim.set_map(small, "small.map")
    assert sorted(lost) == ["blocked", "far_goal", "out"]
    assert "outside the new 4x3 map" in lost["out"] and "an obstacle" in lost["blocked"]
    assert "goal (5, 1)" in lost["far_goal"]
    assert all(sim.robots[r].status == RobotStatus.LOST for r in lost)
    # The step waits for nobody it strands, and their moves do not run (nobody is teleported either).
    assert sorted(sim.waiting_for()) == ["ok", "west"]
    for rid, action in (("ok", EAST), ("west", WEST), ("blocked", WEST), ("far_goal", EAST)):
        sim.submit_move(rid, 1, action)
    assert sim.missing_count() == 0
    event = sim.advance()
    cells = {rid: r.cell for rid, r in sim.robots.items()}
    assert cells == {"out": (5, 3), "blocked": (1, 2), "far_goal": (3, 1), "ok": (1, 0), "west": (2, 2)}
    assert record(event, "blocked")["executed"] == STAY and record(event, "blocked")["failed"]
    # "west" could not enter the stranded robot's cell; nor can anyone step off the new map.
    assert record(event, "west")["failed"]
    with pytest.raises(InputError, match="not a free cell"):
        sim.set_goal("out", (0, 2))
    with pytest.raises(InputError, match="outside the 4x3 map"):
        sim.add_robot("late", (5, 0), (0, 1))
    sim.release("blocked")  # e.g. a bridge reporting the robot fine: the map still strands it
    assert sim.robots["blocked"].status == RobotStatus.LOST
    sim.set_goal("far_goal", (3, 2))  # a goal on the new map releases a robot lost for its goal alone
    assert sim.robots["far_goal"].held is None
    sim.submit_move("ok", 2, EAST)
    sim.submit_move("far_goal", 2, NORTH)
    sim.advance()
    assert sim.robots["far_goal"].cell == (3, 2) and sim.robots["ok"].cell == (2, 0)
    assert sim.set_map(small) == {}  # the same map again changes nothing
    assert sorted(sim.set_map(big)) == []  # the big map back: everyone is free again
    assert all(r.held is None for r in sim.robots.values())
    sim.submit_move("out", 3, SOUTH)
    sim.advance()
    assert sim.robots["out"].cell == (5, 2)
    events = sim.pop_events()
    kinds = [e["event"] for e in events]
    assert kinds.count("map") == 2 and kinds.count("hold") == 3 and kinds.count("release") == 3
    log = tmp_path / "events.jsonl"
    log.write_text("".join(json.dumps(e) + "\n" for e in events))
    (tmp_path / "summary.json").write_text(json.dumps(sim.summary()))
    report = replay(log, tmp_path / "summary.json")
    assert report.ok and report.steps == 3, report.violations
    # A log whose map event hides a stranded robot is caught.
    forged = [dict(e, lost=[]) if e["event"] == "map" else e for e in events]
    log.write_text("".join(json.dumps(e) + "\n" for e in forged))
    assert any("not listed lost" in v for v in replay(log).violations)


def test_under_the_shield_a_follower_always_moves_where_the_paper_rule_sometimes_fails_it():
    corridor = grid_from(["....."])
    outcomes = {}
    for resolution in ("random_order", "shield"):
        failed = 0
        for seed in range(12):
            sim = FleetSim(corridor, seed=seed, step_resolution=resolution)
            sim.add_robot("a", (0, 0), (3, 0))
            sim.add_robot("b", (1, 0), (4, 0))
            sim.start()
            sim.submit_move("a", 1, EAST)
            sim.submit_move("b", 1, EAST)
            event = sim.advance()
            failed += record(event, "a")["failed"]
            assert record(event, "b")["executed"] == EAST
            if resolution == "shield":
                assert event["resolution"] == "shield" and event["order"] == ["b", "a"]
        outcomes[resolution] = failed
    assert outcomes["random_order"] > 0 and outcomes["shield"] == 0


def test_under_the_shield_missing_held_and_physical_robots_are_obstacles_and_asked_moves_come_first():
    sim = FleetSim(OPEN, seed=0, step_resolution="shield")
    sim.add_robot("quiet", (1, 0), (1, 0))  # sends no move: stays
    sim.add_robot("pusher", (0, 0), (3, 0))
    sim.add_robot("held", (2, 1), (2, 1))
    sim.add_robot("agv", (3, 2), (0, 2), kind="physical")
    sim.add_robot("free", (0, 2), (0, 1))
    sim.set_confirms_moves("agv")
    sim.start()
    sim.hold("held", RobotStatus.STALE, "test")
    sim.submit_move("pusher", 1, EAST, probabilities=[0.0, 0.1, 0.9, 0.0, 0.0])  # into the quiet robot's cell
    sim.submit_move("agv", 1, WEST)
    sim.submit_move("free", 1, EAST, probabilities=[float("nan")] * 5)  # asks EAST although its goal is SOUTH
    event = sim.advance()
    assert record(event, "quiet")["executed"] == STAY and record(event, "held")["executed"] == STAY
    assert record(event, "pusher")["to"] != record(event, "quiet")["from"]  # nobody enters a fixed robot's cell
    assert record(event, "free")["executed"] == EAST  # its own move first
    assert record(event, "agv")["executed"] == WEST and event["order"][-1] == "agv"  # physical robots move last
    with pytest.raises(ValueError, match="step_resolution"):
        FleetSim(OPEN, step_resolution="fastest")
