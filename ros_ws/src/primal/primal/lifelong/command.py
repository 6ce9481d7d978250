"""``primal lifelong``: run a team for a fixed number of steps, each agent handed its next goal on arrival.

    primal lifelong --map FILE.map (--tasks TASKS.json | --agents N) [--steps T]
                    --planner {primal,primal+shield,primal+shield+rescue,pibt,lacam,lns}
                    [--time-limit-per-step S] [--window W] [--shield-patience STEPS]
                    [--guidance {none,congestion}] [--model PATH] [--seed K] [--no-progress] --out RUN.json

Goals come from the task file, or are drawn (``--agents N``: N starts and every goal drawn with ``--seed``).
RUN.json holds ``planner``, ``steps``, ``throughput`` (goals reached by the team per step),
``goals_reached`` (per agent), ``paths`` (one list of ``[x, y]`` per agent in MovingAI coordinates,
timestep 0 the start, ``steps + 1`` long), ``runtime_s``, ``setup_s`` (the first goals' distance tables
and the planner, before step 1), ``step_time_ms`` (``median``, ``p95``, ``max``) and
``steps_over_time_limit``; with the rescue, ``policy_step_share`` (the share of agent-steps that made the
policy's move) and ``repairs``.
The paths pass the plan validator's move rules before they are written; the exit status is 0 whenever the
planner ran.

``lacam`` and ``lns`` are the centralized references (RHCR's rolling horizon): LaCAM plans the current
goals from the current cells, or windowed MAPF-LNS plans the team's next steps (PIBT's plan, improved by
large neighbourhood search, WPPL's scheme), and the plan is followed for ``--window`` steps (16 and 4);
``--time-limit-per-step`` bounds each LaCAM call (a step it cannot plan in time goes to plain PIBT) and
half of it goes to each LNS plan.  ``primal+shield+rescue`` is the policy repaired by the LNS: every
window the policy imagines the next steps through its shield and the LNS improves them
(:mod:`primal.lifelong.policy`).

``--guidance congestion`` makes the shield of ``pibt``, ``primal+shield`` and ``primal+shield+rescue`` rank
by distances weighted by the traffic so far (:mod:`primal.guidance`), and the PIBT of the LNS's first plans
(``lns``, the rescue) too; ``none`` ranks by true distance.  The default is ``congestion``, but ``none`` for
``pibt``, the plain heuristic baseline.
"""

from __future__ import annotations

import argparse
import json
import os

import numpy as np

from ..errors import InputError
from ..files import write_atomic
from ..grid import world_to_movingai
from ..guidance import CongestionGuidance
from ..movingai import read_map
from ..planners.astar import distance_cache
from ..plans import validate_moves
from ..solve import add_shield_patience
from .run import DEFAULT_WINDOWS, WINDOW_SEARCHES, LifelongResult, ShieldPlanner, WindowPlanner, run_lifelong
from .tasks import DEFAULT_DRAWN_STEPS, DrawnGoals, GoalSequences, read_tasks

PLANNERS = ("primal", "primal+shield", "primal+shield+rescue", "pibt", "lacam", "lns")
GUIDANCE = ("none", "congestion")
GUIDED_PLANNERS = ("primal+shield", "primal+shield+rescue", "pibt", "lns")  # the planners --guidance applies to
DEFAULT_STEP_TIME_LIMIT_S = 1.0


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--map", required=True, help="MovingAI .map file")
    source = p.add_mutually_exclusive_group(required=True)
    source.add_argument("--tasks", help="task file (TASKS.json): each agent's start and sequence of goals")
    source.add_argument("--agents", type=int, help="team size, starts and goals drawn with --seed")
    p.add_argument(
        "--steps", type=int, help=f"steps to run (default: the task file's max_steps; {DEFAULT_DRAWN_STEPS} drawn)"
    )
    p.add_argument("--planner", required=True, choices=PLANNERS)
    p.add_argument(
        "--time-limit-per-step",
        type=float,
        default=DEFAULT_STEP_TIME_LIMIT_S,
        metavar="S",
        help=f"seconds a step may take: bounds each LaCAM call; steps past it are counted "
        f"(default {DEFAULT_STEP_TIME_LIMIT_S:g})",
    )
    p.add_argument(
        "--window",
        type=int,
        metavar="W",
        help="lacam, lns and the rescue: steps of each plan followed before replanning (default "
        f"{DEFAULT_WINDOWS['lacam']} for lacam, {DEFAULT_WINDOWS['lns']} for lns and the rescue)",
    )
    add_shield_patience(p)
    p.add_argument(
        "--guidance",
        choices=GUIDANCE,
        help="the shield planners and lns: rank by true distance (none) or by distances weighted by the traffic "
        "so far (congestion; default congestion, none for pibt: plain PIBT is the baseline)",
    )
    p.add_argument("--model", help="model file of the learned policy (default: the shipped model)")
    p.add_argument("--seed", type=int, default=0, help="seed of drawn starts and goals, the policy and the world")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--out", required=True, help="RUN.json to write")


def _check_args(args) -> None:
    for name, value, low in (
        ("--agents", args.agents, 1),
        ("--steps", args.steps, 1),
        ("--window", args.window, 1),
        ("--shield-patience", args.shield_patience, 0),
    ):
        if value is not None and value < low:
            raise InputError(name, f"must be at least {low}, got {value}")
    if not args.time_limit_per_step > 0:
        raise InputError("--time-limit-per-step", f"must be positive, got {args.time_limit_per_step:g}")
    out_dir = os.path.dirname(os.path.abspath(args.out))
    if not os.path.isdir(out_dir):
        raise InputError("--out", f"directory {out_dir} does not exist")


def drawn_starts(grid: np.ndarray, agents: int, seed: int) -> list[tuple[int, int]]:
    """``agents`` distinct free cells, each with a free neighbour (so that a goal can be drawn), seeded."""
    cache = distance_cache(grid)
    candidates = [v for v in range(cache.size) if cache.free[v] and cache.nbrs[v]]
    if agents > len(candidates):
        raise InputError("--agents", f"{agents} agents do not fit on the map's {len(candidates)} usable cells")
    picked = np.random.default_rng([int(seed), 1 << 20]).choice(len(candidates), agents, replace=False)
    return [cache.cell(candidates[int(k)]) for k in picked]


def guidance_name(args) -> str:
    """The guidance the run's shield ranks by (see the module text)."""
    return args.guidance or ("none" if args.planner == "pibt" else "congestion")


def _guidance(args, grid) -> CongestionGuidance | None:
    return CongestionGuidance(distance_cache(grid)) if guidance_name(args) == "congestion" else None


def _planner_factory(args, grid):
    if args.planner == "pibt":
        return lambda goals: ShieldPlanner(grid, goals, args.seed, _guidance(args, grid)), None
    if args.planner in WINDOW_SEARCHES:
        guided = args.planner in GUIDED_PLANNERS
        return (
            lambda goals: WindowPlanner(
                grid,
                goals,
                args.window,
                args.time_limit_per_step,
                args.seed,
                _guidance(args, grid) if guided else None,
                args.planner,
            ),
            None,
        )
    try:
        from ..policy.rollout import PolicyRunner
        from .policy import PolicyPlanner, RepairedPlanner
    except ModuleNotFoundError as e:
        if not (e.name or "").startswith(("primal.policy", "torch")):
            raise
        raise InputError("--planner", f"{args.planner!r} needs the policy package and torch") from None
    runner = PolicyRunner.from_file(args.model, seed=args.seed)
    patience = None if args.planner == "primal" else args.shield_patience
    made: list = []

    def make(goals):
        guidance = None if patience is None else _guidance(args, grid)
        planner = PolicyPlanner(runner, grid, goals, patience, args.seed, guidance)
        if args.planner == "primal+shield+rescue":
            rescue = WindowPlanner(grid, goals, args.window, args.time_limit_per_step, args.seed, guidance, "lns")
            planner = RepairedPlanner(planner, rescue)
        made.append(planner)
        return planner

    return make, made


def run_document(args, grid: np.ndarray, starts, goals, steps: int) -> dict:
    """RUN.json's document for one run (see the module text)."""
    factory, made = _planner_factory(args, grid)
    bar = None
    if not args.no_progress:
        from tqdm import tqdm

        bar = tqdm(total=steps, desc=args.planner, unit="step", dynamic_ncols=True)
    try:
        result: LifelongResult = run_lifelong(
            grid, starts, goals, steps, factory, seed=args.seed, on_step=(lambda t, w: bar.update()) if bar else None
        )
    finally:
        if bar is not None:
            bar.close()
    validate_moves(grid, starts, result.paths)
    h = grid.shape[0]
    doc = {
        "planner": args.planner,
        "guidance": guidance_name(args) if args.planner in GUIDED_PLANNERS else "none",
        "steps": steps,
        "agents": len(starts),
        "throughput": result.throughput,
        "goals_reached": result.goals_reached,
        "runtime_s": result.runtime_s,
        "setup_s": result.setup_s,
        "step_time_ms": result.step_time_ms(),
        "steps_over_time_limit": sum(t > args.time_limit_per_step for t in result.step_times_s),
    }
    planner = made[0] if made else None
    if planner is not None and hasattr(planner, "proposed_share"):
        doc["policy_step_share"] = planner.proposed_share
        doc["repairs"] = planner.rescue.plans
    doc["paths"] = [[list(world_to_movingai(c, h)) for c in p] for p in result.paths]
    return doc


def run(args: argparse.Namespace) -> int:
    _check_args(args)
    grid = read_map(args.map)
    if args.tasks is not None:
        tasks = read_tasks(args.tasks, grid)
        starts, goals, steps = tasks.starts, GoalSequences(tasks.goals), tasks.max_steps
    else:
        starts = drawn_starts(grid, args.agents, args.seed)
        goals, steps = DrawnGoals(grid, starts, args.seed), DEFAULT_DRAWN_STEPS
    steps = args.steps or steps
    doc = run_document(args, grid, starts, goals, steps)
    with write_atomic(args.out) as tmp:
        tmp.write_text(json.dumps(doc) + "\n", encoding="utf-8")
    t = doc["step_time_ms"]
    print(
        f"{args.planner}: {len(starts)} agents, {steps} steps, {sum(doc['goals_reached'])} goals, "
        f"throughput {doc['throughput']:.3f}, step median {t['median']:.1f} ms (p95 {t['p95']:.1f}) -> {args.out}"
    )
    return 0
