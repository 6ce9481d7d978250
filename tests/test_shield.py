"""The collision shield: a conflict-free joint move from any distributions, executable one move at a time."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from primal.grid import DELTAS, EAST, NORTH, SOUTH, STAY, WEST
from primal.guidance import CongestionGuidance
from primal.planners.astar import distance_cache
from primal.plans import validate_plan
from primal.shield import StepShield, pibt_rollout
from primal.world import GridWorld


def _free_cells(grid):
    ys, xs = np.nonzero(~grid)
    return list(zip(xs.tolist(), ys.tolist()))


@st.composite
def team_and_distributions(draw):
    h, w = draw(st.integers(3, 7)), draw(st.integers(3, 7))
    grid = np.array(draw(st.lists(st.booleans(), min_size=h * w, max_size=h * w)), dtype=bool).reshape(h, w)
    free = _free_cells(grid)
    if len(free) < 2:
        grid[:] = False
        free = _free_cells(grid)
    n = draw(st.integers(1, min(len(free), 12)))
    picks = draw(st.permutations(range(len(free))))
    starts = [free[k] for k in picks[:n]]
    goals = [free[k] for k in draw(st.permutations(range(len(free))))[:n]]
    special = st.sampled_from([0.0, np.nan, np.inf, -1.0, 1.0, 0.5])
    value = st.one_of(st.floats(0, 1), special)
    probs = np.array(draw(st.lists(value, min_size=5 * n, max_size=5 * n)), dtype=np.float64).reshape(n, 5)
    if draw(st.booleans()):  # every agent prefers the same move
        probs[:] = 0.0
        probs[:, draw(st.integers(0, 4))] = 1.0
    fixed = draw(st.lists(st.integers(0, n - 1), max_size=n, unique=True))
    patience = draw(st.sampled_from([0, 1, 8, 1000]))
    crowded = draw(st.lists(st.sampled_from(free), max_size=3 * n)) if draw(st.booleans()) else None
    return grid, starts, goals, probs, fixed, patience, crowded


@pytest.mark.slow
@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(team_and_distributions())
def test_the_joint_move_is_conflict_free_and_executes_in_the_world_whatever_the_distributions(case):
    grid, starts, goals, probs, fixed, patience, crowded = case
    guidance = None
    if crowded is not None:  # ranking by congestion-weighted distances
        guidance = CongestionGuidance(distance_cache(grid), refresh=1)
        guidance.observe(crowded)
    shield = StepShield(grid, goals, seed=3, patience=patience, guidance=guidance)
    world = GridWorld(grid, starts, goals)
    before = world.positions.copy()
    actions, order = shield.resolve(world.positions, probs, fixed=fixed)
    after = before + DELTAS[actions]
    h, w = grid.shape
    assert ((after[:, 0] >= 0) & (after[:, 0] < w) & (after[:, 1] >= 0) & (after[:, 1] < h)).all()
    assert not grid[after[:, 1], after[:, 0]].any(), "an agent moved onto an obstacle"
    assert len({tuple(c) for c in after.tolist()}) == len(after), "two agents on one cell"
    assert all(actions[i] == STAY for i in fixed), "a fixed agent moved"
    # no swaps, and (PRIMAL's world) an order in which every move succeeds
    validate_plan(
        grid,
        [tuple(c) for c in before.tolist()],
        [tuple(c) for c in after.tolist()],
        [[tuple(b), tuple(a)] for b, a in zip(before.tolist(), after.tolist())],
    )
    result = world.step(actions, order=order)
    assert not result.failed.any()
    assert (world.positions == after).all()


def test_one_hot_distributions_toward_the_goals_without_conflicts_execute_exactly_what_was_asked():
    grid = np.zeros((5, 5), dtype=bool)
    starts, goals = [(0, 0), (4, 4), (2, 2)], [(4, 0), (0, 4), (2, 4)]
    asked = np.array([EAST, WEST, NORTH])
    probs = np.eye(5)[asked]
    for patience in (1, 8):
        actions, _ = StepShield(grid, goals, patience=patience).resolve(starts, probs)
        assert actions.tolist() == asked.tolist()


def test_an_agent_asking_for_an_occupied_cell_gets_it_when_its_holder_makes_room():
    # A corridor: agent 0 wants EAST into agent 1's cell; agent 1 wants EAST too (following is legal).
    grid = np.zeros((1, 4), dtype=bool)
    starts, goals = [(0, 0), (1, 0)], [(2, 0), (3, 0)]
    actions, order = StepShield(grid, goals).resolve(starts, np.eye(5)[[EAST, EAST]])
    assert actions.tolist() == [EAST, EAST]
    assert order == [1, 0]  # the leader moves first


def test_an_agent_off_its_goal_for_its_patience_drops_the_policys_order_for_pibts():
    # Both NORTH and EAST bring agent 0 closer; its policy prefers EAST, where agent 1 stands on its goal.
    # Within its patience it takes EAST and pushes agent 1 off; after it, PIBT's tie-break: the free cell.
    grid = np.zeros((3, 3), dtype=bool)
    probs = np.array([[0.05, 0.05, 0.9, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0, 0.0]])
    for waited, expected in ((2, EAST), (3, NORTH)):
        shield = StepShield(grid, [(2, 2), (1, 0)], patience=3, waited=[waited, 0])
        actions, _ = shield.resolve([(0, 0), (1, 0)], probs)
        assert actions[0] == expected


def test_bad_team_sizes_are_refused():
    grid = np.zeros((3, 3), dtype=bool)
    shield = StepShield(grid, [(0, 0), (1, 1)])
    with pytest.raises(ValueError, match="2 goals|team of 2"):
        shield.resolve([(0, 0)], None)
    with pytest.raises(ValueError, match="patience"):
        StepShield(grid, [(0, 0)], patience=-1)


def test_plain_pibt_rolled_out_in_the_world_solves_a_crowded_room():
    rng = np.random.default_rng(0)
    grid = rng.random((12, 12)) < 0.15
    free = _free_cells(grid)
    picks = rng.permutation(len(free))
    starts, goals = [free[k] for k in picks[:30]], [free[k] for k in picks[30:60]]
    solved, steps, paths = pibt_rollout(grid, starts, goals, 256)
    assert solved
    validate_plan(grid, starts, goals, paths)


def test_the_policy_chooses_among_the_cells_closer_to_the_goal_and_waits_only_where_they_are_taken():
    grid = np.zeros((3, 3), dtype=bool)
    goals = [(2, 2)]
    # From (0, 0) both NORTH and EAST get closer: the likelier of the two, however sure a wait or detour is.
    for probs, expected in (([0.05, 0.1, 0.15, 0.0, 0.7], EAST), ([0.8, 0.12, 0.08, 0.0, 0.0], NORTH)):
        actions, _ = StepShield(grid, goals).resolve([(0, 0)], np.array([probs]), [WEST])
        assert actions.tolist() == [expected]
    # Its one closer cell held by a robot that stays: it waits, however sure of a detour.
    goals = [(1, 2), (1, 1)]
    for probs in ([0.6, 0.0, 0.2, 0.0, 0.2], [0.1, 0.0, 0.1, 0.0, 0.8]):
        actions, _ = StepShield(grid, goals).resolve([(1, 0), (1, 1)], np.array([probs] * 2), fixed=[1])
        assert actions[0] == STAY


def test_an_agent_on_its_goal_stays_unless_pushed_or_it_sent_a_bare_move():
    grid = np.zeros((1, 4), dtype=bool)
    drifting = np.array([[0.3, 0.0, 0.35, 0.0, 0.35]])  # on its goal, drawn EAST by a sample
    actions, _ = StepShield(grid, [(1, 0)]).resolve([(1, 0)], drifting, [EAST])
    assert actions.tolist() == [STAY]
    actions, _ = StepShield(grid, [(1, 0)]).resolve([(1, 0)], np.eye(5)[[EAST]], [EAST])
    assert actions.tolist() == [STAY]  # however sure its policy is
    actions, _ = StepShield(grid, [(1, 0)]).resolve([(1, 0)], np.full((1, 5), np.nan), [EAST])
    assert actions.tolist() == [EAST]  # a robot's own decision
    # pushed: agent 1 must pass agent 0's goal in a corridor with a side pocket at (1, 1); agent 0, whose
    # policy keeps saying STAY, makes room and comes back
    grid = np.array([[False, False, False], [True, False, True]])
    shield = StepShield(grid, [(1, 0), (0, 0)], seed=1)
    world = GridWorld(grid, [(1, 0), (2, 0)], [(1, 0), (0, 0)])
    stay_put = np.eye(5)[[STAY, WEST]] * 0.5 + 0.1
    for _ in range(16):
        if world.all_on_goal():
            break
        actions, order = shield.resolve(world.positions, stay_put, [STAY, WEST])
        world.step(actions, order=order)
        shield.advance(world.positions)
    assert world.all_on_goal()


def test_an_agent_next_to_its_goal_steps_onto_it_whatever_its_policy_says():
    # Trained where a move straight back was invalid, the policy tends to wait when its new goal is the
    # cell it just left; the shield moves it there, as PIBT would.
    grid = np.zeros((1, 4), dtype=bool)
    actions, _ = StepShield(grid, [(2, 0)]).resolve([(1, 0)], np.eye(5)[[STAY]], [STAY])
    assert actions.tolist() == [EAST]


def _top_agent_arrival(monkeypatch, memory: int) -> int | None:
    # Three agents in a 3x6 room where, without a memory of back-offs, the swap technique sends the agent of
    # highest priority back from the same cell every other step and it never reaches its goal.
    monkeypatch.setattr("primal.shield.SWAP_MEMORY", memory)
    grid = np.array([[c == "@" for c in row] for row in ("...", ".@.", "..@", "...", "@..", "@@.")])
    starts, goals = [(1, 2), (0, 3), (1, 4)], [(0, 1), (2, 1), (1, 0)]
    shield = StepShield(grid, goals, patience=0, waited=[100, 90, 80])
    world = GridWorld(grid, starts, goals)
    for t in range(64):
        if world.on_goal()[0]:
            return t
        actions, order = shield.resolve(world.positions, None)
        world.step(actions, order=order)
        shield.advance(world.positions)
    return None


def test_an_agent_that_backed_away_by_the_swap_technique_does_not_back_away_again_from_that_cell(monkeypatch):
    assert _top_agent_arrival(monkeypatch, -1) is None  # the livelock the memory breaks
    assert _top_agent_arrival(monkeypatch, 4) is not None


def test_imagined_steps_leave_the_shields_memory_as_it_was():
    grid = np.zeros((1, 5), dtype=bool)
    shield = StepShield(grid, [(4, 0)])
    shield.advance([(0, 0)])
    memory = shield.memory()
    shield.resolve([(0, 0)], None)
    shield.advance([(1, 0)])
    shield.recall(memory)
    assert shield.waited.tolist() == [1] and shield.steps == 1 and shield.backed == {}


def test_a_pushed_agent_makes_way_off_the_pushers_route_rather_than_onto_its_goal():
    # A T: agent 1 rests on its goal (1, 1); agent 0, of higher priority, comes from (0, 1) for (2, 1).
    # Stepping aside to (1, 0) or on to (2, 1) are as far from agent 1's goal; (2, 1) is where agent 0 would
    # push it off again, so it steps aside, whatever the seed.
    grid = np.array([[True, False, True], [False, False, False]])
    for seed in range(8):
        shield = StepShield(grid, [(2, 1), (1, 1)], seed=seed, patience=0, waited=[10, 0])
        actions, _ = shield.resolve([(0, 1), (1, 1)], None)
        assert actions.tolist() == [EAST, SOUTH]


def test_a_bare_move_next_to_the_goal_is_still_executed_as_asked():
    grid = np.zeros((1, 4), dtype=bool)
    no_distribution = np.full((1, 5), np.nan)
    actions, _ = StepShield(grid, [(2, 0)]).resolve([(1, 0)], no_distribution, [WEST])
    assert actions.tolist() == [WEST]
