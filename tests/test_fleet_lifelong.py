"""FleetSim's lifelong mode: POGEMA's counting rule, next goals, goal queues; ROS-free."""

import json

import numpy as np
import pytest

from primal.errors import InputError
from primal.eventlog import replay
from primal.fleet import FleetSim
from primal.fleet_resume import fleet_at_end
from primal.grid import DELTAS, EAST, NUM_ACTIONS, STAY, WEST
from primal.guidance import GUIDANCES, CongestionGuidance
from primal.lifelong.run import count_arrivals, follow_goals, run_lifelong
from primal.lifelong.tasks import DrawnGoals, GoalSequences
from primal.planners.astar import distance_cache
from primal.shield import StepShield

CORRIDOR = np.zeros((1, 5), dtype=bool)  # 5 cells, (0, 0) .. (4, 0)


def lifelong(goals, cells=((0, 0),), steps=20, grid=CORRIDOR, resolution="random_order"):
    sim = FleetSim(grid, seed=0, step_resolution=resolution)
    for i, cell in enumerate(cells):
        sim.add_robot(f"robot_{i}", cell, cell if len(cells) == 1 else (4 - i, 0))
    sim.set_lifelong(goals, steps)
    sim.start()
    return sim


def step(sim, **actions):
    for rid in sim.expected():
        sim.submit_move(rid, sim.step + 1, actions.get(rid, STAY))
    return sim.advance()


def test_an_arrival_counts_once_and_the_next_goal_applies_from_the_same_step():
    sim = lifelong(GoalSequences([[(1, 0), (1, 0), (3, 0)]]))
    robot = sim.robots["robot_0"]
    assert robot.goal == (1, 0) and sim.goal_queue("robot_0") == [(1, 0), (3, 0)]
    event = step(sim, robot_0=EAST)
    # The state of step 1 already carries the next goal, here the same cell: it counts again at step 2.
    assert event["arrivals"] == [{"robot_id": "robot_0", "goal": {"x": 1, "y": 0}, "next_goal": {"x": 1, "y": 0}}]
    assert robot.goals_reached == 1 and robot.goal == (1, 0)
    event = step(sim)
    assert [a["robot_id"] for a in event["arrivals"]] == ["robot_0"] and robot.goal == (3, 0)
    assert step(sim, robot_0=EAST)["arrivals"] == []
    step(sim, robot_0=EAST)
    # The sequence ran out: the goal stays the last one, and a robot on it counts every step.
    assert robot.goals_reached == 3 and robot.goal == (3, 0) and sim.goal_queue("robot_0") == []
    step(sim)
    assert robot.goals_reached == 4


def test_step_zero_never_counts():
    sim = lifelong(GoalSequences([[(0, 0), (2, 0)]]))
    assert sim.robots["robot_0"].goals_reached == 0 and sim.summary()["goals_reached"] == 0
    step(sim)
    assert sim.robots["robot_0"].goals_reached == 1 and sim.robots["robot_0"].goal == (2, 0)


def test_the_run_lasts_its_steps_and_the_summary_counts_throughput():
    sim = lifelong(GoalSequences([[(1, 0), (0, 0)]]), steps=3)
    assert not sim.lifelong_done()
    for _ in range(3):
        step(sim, robot_0=EAST if sim.robots["robot_0"].goal[0] > sim.robots["robot_0"].cell[0] else WEST)
    assert sim.lifelong_done()
    summary = sim.summary()
    # Step 1 east onto (1, 0), step 2 west onto (0, 0), step 3 on the exhausted last goal again.
    assert summary["goals_reached"] == 3 and summary["throughput"] == 1.0 and summary["lifelong_steps"] == 3
    assert summary["robots"][0]["goals_reached"] == 3


def test_one_shot_runs_are_unchanged():
    sim = FleetSim(CORRIDOR, seed=0)
    sim.add_robot("a", (0, 0), (1, 0))
    sim.start()
    event = step(sim, a=EAST)
    assert "arrivals" not in event and event["solved"] and not sim.lifelong_done()
    assert {"goals_reached", "throughput", "lifelong_steps"}.isdisjoint(sim.summary())
    with pytest.raises(InputError, match=r"^a: the fleet is not in lifelong mode"):
        sim.append_goals("a", [(2, 0)])


def test_robots_may_share_goals_in_lifelong_mode():
    sim = lifelong(GoalSequences([[(2, 0)], [(2, 0)]]), cells=[(0, 0), (4, 0)])
    assert sim.robots["robot_0"].goal == sim.robots["robot_1"].goal == (2, 0)


def test_appended_goals_follow_the_sequence_and_revive_an_exhausted_one():
    sim = lifelong(GoalSequences([[(1, 0)]]))
    sim.append_goals("robot_0", [(2, 0), {"x": 0, "y": 0}])
    assert sim.goal_queue("robot_0") == [(2, 0), (0, 0)]
    step(sim, robot_0=EAST)
    assert sim.robots["robot_0"].goal == (2, 0)
    assert sim.pop_events()[-2] == {
        "event": "append_goals",
        "step": 0,
        "robot_id": "robot_0",
        "goals": [{"x": 2, "y": 0}, {"x": 0, "y": 0}],
    }


def test_drawn_goals_hand_out_appended_goals_before_drawing_again():
    sim = lifelong(DrawnGoals(CORRIDOR, [(0, 0)], seed=3))
    first = sim.robots["robot_0"].goal
    assert first != (0, 0) and first == DrawnGoals(CORRIDOR, [(0, 0)], seed=3).first_goals()[0]
    sim.append_goals("robot_0", [(0, 0)])
    while sim.robots["robot_0"].goals_reached == 0:
        step(sim, robot_0=EAST)
    assert sim.robots["robot_0"].goal == (0, 0)


def test_a_robot_that_joins_a_lifelong_run_gets_goals_from_the_same_source():
    sim = lifelong(DrawnGoals(CORRIDOR, [(0, 0)], seed=3))
    sim.add_robot("late", (4, 0), (4, 0))
    step(sim)
    assert sim.robots["late"].goals_reached == 1 and sim.robots["late"].goal != (4, 0)  # drawn for it
    sim = lifelong(GoalSequences([[(1, 0)]]))
    sim.add_robot("late", (4, 0), (3, 0))
    sim.append_goals("late", [(2, 0)])
    step(sim)  # it joins with state 1: its first move is for step 2
    step(sim, late=WEST)
    assert sim.robots["late"].goals_reached == 1 and sim.robots["late"].goal == (2, 0)


@pytest.mark.parametrize(
    "robot, goals, message",
    [
        ("nobody", [(1, 0)], r"^robot 'nobody': no such robot"),
        ("robot_0", [], r"^robot_0: expected a non-empty list of goals"),
        ("robot_0", [(2, 0), (9, 0)], r"^robot_0: goal \(9, 0\) is outside the 5x3 map"),
        ("robot_0", [(2, 0), (2, 1)], r"^robot_0: goal \(2, 1\) is an obstacle"),
        ("robot_0", [(2, 2)], r"^robot_0: goal \(2, 2\) is unreachable from cell \(0, 0\)"),
        ("robot_0", [(2, 0), ("x", 0)], r"^robot_0: cell coordinates must be integers"),
    ],
)
def test_a_bad_append_names_the_robot_and_goal_and_changes_nothing(robot, goals, message):
    grid = np.array([[False] * 5, [False, True, True, True, False], [False] * 5])
    grid[1, 0] = grid[1, 4] = True  # rows 0 and 2 are two regions
    sim = lifelong(GoalSequences([[(1, 0), (3, 0)]]), grid=grid)
    sim.pop_events()
    with pytest.raises(InputError, match=message):
        sim.append_goals(robot, goals)
    assert sim.goal_queue("robot_0") == [(3, 0)] and sim.pop_events() == []


def _toward_goals(sim, cache):
    """Every robot's move down its distance map, with that ranking as the shield's distribution."""
    for rid in sim.expected():
        r = sim.robots[rid]
        d = cache.dist(cache.index(r.goal))
        scores = np.zeros(NUM_ACTIONS)
        for a in range(NUM_ACTIONS):
            x, y = r.cell[0] + int(DELTAS[a][0]), r.cell[1] + int(DELTAS[a][1])
            if 0 <= x < sim.grid.shape[1] and 0 <= y < sim.grid.shape[0] and not sim.grid[y, x]:
                scores[a] = 1.0 / (1 + d[cache.index((x, y))])
        sim.submit_move(rid, sim.step + 1, int(scores.argmax()), probabilities=list(scores / scores.sum()))


def _drive_lifelong(grid, starts, goals, steps, guidance="none"):
    """A shielded lifelong run of robots ``robot_<i>`` sending ``_toward_goals``'s asks; the sim and the paths."""
    sim = FleetSim(grid, seed=1, step_resolution="shield", guidance=guidance)
    for i, cell in enumerate(starts):
        sim.add_robot(f"robot_{i}", cell, cell)
    sim.set_lifelong(goals, steps)
    sim.start()
    cache = distance_cache(grid)
    paths = [[c] for c in starts]
    while not sim.lifelong_done():
        _toward_goals(sim, cache)
        sim.advance()
        for path, rid in zip(paths, sim.robot_ids):
            path.append(sim.robots[rid].cell)
    return sim, paths


def test_arrivals_agree_with_the_lifelong_rule_and_the_log_replays(tmp_path):
    grid = np.zeros((6, 6), dtype=bool)
    grid[2, 1:5] = True
    starts = [(0, 0), (5, 5), (0, 5), (5, 0)]
    sim, paths = _drive_lifelong(grid, starts, DrawnGoals(grid, starts, seed=7), 40)
    reached = [sim.robots[rid].goals_reached for rid in sim.robot_ids]
    assert reached == count_arrivals(paths, DrawnGoals(grid, starts, seed=7)) and sum(reached) > 4
    log, summary = tmp_path / "events.jsonl", tmp_path / "summary.json"
    log.write_text("".join(json.dumps(e) + "\n" for e in sim.pop_events()))
    summary.write_text(json.dumps(sim.summary()))
    report = replay(log, summary)
    assert report.ok, report.violations
    assert [r.goal for r in fleet_at_end(log)[1]] == [sim.robots[rid].goal for rid in sim.robot_ids]
    # A log whose arrivals disagree with the cells is caught.
    lines = log.read_text().splitlines()
    k = next(i for i, line in enumerate(lines) if '"arrivals":[{' in line.replace(" ", ""))
    e = json.loads(lines[k])
    e["arrivals"] = []
    lines[k] = json.dumps(e)
    log.write_text("\n".join(lines) + "\n")
    assert any("records arrivals of []" in v for v in replay(log).violations)


def test_a_physical_robot_counts_its_arrival_once_its_move_is_settled(tmp_path):
    sim = FleetSim(CORRIDOR, seed=0)
    sim.add_robot("robot_0", (0, 0), (0, 0), kind="physical")
    sim.add_robot("robot_1", (4, 0), (4, 0))
    sim.set_lifelong(GoalSequences([[(1, 0), (1, 0), (2, 0), (3, 0)], [(4, 0)]]), 10)
    sim.set_confirms_moves("robot_0")
    sim.start()
    robot = sim.robots["robot_0"]

    def arrived(event):
        return [(a["robot_id"], a["goal"]["x"]) for a in event["arrivals"]]

    event = step(sim, robot_0=EAST)
    # The simulated robot counts at once; the physical one's move onto its goal may yet be undone.
    assert arrived(event) == [("robot_1", 4)] and robot.goals_reached == 0
    sim.undo_move("robot_0", "did not arrive")
    assert robot.cell == (0, 0) and robot.goals_reached == 0 and arrived(event) == [("robot_1", 4)]
    sim.release("robot_0")
    event = step(sim, robot_0=EAST)
    sim.confirm_move("robot_0")
    assert arrived(event) == [("robot_1", 4), ("robot_0", 1)] and robot.goal == (1, 0) and robot.goals_reached == 1
    # Undone back onto its goal (the same cell again): that counts, where it stands.
    event = step(sim, robot_0=EAST)
    sim.undo_move("robot_0", "did not arrive")
    assert arrived(event) == [("robot_1", 4), ("robot_0", 1)] and robot.goal == (2, 0) and robot.goals_reached == 2
    sim.release("robot_0")
    # Neither confirmed nor undone before the next step: the move stands and counts in its own step's record.
    event = step(sim, robot_0=EAST)
    assert arrived(step(sim)) == [("robot_1", 4)]
    assert arrived(event) == [("robot_1", 4), ("robot_0", 2)] and robot.goal == (3, 0) and robot.goals_reached == 3
    log, summary = tmp_path / "events.jsonl", tmp_path / "summary.json"
    log.write_text("".join(json.dumps(e) + "\n" for e in sim.pop_events()))
    summary.write_text(json.dumps(sim.summary()))
    report = replay(log, summary)
    assert report.ok, report.violations


class _SameAsks:
    """The core's step planner for the asks ``_toward_goals`` sends the sim: each agent's move down its true
    distance map, with that ranking as its distribution, through a shield of the fleet's seed."""

    def __init__(self, grid, goals, guidance):
        self.shield = StepShield(grid, goals, seed=1, guidance=guidance)
        self.cache = distance_cache(grid)
        self.grid = grid

    def step(self, world):
        scores = np.zeros((world.num_agents, NUM_ACTIONS))
        for i, (cell, goal) in enumerate(zip(world.positions.tolist(), world.goals.tolist())):
            d = self.cache.dist(self.cache.index(tuple(goal)))
            for a in range(NUM_ACTIONS):
                x, y = cell[0] + int(DELTAS[a][0]), cell[1] + int(DELTAS[a][1])
                if 0 <= x < self.grid.shape[1] and 0 <= y < self.grid.shape[0] and not self.grid[y, x]:
                    scores[i, a] = 1.0 / (1 + d[self.cache.index((x, y))])
        return self.shield.resolve(world.positions, scores / scores.sum(axis=1, keepdims=True), scores.argmax(1))

    def after_step(self, world, arrived):
        follow_goals(self.shield, world, arrived)


@pytest.mark.parametrize("guidance", ["none", "congestion"])
def test_the_sims_shield_ranks_by_congestion_guidance_as_the_core_does(guidance):
    # Shelving with one gap in the middle and ways round: traffic through the gap costs more once counted.
    grid = np.zeros((7, 11), dtype=bool)
    grid[2:5, 1:10] = True
    grid[2:5, 5] = False
    starts = [(0, 0), (10, 0), (2, 0), (8, 0), (4, 0), (0, 6), (10, 6), (3, 6), (7, 6), (5, 6)]
    steps = 64
    sim, paths = _drive_lifelong(grid, starts, DrawnGoals(grid, starts, seed=3), steps, guidance=guidance)
    cache = distance_cache(grid)
    assert sim.summary()["guidance"] == guidance
    runs = {
        g: run_lifelong(
            grid,
            starts,
            DrawnGoals(grid, starts, seed=3),
            steps,
            lambda goals, g=g: _SameAsks(grid, goals, CongestionGuidance(cache) if g == "congestion" else None),
        ).paths
        for g in GUIDANCES
    }
    assert [list(map(tuple, p)) for p in runs[guidance]] == paths
    assert runs["none"] != runs["congestion"]  # the guidance changed the run, so the match above says something


def test_the_congestion_count_outlives_robots_joining_and_starts_afresh_on_a_new_map():
    grid = np.zeros((4, 6), dtype=bool)
    sim = FleetSim(grid, seed=0, step_resolution="shield", guidance="congestion")
    sim.add_robot("robot_0", (0, 0), (0, 0))
    sim.set_lifelong(GoalSequences([[(5, 0), (0, 0)] * 4]), 40)
    sim.start()
    for _ in range(3):
        step(sim, robot_0=EAST)
    count = sim._shield.guidance
    assert count is not None and count.steps == 3
    sim.add_robot("robot_1", (5, 3), (0, 3))
    step(sim)
    assert sim._shield.guidance is count and count.steps == 4
    sim.set_map(grid.copy())  # the same map: nothing changes
    step(sim)
    assert sim._shield.guidance is count
    other = grid.copy()
    other[2, 2] = True
    sim.set_map(other)
    step(sim)
    assert sim._shield.guidance is not count and sim._shield.guidance.steps == 1


def test_an_unknown_guidance_is_refused():
    with pytest.raises(ValueError, match="guidance 'traffic' is not one of"):
        FleetSim(CORRIDOR, step_resolution="shield", guidance="traffic")
