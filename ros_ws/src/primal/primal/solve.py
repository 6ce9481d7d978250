"""``primal solve``: plan one MovingAI instance with a centralized planner or the learned policy.

    primal solve --map FILE.map --scen FILE.scen [--agents N]
                 --planner {cbs,odrm,lacam,pibt,primal,primal+shield,primal+rescue,primal+shield+rescue}
                 [--epsilon E] [--time-limit SECONDS] [--max-steps T] [--stall-steps S]
                 [--shield-patience STEPS] [--model PATH] [--decision-mode greedy|sample] [--seed K] --out PLAN.json

PLAN.json holds ``planner``, ``solved``, ``reason`` (null, "timeout",
"no_solution" or "max_steps"), ``runtime_s``, ``sum_of_costs`` and
``makespan`` (null unless solved) and ``paths``: one list of ``[x, y]`` cells
per agent in MovingAI coordinates (y from the top line), timestep 0 at the
start.  The policy decides as the model was shipped (its decision mode,
action filter and temperature) unless ``--decision-mode`` says otherwise.
An unsolved run keeps what was executed or planned so far (possibly
nothing).  Every solved plan passes :func:`primal.plans.validate_plan` before
it is written.  The exit status is 0 whenever the planner ran, solved or not.

``primal`` decides every step with the policy under the paper's rule (moves
executed one by one in a random order; a move into an occupied cell fails).
``primal+shield`` resolves each step's distributions into one conflict-free
joint move with the collision shield (:mod:`primal.shield`); ``pibt`` is the
same shield ranking every move by true distance, with no learning: the
baseline a shielded policy must beat.

``primal+rescue`` (``primal+shield+rescue``: through the shield) runs the policy and, when it stalls for
``--stall-steps`` steps (default 32; 8 through the shield) or reaches ``--max-steps``, completes the
problem with LaCAM (:mod:`primal.rescue`; ``--time-limit`` bounds each LaCAM call).  Its
PLAN.json adds ``policy_step_share`` and ``rescues`` (a list of ``{step,
agents_off_goal, runtime_s, planned_steps, reason}``).
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import time
from collections.abc import Callable

import numpy as np

from .errors import InputError
from .files import write_atomic
from .grid import Cell, world_to_movingai
from .movingai import read_map, read_scen
from .planners.base import PlanResult
from .plans import makespan, sum_of_costs, validate_plan
from .rescue import DEFAULT_STALL_STEPS, SHIELD_STALL_STEPS, run_with_rescue
from .shield import DEFAULT_PATIENCE

PLANNERS = ("cbs", "odrm", "lacam", "pibt", "primal", "primal+shield", "primal+rescue", "primal+shield+rescue")
DEFAULT_TIME_LIMIT_S = 60.0  # the paper's ODrM* timeout


def _centralized(module: str) -> Callable[..., PlanResult]:
    def run(grid, starts, goals, args) -> PlanResult:
        mod = importlib.import_module(f"primal.planners.{module}")
        opts = {"epsilon": args.epsilon} if module == "odrm" else {}
        return mod.plan(grid, starts, goals, time_limit=args.time_limit, **opts)

    return run


def _rollout(planner: str):
    try:
        return importlib.import_module("primal.policy.rollout")
    except ModuleNotFoundError as e:
        if e.name not in ("primal.policy", "primal.policy.rollout"):
            raise
        raise InputError(
            "",
            f"planner {planner!r} needs a trained model: the policy package (primal.policy.rollout) is not installed",
        ) from None


def _step_cap(grid, args) -> int:
    from .instances import paper_step_cap

    return args.max_steps if args.max_steps is not None else paper_step_cap(max(grid.shape))


def _primal(grid, starts, goals, args, shield: bool = False) -> PlanResult:
    """The learned policy, run in the test-mode world until all agents rest or ``--max-steps``; with
    ``shield``, every step resolved by the collision shield (:mod:`primal.shield`)."""
    rollout = _rollout("primal+shield" if shield else "primal")
    runner = rollout.PolicyRunner.from_file(args.model, mode=args.decision_mode, seed=args.seed, shield=shield)
    ep = rollout.run_episode(
        runner,
        grid,
        starts,
        goals,
        _step_cap(grid, args),
        seed=args.seed,
        shield_patience=args.shield_patience if shield else None,
    )
    return PlanResult(ep.solved, None if ep.solved else "max_steps", ep.paths, ep.runtime_s, ep.steps)


def _pibt(grid, starts, goals, args) -> PlanResult:
    """Plain PIBT rolled out step by step (the shield with true-distance ranking, no learning)."""
    from .shield import pibt_rollout

    t0 = time.perf_counter()
    solved, steps, paths = pibt_rollout(grid, starts, goals, _step_cap(grid, args), seed=args.seed)
    return PlanResult(solved, None if solved else "max_steps", paths, time.perf_counter() - t0, steps)


def _primal_rescue(grid, starts, goals, args, shield: bool = False) -> tuple[PlanResult, dict]:
    """The learned policy (through the shield, with ``shield``), completed by LaCAM when it stalls
    (see :mod:`primal.rescue`)."""
    rollout = _rollout("primal+shield+rescue" if shield else "primal+rescue")
    runner = rollout.PolicyRunner.from_file(args.model, mode=args.decision_mode, seed=args.seed, shield=shield)
    res = run_with_rescue(
        runner,
        grid,
        starts,
        goals,
        _step_cap(grid, args),
        seed=args.seed,
        stall_steps=(SHIELD_STALL_STEPS if shield else DEFAULT_STALL_STEPS)
        if args.stall_steps is None
        else args.stall_steps,
        time_limit=args.time_limit,
        shield_patience=args.shield_patience if shield else None,
    )
    extra = {"policy_step_share": res.policy_step_share, "rescues": res.rescues}
    return PlanResult(res.solved, res.reason, res.paths, res.runtime_s, res.steps), extra


# name -> callable(grid, starts, goals, args) -> PlanResult, or (PlanResult, extra PLAN.json fields)
_RUNNERS: dict[str, Callable[..., PlanResult | tuple[PlanResult, dict]]] = {
    "cbs": _centralized("cbs"),
    "odrm": _centralized("odrm"),
    "lacam": _centralized("lacam"),
    "pibt": _pibt,
    "primal": _primal,
    "primal+shield": lambda grid, starts, goals, args: _primal(grid, starts, goals, args, shield=True),
    "primal+rescue": _primal_rescue,
    "primal+shield+rescue": lambda grid, starts, goals, args: _primal_rescue(grid, starts, goals, args, shield=True),
}


def add_shield_patience(p: argparse.ArgumentParser) -> None:
    """``--shield-patience``, as ``primal solve`` and ``primal lifelong`` take it."""
    p.add_argument(
        "--shield-patience",
        type=int,
        default=DEFAULT_PATIENCE,
        metavar="STEPS",
        help=f"primal+shield: steps off its goal after which an agent ranks its moves by true distance "
        f"rather than by the policy (0: plain PIBT; default {DEFAULT_PATIENCE})",
    )


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--map", required=True, help="MovingAI .map file")
    p.add_argument("--scen", required=True, help="MovingAI .scen file")
    p.add_argument("--agents", type=int, help="use the first N agents of the scenario (default: all)")
    p.add_argument("--planner", required=True, choices=PLANNERS)
    p.add_argument("--epsilon", type=float, default=1.0, help="ODrM* inflation, >= 1 (default 1: optimal)")
    p.add_argument(
        "--time-limit",
        type=float,
        default=DEFAULT_TIME_LIMIT_S,
        metavar="SECONDS",
        help="wall-clock limit of cbs/odrm/lacam, and of each LaCAM call of primal+rescue "
        f"(default {DEFAULT_TIME_LIMIT_S:g})",
    )
    p.add_argument(
        "--max-steps",
        type=int,
        help="episode cap of the learned policy (default: the paper's, 256 up to 80-sized worlds)",
    )
    p.add_argument(
        "--stall-steps",
        type=int,
        help="primal+rescue: steps without progress (a new agent on goal, or the remaining distance at a new low) "
        f"that start a rescue (default {DEFAULT_STALL_STEPS}; {SHIELD_STALL_STEPS} for primal+shield+rescue)",
    )
    add_shield_patience(p)
    p.add_argument(
        "--model",
        help="model file of the learned policy (default: the shipped model; models/primal-shield.safetensors "
        "for primal+shield and primal+shield+rescue)",
    )
    p.add_argument(
        "--decision-mode",
        choices=("greedy", "sample"),
        help="how the policy picks its action (default: the model's; the shipped model samples)",
    )
    p.add_argument(
        "--seed", type=int, default=0, help="seed of the policy's world (random action order) and of sampled decisions"
    )
    p.add_argument("--out", required=True, help="PLAN.json to write")


def _check_args(args) -> None:
    if args.agents is not None and args.agents < 1:
        raise InputError("--agents", f"must be at least 1, got {args.agents}")
    if not args.time_limit > 0:
        raise InputError("--time-limit", f"must be positive, got {args.time_limit:g}")
    if not args.epsilon >= 1.0:
        raise InputError("--epsilon", f"must be at least 1, got {args.epsilon:g}")
    if args.shield_patience < 0:
        raise InputError("--shield-patience", f"must be at least 0, got {args.shield_patience}")
    if args.stall_steps is not None and args.stall_steps < 1:
        raise InputError("--stall-steps", f"must be at least 1, got {args.stall_steps}")
    if args.max_steps is not None and args.max_steps < 1:
        raise InputError("--max-steps", f"must be at least 1, got {args.max_steps}")
    out_dir = os.path.dirname(os.path.abspath(args.out))
    if not os.path.isdir(out_dir):
        raise InputError("--out", f"directory {out_dir} does not exist")


def solve(grid: np.ndarray, starts: list[Cell], goals: list[Cell], args) -> dict:
    """The PLAN.json document (world-frame input, MovingAI-frame paths) of one run."""
    result = _RUNNERS[args.planner](grid, starts, goals, args)
    result, extra = result if isinstance(result, tuple) else (result, {})
    doc = {
        "planner": args.planner,
        "solved": bool(result.solved),
        "reason": None if result.solved else result.reason,
        "runtime_s": float(result.runtime_s),
        "sum_of_costs": None,
        "makespan": None,
    }
    if result.solved:
        validate_plan(grid, starts, goals, result.paths)
        doc["sum_of_costs"] = int(sum_of_costs(result.paths, goals))
        doc["makespan"] = int(makespan(result.paths, goals))
    doc.update(extra)
    h = grid.shape[0]
    doc["paths"] = [[list(world_to_movingai((int(c[0]), int(c[1])), h)) for c in p] for p in result.paths]
    return doc


def run(args: argparse.Namespace) -> int:
    _check_args(args)
    grid = read_map(args.map)
    agents = read_scen(args.scen, grid, args.agents)
    starts = [a.start for a in agents]
    goals = [a.goal for a in agents]
    doc = solve(grid, starts, goals, args)
    with write_atomic(args.out) as tmp:
        tmp.write_text(json.dumps(doc) + "\n", encoding="utf-8")
    if doc["solved"]:
        summary = f"solved, sum of costs {doc['sum_of_costs']}, makespan {doc['makespan']}"
    else:
        summary = f"not solved ({doc['reason']})"
    print(f"{args.planner}: {len(starts)} agents, {summary}, {doc['runtime_s']:.3f} s -> {args.out}")
    return 0
