"""Physical robots, ROS-free: snapping a pose to a cell, a move's arrival or stall, the fleet holding a robot."""

import math

import numpy as np
import pytest

from primal.fleet import FleetSim, RobotKind, RobotStatus
from primal.grid import EAST, NORTH, STAY, WEST
from primal.physical import SNAP_LOST, SNAP_OFF_GRID, SNAP_OK, SNAP_STALE, MoveTracker, Snap, cell_centre, snap_pose

# 4 wide, 3 high, 0.5 m cells, origin (-1, 2); cell (2, 1) is an obstacle.
GRID = np.zeros((3, 4), dtype=bool)
GRID[1, 2] = True
RES, ORIGIN = 0.5, (-1.0, 2.0)


def test_a_pose_near_a_cells_centre_snaps_to_it():
    x, y = cell_centre((1, 2), RES, ORIGIN)
    assert (x, y) == (-0.25, 3.25)
    for dx, dy in ((0, 0), (0.12, -0.12), (-0.124, 0.05)):
        snap = snap_pose(x + dx, y + dy, GRID, RES, ORIGIN, tolerance=0.25)
        assert (snap.status, snap.cell) == (SNAP_OK, (1, 2))


def test_a_pose_between_cells_is_off_grid_not_rounded():
    x, y = cell_centre((1, 0), RES, ORIGIN)
    snap = snap_pose(x + 0.2, y, GRID, RES, ORIGIN, tolerance=0.25)  # 0.4 cells from the centre
    assert snap.status == SNAP_OFF_GRID and "tolerance 0.25" in snap.reason
    assert snap_pose(x + 0.2, y, GRID, RES, ORIGIN, tolerance=0.45).status == SNAP_OK


@pytest.mark.parametrize(
    "x, y, why",
    [
        (math.nan, 2.5, "not finite"),
        (0.0, math.inf, "not finite"),
        (-1.01, 2.5, "outside the 4x3 map"),
        (1.01, 2.5, "outside"),
        (0.0, 3.51, "outside"),
        (cell_centre((2, 1), RES, ORIGIN)[0], cell_centre((2, 1), RES, ORIGIN)[1], "obstacle cell (2, 1)"),
    ],
)
def test_nan_off_map_and_obstacle_poses_are_lost(x, y, why):
    snap = snap_pose(x, y, GRID, RES, ORIGIN)
    assert snap.status == SNAP_LOST and snap.cell is None and why in snap.reason


def test_a_move_is_done_when_the_pose_arrives_within_tolerance():
    t = MoveTracker(timeout_s=2.0)
    t.update(snap_pose(*cell_centre((0, 0), RES, ORIGIN), GRID, RES, ORIGIN), now=0.0)
    assert t.confirmed == (0, 0) and t.state == t.IDLE
    assert t.command(step=1, action=EAST, now=0.0) == (1, 0)
    x, y = cell_centre((0, 0), RES, ORIGIN)
    assert t.update(snap_pose(x + 0.25, y, GRID, RES, ORIGIN), now=0.5) == t.MOVING  # half-way: off grid
    assert t.confirmed == (0, 0)
    assert t.update(snap_pose(x + 0.48, y + 0.02, GRID, RES, ORIGIN), now=1.0) == t.IDLE
    assert (t.confirmed, t.step) == ((1, 0), 1)


def test_a_move_not_done_in_time_is_stalled_and_the_robot_held_where_it_was():
    t = MoveTracker(timeout_s=2.0)
    start = snap_pose(*cell_centre((0, 0), RES, ORIGIN), GRID, RES, ORIGIN)
    t.update(start, now=0.0)
    t.command(step=3, action=NORTH, now=0.0)
    assert t.update(start, now=1.9) == t.MOVING
    assert t.update(start, now=2.1) == t.STALLED
    assert (t.confirmed, t.step, t.target) == ((0, 0), 3, None)
    # Held: no more commands, even once the pose is fine again.
    assert t.command(step=4, action=NORTH, now=3.0) is None
    assert t.update(start, now=3.0) == t.STALLED and t.confirmed == (0, 0)


@pytest.mark.parametrize("back_on", [(0, 0), (0, 1)], ids=["its-cell", "the-target"])
def test_a_stalled_robot_whose_pose_went_silent_and_comes_back_on_a_cell_of_the_move_is_ready(back_on):
    """Its computer restarted mid-move: the pose went stale, the move stalled, and the robot reports again on
    the cell it left or the one it was going to."""
    t = MoveTracker(timeout_s=2.0)
    start = snap_pose(*cell_centre((0, 0), RES, ORIGIN), GRID, RES, ORIGIN)
    t.update(start, now=0.0)
    t.command(step=3, action=NORTH, now=0.0)
    assert t.update(Snap(SNAP_STALE, None, "no pose"), now=1.0) == t.MOVING
    assert t.update(Snap(SNAP_STALE, None, "no pose"), now=2.5) == t.STALLED
    elsewhere = snap_pose(*cell_centre((2, 0), RES, ORIGIN), GRID, RES, ORIGIN)
    assert t.update(elsewhere, now=3.0) == t.STALLED  # not a cell of the move: still held
    back = snap_pose(*cell_centre(back_on, RES, ORIGIN), GRID, RES, ORIGIN)
    assert t.update(back, now=3.5) == t.IDLE and t.confirmed == back_on and t.step == 3
    assert t.command(step=4, action=EAST, now=4.0) is not None


def _sim():
    sim = FleetSim(np.zeros((1, 5), dtype=bool), seed=0)
    sim.add_robot("p", (1, 0), (3, 0), RobotKind.PHYSICAL)
    sim.add_robot("a", (0, 0), (4, 0))
    sim.set_confirms_moves("p")
    sim.start()
    return sim


def test_no_robot_enters_a_physical_robots_cell_in_the_step_it_may_be_leaving():
    sim = _sim()
    sim.submit_move("p", 1, EAST)
    sim.submit_move("a", 1, EAST)
    step = sim.advance()
    moved = {r["robot_id"]: (r["to"], r["failed"]) for r in step["robots"]}
    assert moved == {"p": ({"x": 2, "y": 0}, False), "a": ({"x": 0, "y": 0}, True)}


def test_a_physical_robot_that_did_not_arrive_goes_back_and_is_held_an_obstacle():
    sim = _sim()
    sim.submit_move("p", 1, EAST)
    sim.advance()
    sim.undo_move("p", "did not arrive")
    p = sim.robots["p"]
    assert (p.cell, p.status, p.last_move_failed) == ((1, 0), RobotStatus.STALLED, True)
    events = sim.pop_events()
    step = next(e for e in events if e["event"] == "step")
    record = {k: step["robots"][0][k] for k in ("robot_id", "from", "to", "action", "executed", "failed")}
    assert record == {
        "robot_id": "p",
        "from": {"x": 1, "y": 0},
        "to": {"x": 1, "y": 0},
        "action": EAST,
        "executed": STAY,
        "failed": True,
    }
    assert events[-1]["event"] == "hold" and events[-1]["status"] == "stalled"
    # Held: its moves execute as STAY, and the cell stays blocked for the others.
    sim.submit_move("p", 2, EAST)
    sim.submit_move("a", 2, EAST)
    sim.advance()
    assert sim.robots["p"].cell == (1, 0) and sim.robots["p"].status == RobotStatus.STALLED
    sim.submit_move("p", 3, WEST)
    sim.submit_move("a", 3, EAST)
    sim.advance()
    assert sim.robots["a"].cell == (0, 0) and sim.robots["a"].failed_moves == 2
    sim.release("p")
    sim.hold("p", RobotStatus.STALE, "no report")
    assert sim.robots["p"].status == RobotStatus.STALE
    sim.release("p")
    sim.submit_move("p", 4, EAST)
    sim.advance()
    assert sim.robots["p"].cell == (2, 0)


def test_a_restarted_sim_takes_the_fleet_from_the_end_of_its_event_log(tmp_path):
    import json

    from primal.fleet_resume import fleet_at_end

    sim = _sim()
    sim.submit_move("p", 1, EAST)
    sim.submit_move("a", 1, STAY)
    sim.advance()
    sim.set_goal("a", (0, 0))
    sim.add_robot("late", (4, 0), (4, 0))
    sim.advance()
    sim.remove_robot("late")
    lines = [json.dumps(e) for e in sim.pop_events()]
    (tmp_path / "events.jsonl").write_text("\n".join(lines) + '\n{"event": "step", "st')  # cut short by a kill
    step, robots = fleet_at_end(tmp_path / "events.jsonl")
    assert step == 2
    assert [(r.robot_id, r.cell, r.goal, r.kind) for r in robots] == [
        ("p", (2, 0), (3, 0), RobotKind.PHYSICAL),
        ("a", (0, 0), (0, 0), 0),
    ]


def test_a_held_robot_is_placed_on_the_cell_its_restarted_bridge_reports_if_free_and_next_to_it(tmp_path):
    """Its bridge died mid-move: the move was undone, yet the robot arrived. Replay and resume agree."""
    import json

    from primal.errors import InputError
    from primal.eventlog import replay
    from primal.fleet_resume import fleet_at_end

    sim = _sim()
    sim.submit_move("p", 1, EAST)
    sim.advance()
    sim.undo_move("p", "no arrival report")
    assert sim.robots["p"].cell == (1, 0) and sim.robots["p"].held == RobotStatus.STALLED
    with pytest.raises(InputError, match=r"^p: reported cell \(3, 0\) is not \(1, 0\) or next to it"):
        sim.relocate("p", (3, 0))
    with pytest.raises(InputError, match=r"^p: reported cell \(0, 0\) is a's"):
        sim.relocate("p", (0, 0))
    with pytest.raises(InputError, match=r"^p: reported cell \(5, 0\) is outside"):
        sim.relocate("p", (5, 0))
    with pytest.raises(InputError, match=r"^a: only a robot held"):
        sim.relocate("a", (1, 0))
    assert sim.robots["p"].cell == (1, 0) and sim.robots["p"].held == RobotStatus.STALLED
    sim.relocate("p", (2, 0), "its bridge reports it on (2, 0)")
    p = sim.robots["p"]
    assert (p.cell, p.held, p.status) == ((2, 0), None, RobotStatus.STALLED)  # the undone move still failed
    # The cell it left is free now and the one it is on is not: a's move east goes through, p's next too.
    sim.submit_move("p", 2, EAST)
    sim.submit_move("a", 2, EAST)
    sim.advance()
    assert sim.robots["p"].cell == (3, 0) and sim.robots["a"].cell == (1, 0)
    events = sim.pop_events()
    relocate = next(e for e in events if e["event"] == "relocate")
    assert relocate == {
        "event": "relocate",
        "step": 1,
        "robot_id": "p",
        "from": {"x": 1, "y": 0},
        "to": {"x": 2, "y": 0},
        "reason": "its bridge reports it on (2, 0)",
    }
    assert [e["event"] for e in events].index("release") > [e["event"] for e in events].index("relocate")
    log = tmp_path / "events.jsonl"
    log.write_text("".join(json.dumps(e) + "\n" for e in events))
    assert replay(log).ok, replay(log).violations
    assert [(r.robot_id, r.cell) for r in fleet_at_end(log)[1]] == [("p", (3, 0)), ("a", (1, 0))]
    # A log that relocates a robot onto another's cell breaks the invariant.
    bad = dict(relocate, to={"x": 0, "y": 0})
    log.write_text("".join(json.dumps(bad if e is relocate else e) + "\n" for e in events))
    assert any("share (0, 0)" in v for v in replay(log).violations)


def test_the_summary_names_robots_whose_moves_were_missing():
    sim = _sim()
    for step in range(1, 4):
        if step != 2:
            sim.submit_move("p", step, STAY)
        sim.advance()  # "a" never sends a move
    assert sim.summary()["silent_robots"] == [
        {"robot_id": "a", "missing_moves": 3, "first_missing_step": 1, "last_missing_step": 3, "never_answered": True},
        {"robot_id": "p", "missing_moves": 1, "first_missing_step": 2, "last_missing_step": 2, "never_answered": False},
    ]
