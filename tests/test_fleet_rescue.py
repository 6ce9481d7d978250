"""The fleet's rescue planner without ROS: FleetRescuer driving a FleetSim as the nodes do."""

import json

import numpy as np
import pytest

from primal.errors import InputError
from primal.fleet import RESCUE, FleetSim, RobotKind, RobotStatus, RobotView
from primal.fleet_rescue import FleetRescuer
from primal.grid import EAST, STAY

# A 6x4 room; a column wall at x=2 with a gap at y=0.
GRID = np.zeros((4, 6), dtype=bool)
GRID[1:, 2] = True
ROBOTS = [("a", (0, 3), (5, 3)), ("b", (5, 0), (0, 0)), ("c", (1, 0), (3, 0)), ("d", (3, 1), (3, 1))]


def infos(sim):
    """The fleet state as the rescue planner node reads it (primal_ros.interface.robot_views)."""
    return [RobotView(r.robot_id, r.cell, r.goal, r.kind, r.status, r.planner) for r in sim.state()]


def run(sim, rescuer, policy, max_steps=200):
    """The scene's loop: after each state the rescuer speaks first (its claim reaches the sim before the
    step), then the planners move the robots not under rescue with ``policy``."""
    sim.start()
    claims, sources = [], []
    while sim.step < max_steps and not sim.solved():
        state = {r.robot_id: r for r in sim.state()}
        out = rescuer.on_state(sim.step, infos(sim))
        if out.claim is not None:
            claims.append(out.claim)
            sim.set_rescue(
                out.claim.robot_ids, out.claim.step, out.claim.reason, out.claim.planned_steps, out.claim.runtime_s
            )
        for rid, r in state.items():
            if r.planner == RESCUE:
                if rid in out.moves:
                    sim.submit_move(rid, sim.step + 1, out.moves[rid], RESCUE)
            elif r.kind != RobotKind.PHYSICAL:
                sim.submit_move(rid, sim.step + 1, policy(r), "primal")
        event = sim.advance()
        sources.append(event)
        assert not any(rec["failed"] for rec in event["robots"] if state[rec["robot_id"]].planner == RESCUE)
    return claims, sources


def fleet(robots=ROBOTS, seed=0):
    sim = FleetSim(GRID, seed=seed)
    for rid, cell, goal in robots:
        sim.add_robot(rid, cell, goal)
    return sim


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_stalled_fleet_is_rescued_to_its_goals_in_waves_that_never_fail(seed):
    sim = fleet(seed=seed)
    rescuer = FleetRescuer(GRID, stall_steps=3, seed=seed)
    claims, _ = run(sim, rescuer, lambda r: STAY)
    assert sim.solved()
    first = claims[0]
    # Nobody progresses for 3 steps after state 0; every robot is planned, d (on its goal) included.
    assert (first.step, first.reason, set(first.robot_ids)) == (3, "stall", {"a", "b", "c", "d"})
    summary = sim.summary()
    assert summary["rescues"][0] == {
        "step": 3,
        "robots": list(first.robot_ids),
        "reason": "stall",
        "planned_steps": first.planned_steps,
        "runtime_s": first.runtime_s,
    }
    assert summary["failed_moves"] == 0 and summary["rejected_moves"] == 0
    # Steps 1-4 (the claim takes effect with step 4) were the policy's, every later one the rescue's.
    assert 0 < summary["policy_step_share"] < 0.5
    assert {r["planner"] for r in summary["robots"]} == {RESCUE}
    assert all(r.status == RobotStatus.RESCUE for r in sim.robots.values())


def test_no_stall_no_rescue_and_the_share_stays_one():
    sim = fleet([("a", (0, 0), (1, 0)), ("b", (3, 0), (5, 0))])
    rescuer = FleetRescuer(GRID, stall_steps=3)
    claims, _ = run(sim, rescuer, lambda r: EAST if r.cell != r.goal else STAY)
    assert sim.solved() and claims == []
    assert sim.summary()["rescues"] == [] and sim.summary()["policy_step_share"] == 1.0


def test_the_step_cap_triggers_a_rescue_before_any_stall():
    sim = fleet()
    rescuer = FleetRescuer(GRID, stall_steps=100, max_steps=40, cap_margin=38)
    claims, _ = run(sim, rescuer, lambda r: STAY)
    assert sim.solved() and claims[0].step == 2 and claims[0].reason == "step_cap"


def test_physical_robots_are_obstacles_and_a_drift_is_replanned():
    sim = FleetSim(GRID, seed=0)
    for rid, cell, goal in ROBOTS[:3]:
        sim.add_robot(rid, cell, goal)
    sim.add_robot("p", (4, 2), (4, 2), RobotKind.PHYSICAL)
    rescuer = FleetRescuer(GRID, stall_steps=2)
    claims, _ = run(sim, rescuer, lambda r: STAY)
    assert sim.solved() and "p" not in claims[0].robot_ids

    # Drift: a robot is not where the plan has it (here: moved by hand), so the rescue plans again.
    sim = fleet(seed=3)
    rescuer = FleetRescuer(GRID, stall_steps=1)
    sim.start()
    assert rescuer.on_state(sim.step, infos(sim)).claim is None
    sim.advance()
    out = rescuer.on_state(sim.step, infos(sim))
    sim.set_rescue(out.claim.robot_ids, out.claim.step, out.claim.reason)
    sim.advance()
    i = sim.robot_ids.index("a")
    planned = rescuer.plan[rescuer.claimed.index("a")][:2]
    off = next(c for c in ((0, 2), (1, 3), (1, 2)) if c not in planned and c not in {r.cell for r in sim.state()})
    sim.world.positions[i] = off
    sim.robots["a"].cell = off
    out = rescuer.on_state(sim.step, infos(sim))
    assert out.claim is not None and out.claim.reason == "replan" and out.moves


def test_the_sim_accepts_one_commander_per_robot():
    sim = fleet()
    sim.start()
    with pytest.raises(InputError, match="not under rescue"):
        sim.submit_move("a", 1, EAST, RESCUE)
    sim.set_rescue(["a"], 0, "stall")
    sim.submit_move("a", 1, EAST, "primal")  # the claim counts from the next step on
    sim.advance()
    assert sim.robots["a"].planner == RESCUE
    with pytest.raises(InputError, match="under rescue"):
        sim.submit_move("a", 2, EAST, "primal")
    sim.submit_move("a", 2, EAST, RESCUE)
    sim.set_rescue([], 1, "done")
    sim.advance()
    assert sim.robots["a"].planner == "none" and sim.robots["a"].status != RobotStatus.RESCUE
    with pytest.raises(InputError, match="no such robot"):
        sim.set_rescue(["ghost"], 2, "stall")


def test_the_rerun_view_has_a_line_per_rescue(tmp_path):
    from primal_sim.rerun_log import FleetRecorder
    from test_fleet_viz import read

    with FleetRecorder(tmp_path / "r.rrd") as rec:
        rec.log_rescue(3, ["a", "b"], "stall", 7, 0.004)
        rec.log_rescue(12, [], "done")
    lines = read(tmp_path / "r.rrd", "/fleet/rescue")
    assert lines["step"] == [3, 12]
    assert lines["TextLog:text"][0] == ["rescue (stall) at step 3: 7 planned steps in 0.004 s for 2 robots: a, b"]
    assert "handed back" in lines["TextLog:text"][1][0]
    assert read(tmp_path / "r.rrd", "/metrics/under_rescue")["Scalars:scalars"] == [[2.0], [0.0]]


def test_nothing_to_plan_is_no_claim_and_a_failed_plan_waits_before_trying_again():
    # b, physical, sits on a's goal: no plan; and c, movable, is on its goal already.
    sim = FleetSim(GRID, seed=0)
    sim.add_robot("a", (0, 3), (5, 3))
    sim.add_robot("b", (5, 3), (5, 2), RobotKind.PHYSICAL)
    rescuer = FleetRescuer(GRID, stall_steps=2, max_steps=10, cap_margin=6)
    outs = [rescuer.on_state(step, infos(sim)) for step in range(10)]
    assert [i for i, o in enumerate(outs) if o.failed] == [2, 4, 6, 8]  # every stall_steps, the cap included
    assert all(o.claim is None and not o.moves for o in outs)

    sim = FleetSim(GRID, seed=0)
    sim.add_robot("c", (0, 0), (0, 0))
    sim.add_robot("p", (5, 0), (4, 0), RobotKind.PHYSICAL)
    rescuer = FleetRescuer(GRID, stall_steps=1)
    outs = [rescuer.on_state(step, infos(sim)) for step in range(3)]
    assert outs[1].failed.startswith("every movable robot") and all(o.claim is None for o in outs)


def test_a_silent_rescue_planner_s_robots_go_back_to_their_planners():
    sim = fleet()
    rescuer = FleetRescuer(GRID, stall_steps=1)
    sim.start()
    assert sim.hand_back_rescue("timeout") == []  # nobody under rescue: nothing to hand back, no event
    assert rescuer.on_state(sim.step, infos(sim)).claim is None
    sim.advance()
    out = rescuer.on_state(sim.step, infos(sim))
    sim.set_rescue(out.claim.robot_ids, out.claim.step, out.claim.reason)
    sim.advance()
    out = rescuer.on_state(sim.step, infos(sim))  # the claim is in effect: the rescue's first moves
    for rid, action in out.moves.items():
        sim.submit_move(rid, sim.step + 1, action, RESCUE)
    sim.advance()
    sim.pop_events()
    # Then the rescue planner says nothing (died): the sim takes its robots back, by the path of an empty claim.
    assert sim.hand_back_rescue("timeout", silent_s=2.5) == ["a", "b", "c", "d"]
    assert sim.pop_events() == [
        {
            "event": "rescue",
            "fleet_step": 3,
            "step": 3,
            "robots": [],
            "reason": "timeout",
            "planned_steps": 0,
            "runtime_s": 0.0,
            "handed_back": ["a", "b", "c", "d"],
            "silent_s": 2.5,
        }
    ]
    with pytest.raises(InputError, match="under rescue"):
        sim.submit_move("a", 4, STAY, "primal")  # applied with the next resolved step, as any claim
    sim.advance()
    assert all(r.planner == "none" and r.status != RobotStatus.RESCUE for r in sim.robots.values())
    sim.submit_move("a", 5, STAY, "primal")
    with pytest.raises(InputError, match="not under rescue"):
        sim.submit_move("b", 5, STAY, RESCUE)
    sim.advance()
    assert sim.robots["a"].planner == "primal"
    summary = sim.summary()
    assert summary["rescue_timeouts"] == 1 and [r["reason"] for r in summary["rescues"]] == ["stall"]

    # The rescue planner comes back: its plan is void, and it rescues again at the next stall.
    out = rescuer.on_state(sim.step, infos(sim))
    assert out.claim is None and not out.moves and not rescuer.active and "plan dropped" in out.failed
    claims, _ = run(sim, rescuer, lambda r: STAY)
    assert sim.solved() and (claims[0].step, claims[0].reason) == (6, "stall")


def test_a_lost_claim_is_planned_and_claimed_again():
    from primal.fleet_rescue import CLAIM_RETRY_STATES

    sim = fleet()
    rescuer = FleetRescuer(GRID, stall_steps=1)
    sim.start()
    rescuer.on_state(sim.step, infos(sim))
    sim.advance()
    first = rescuer.on_state(sim.step, infos(sim)).claim
    assert first is not None and first.reason == "stall"
    # The sim never hears of it: the robots stay with their planners (which keep them still here).
    for _ in range(CLAIM_RETRY_STATES - 1):
        sim.advance()
        out = rescuer.on_state(sim.step, infos(sim))
        assert out.claim is None and not out.moves
    sim.advance()
    again = rescuer.on_state(sim.step, infos(sim)).claim
    assert (
        again is not None
        and again.step == first.step + CLAIM_RETRY_STATES
        and set(again.robot_ids) == set(first.robot_ids)
    )
    # This one arrives, and the rescue runs to the goals as usual.
    sim.set_rescue(again.robot_ids, again.step, again.reason, again.planned_steps, again.runtime_s)
    run(sim, rescuer, lambda r: STAY)
    assert sim.solved() and [r["reason"] for r in sim.summary()["rescues"]] == ["replan"]


def test_a_lifelong_rescue_plans_shared_goals_replans_arrivals_and_hands_back_in_time(tmp_path):
    from primal.eventlog import replay
    from primal.lifelong.tasks import GoalSequences

    # b and c share a goal, d's is under the physical robot p: LaCAM gets them distinct and free.
    sim = FleetSim(GRID, seed=0)
    for rid, cell in [("a", (0, 3)), ("b", (5, 0)), ("c", (4, 2)), ("d", (3, 1)), ("p", (5, 3))]:
        sim.add_robot(rid, cell, cell, RobotKind.PHYSICAL if rid == "p" else RobotKind.SIMULATED)
    sim.set_lifelong(GoalSequences([[(1, 3), (0, 3)], [(3, 3)], [(3, 3)], [(5, 3)], [(5, 3)]]), 40)
    rescuer = FleetRescuer(GRID, stall_steps=6, max_steps=40, lifelong=True)
    claims, events = run(sim, rescuer, lambda r: STAY, max_steps=40)
    rescues = [c for c in claims if c.reason == "stall"]
    assert len(rescues) >= 2 and all("p" not in c.robot_ids for c in claims)
    # a arrives one planned step in: its next goal is planned afresh, the same robots still under rescue.
    assert claims[1].reason == "replan" and claims[1].robot_ids == rescues[0].robot_ids
    ends = [c.step for c in claims if not c.robot_ids]
    # A rescue moves its robots for at most stall_steps // 2 = 3 steps after its claim applies (less if its plan
    # ends), then hands back, and they stay for the step the hand-back applies with; no step cap.
    lengths = [end - start.step - 1 for start, end in zip(rescues, ends)]
    assert lengths[0] == 3 and max(lengths) == 3 and len(ends) == len(rescues)
    assert sum(any(r["source"] == RESCUE for r in e["robots"]) for e in events) == sum(lengths) + len(rescues)
    assert sim.summary()["missing_moves"] == sum(r.kind == RobotKind.PHYSICAL for r in sim.robots.values()) * 40
    assert sim.robots["a"].goals_reached >= 2 and sim.summary()["failed_moves"] == 0
    log, summary = tmp_path / "events.jsonl", tmp_path / "summary.json"
    log.write_text("".join(json.dumps(e) + "\n" for e in sim.pop_events()))
    summary.write_text(json.dumps(sim.summary()))
    report = replay(log, summary)
    assert report.ok, report.violations
