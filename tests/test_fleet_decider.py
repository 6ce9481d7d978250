"""primal.policy.fleet_decider: what both planner nodes run, ROS-free."""

import numpy as np
import pytest

from fleet_helpers import write_tiny_model
from primal.fleet import FleetSim, RobotView
from primal.policy.fleet_decider import FleetDecider, SharedDecider, run_fleet
from primal.policy.rollout import PolicyRunner

GRID = np.zeros((12, 12), dtype=bool)
GRID[4, 3:9] = True
ROBOTS = [RobotView(f"r{i}", (i, 0), (11 - i, 11)) for i in range(6)]


@pytest.fixture(scope="module")
def model(tmp_path_factory):
    return write_tiny_model(tmp_path_factory.mktemp("model") / "tiny.safetensors")


def decider(model, mode="sample", seed=5):
    d = FleetDecider(PolicyRunner.from_file(model, mode, seed))
    d.set_map(GRID)
    return d


def episode(model, how: str, steps=12):
    """Decisions per step of every robot: by one decider for all ("batched"), one decider per robot
    ("single"), or one shared by a planner per robot ("shared", the planners asking in turn)."""
    sim = FleetSim(GRID, seed=1)
    for r in ROBOTS:
        sim.add_robot(r.robot_id, r.cell, r.goal)
    sim.start()
    ids = [r.robot_id for r in ROBOTS]
    if how == "batched":
        deciders = {"all": decider(model)}
    elif how == "single":
        deciders = {rid: decider(model) for rid in ids}
    else:
        shared = SharedDecider(decider(model))
        shared.members.update(ids)
        deciders = {rid: shared for rid in reversed(ids)}
    log = []
    for _ in range(steps):
        views = [RobotView(r.robot_id, r.cell, r.goal) for r in sim.state()]
        decisions = []
        for name, d in deciders.items():
            decisions += d.decide(sim.step, views, None if name == "all" else {name})[0]
        decisions.sort(key=lambda d: d.robot_id)
        log.append([(d.robot_id, d.step, d.action, d.probabilities) for d in decisions])
        for d in decisions:
            sim.submit_move(d.robot_id, d.step, d.action)
        sim.advance()
    return log


@pytest.mark.slow
@pytest.mark.parametrize("how", ["batched", "shared"])
def test_one_batched_decider_decides_as_one_decider_per_robot(model, how):
    batched, single = episode(model, how), episode(model, "single")
    assert [[x[:3] for x in step] for step in batched] == [[x[:3] for x in step] for step in single]
    for b, s in zip(batched, single):
        np.testing.assert_allclose(np.array([x[3] for x in b]), np.array([x[3] for x in s]), atol=1e-5)
    assert len({x[2] for step in batched for x in step}) > 1  # the check is not vacuous


def test_a_shared_decider_decides_a_step_once_for_all_members_and_leaves_rescued_robots_out(model):
    shared = SharedDecider(decider(model))
    shared.members.update({"r0", "r1", "r2"})
    robots = [
        RobotView(r.robot_id, r.cell, r.goal, planner="rescue" if r.robot_id == "r2" else "primal") for r in ROBOTS
    ]
    first, _ = shared.decide(3, robots, {"r0"})
    assert [(x.robot_id, x.step) for x in first] == [("r0", 4)]
    assert shared.decider.last_step == 3 and shared.decide(3, robots, {"r2"}) == ([], [])
    (r1,), _ = shared.decide(3, robots, {"r1"})
    shared.decide(4, robots, {"r0"})
    # A member late for step 3 gets step 3's decision, not a re-decision (which would reset every memory).
    assert shared.decide(3, robots, {"r1"})[0] == [r1] and shared.decider.last_step == 4


def test_a_step_is_decided_once_and_moves_are_for_the_next_step(model):
    d = decider(model)
    first, warnings = d.decide(3, ROBOTS, {"r1"})
    assert [(x.robot_id, x.step) for x in first] == [("r1", 4)] and warnings == []
    assert d.decide(3, ROBOTS, {"r1"}) == ([], [])


def test_goal_change_and_leaving_reset_memory(model):
    d, fresh = decider(model), decider(model)
    d.decide(0, ROBOTS)
    d.decide(1, ROBOTS)
    moved = [RobotView(r.robot_id, r.cell, (r.goal[0], 10)) if r.robot_id == "r2" else r for r in ROBOTS]
    (after,), _ = d.decide(2, moved, {"r2"})
    (new,), _ = fresh.decide(2, moved, {"r2"})
    np.testing.assert_allclose(after.probabilities, new.probabilities, atol=1e-6)
    assert set(d._goals) == {"r2"}  # the others left this node's robots: forgotten
    # Step count going back (a restarted sim): everyone starts afresh.
    (again,), warnings = d.decide(2 - 2, moved, {"r2"})
    (new0,), _ = decider(model).decide(0, moved, {"r2"})
    np.testing.assert_allclose(again.probabilities, new0.probabilities, atol=1e-6)
    assert "went back" in warnings[0]


def test_malformed_entries_are_left_out_with_a_warning(model):
    d = decider(model)
    robots = ROBOTS[:2] + [
        RobotView("far", (40, 2), (1, 1)),
        RobotView("r0", (5, 5), (6, 6)),
        RobotView("lost", (1, 1), (-1, 3)),
    ]
    decisions, warnings = d.decide(0, robots)
    assert [x.robot_id for x in decisions] == ["r0", "r1"]
    assert warnings == [
        "robot 'far': cell (40, 2) is outside the 12x12 map; left out",
        "robot 'r0': listed twice in the fleet state; the second entry left out",
        "robot 'lost': goal (-1, 3) is outside the 12x12 map; left out",
    ]


def test_run_fleet_is_the_scene_without_ros(model):
    sim = FleetSim(GRID, seed=2)
    sim.add_robot("a", (0, 0), (0, 0))
    summary = run_fleet(decider(model), sim, max_steps=5)
    assert summary["solved"] and summary["steps"] == 0
    sim = FleetSim(GRID, seed=2)
    sim.add_robot("a", (0, 0), (11, 11))
    assert run_fleet(decider(model), sim, max_steps=5)["steps"] == 5
