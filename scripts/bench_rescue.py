#!/usr/bin/env python3
"""PRIMAL alone, PRIMAL + LaCAM rescue, LaCAM alone and ODrM* on the same instances: one table.

Cells: the paper's random worlds (SIDE/DENSITY/AGENTS), and POGEMA-style
maps generated here from seeds: ``random`` (uniform obstacles), ``maze``
(a recursive-backtracker maze with some walls knocked out) and ``warehouse``
(blocks of shelves between 1-wide aisles, a free margin around them).
Starts and goals are placed by :func:`primal.instances.place_agents`, as
everywhere in the project.  Every planner sees the same instances; solved
plans are checked with :func:`primal.plans.validate_plan`.

Columns: success rate; mean sum of costs over the instances *every* planner
of the row's cell solved (the same instances for all; ``n`` says how many);
mean ratio of the planner's sum of costs to LaCAM's on the instances both
solved; mean sum of costs over the planner's own solved instances; mean
policy_step_share over solved instances (primal+rescue; 1 for primal) and
rescues per instance; median runtime.  ``--json`` also keeps, per run, each
rescue's step, agents off goal and planned steps executed (``rescued_at``).

    source scripts/env.sh
    python scripts/bench_rescue.py [--instances 5] [--model PATH] [--time-limit 60]
        [--rescue-time-limit 10] [--stall-steps S] [--policy-cap 0] [--cells default|quick|SPEC;...]
        [--planners primal,primal+rescue,lacam,odrm:10] [--json OUT.json]

``primal+shield`` and ``primal+shield+rescue`` run the policy's steps through the collision shield
(:mod:`primal.shield`).  ``primal+rescue:H`` executes at most H planned steps per rescue, then hands
back to the policy (the whole plan once the policy's step cap is reached);
``primal+rescue:MODE`` sets the stall rule (:class:`primal.rescue.Progress`):
``team`` (default), ``arrivals`` or ``agent``; the two options combine
(``primal+rescue:4:agent``).

A cell SPEC is ``SIDE/DENSITY/N[,N...]`` (paper random worlds) or
``KIND:SIDE/N[,N...]`` with KIND random (density 0.2), maze or warehouse.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from dataclasses import dataclass

import numpy as np
import torch

from primal.instances import Instance, kind_instance, random_instance
from primal.planners import lacam, odrm
from primal.plans import sum_of_costs, validate_plan
from primal.policy.rollout import PolicyRunner, paper_step_cap, run_episode
from primal.rescue import DEFAULT_STALL_STEPS, SHIELD_STALL_STEPS, run_with_rescue
from primal.shield import DEFAULT_PATIENCE

DEFAULT_CELLS = "10/0.3/8,16;20/0.3/16,32;40/0.1/64,128;random:32/32,64;maze:32/16,32;warehouse:48/32,64"
QUICK_CELLS = "10/0.3/8;20/0.3/16;40/0.1/64;random:32/32;maze:32/16;warehouse:48/32"
KINDS = ("paper", "random", "maze", "warehouse")


@dataclass(frozen=True)
class Cell:
    kind: str  # "paper" or a map kind
    side: int
    density: float
    agents: int

    @property
    def key(self) -> str:
        if self.kind == "paper":
            return f"{self.side}/{self.density:g}/{self.agents}"
        return f"{self.kind}:{self.side}/{self.agents}"

    def instances(self, count: int, seed: int) -> list[Instance]:
        rng = np.random.default_rng([seed, self.side, int(self.density * 1000), self.agents, KINDS.index(self.kind)])
        if self.kind == "paper":
            return [random_instance(rng, self.side, self.density, self.agents) for _ in range(count)]
        return [kind_instance(rng, self.kind, self.side, self.agents) for _ in range(count)]


def parse_cells(spec: str) -> list[Cell]:
    spec = {"default": DEFAULT_CELLS, "quick": QUICK_CELLS}.get(spec, spec)
    cells = []
    for part in filter(None, (p.strip() for p in spec.split(";"))):
        if ":" in part:
            kind, rest = part.split(":", 1)
            if kind not in ("random", "maze", "warehouse"):
                raise SystemExit(f"--cells: unknown map kind {kind!r}")
            side, agents = rest.split("/")
            cells += [Cell(kind, int(side), 0.0, int(n)) for n in agents.split(",")]
        else:
            side, density, agents = part.split("/")
            cells += [Cell("paper", int(side), float(density), int(n)) for n in agents.split(",")]
    return cells


# -- planners ---------------------------------------------------------------------


def run_planner(name: str, inst: Instance, k: int, args, runner: PolicyRunner | None) -> dict:
    cap = args.policy_cap or paper_step_cap(max(inst.grid.shape))
    t0 = time.perf_counter()
    out: dict = {}
    base = name.split(":")[0]
    patience = DEFAULT_PATIENCE if base.startswith("primal+shield") else None  # every policy step through it
    if base in ("primal", "primal+shield"):
        res = run_episode(runner, inst.grid, inst.starts, inst.goals, cap, seed=args.seed + k, shield_patience=patience)
        solved, paths = res.solved, res.paths
        out["policy_step_share"] = 1.0
    elif base in ("primal+rescue", "primal+shield+rescue"):
        # primal+rescue[:H][:MODE]: at most H planned steps per rescue before the policy takes over
        # again; MODE is the stall rule (primal.rescue.Progress).
        options = name.split(":")[1:]
        horizon = next((int(o) for o in options if o.isdigit()), None)
        modes = [o for o in options if not o.isdigit()]
        res = run_with_rescue(
            runner,
            inst.grid,
            inst.starts,
            inst.goals,
            cap,
            seed=args.seed + k,
            stall_steps=args.stall_steps or (DEFAULT_STALL_STEPS if patience is None else SHIELD_STALL_STEPS),
            time_limit=args.rescue_time_limit,
            horizon=horizon,
            stall_rule=modes[0] if modes else "team",
            shield_patience=patience,
        )
        solved, paths = res.solved, res.paths
        out.update(
            policy_step_share=res.policy_step_share,
            rescues=len(res.rescues),
            rescue_runtime_s=sum(r["runtime_s"] for r in res.rescues),
            rescued_at=[{k: r[k] for k in ("step", "agents_off_goal", "planned_steps")} for r in res.rescues],
        )
    elif name == "lacam":
        res = lacam.plan(inst.grid, inst.starts, inst.goals, time_limit=args.time_limit, seed=args.seed + k)
        solved, paths = res.solved, res.paths
        out["reason"] = res.reason
    elif name.startswith("odrm"):
        epsilon = float(name.split(":", 1)[1]) if ":" in name else 1.0
        res = odrm.plan(inst.grid, inst.starts, inst.goals, time_limit=args.time_limit, epsilon=epsilon)
        solved, paths = res.solved, res.paths
        out["reason"] = res.reason
    else:
        raise SystemExit(f"--planners: unknown planner {name!r}")
    out["runtime_s"] = time.perf_counter() - t0
    out["solved"] = bool(solved)
    if solved:
        validate_plan(inst.grid, inst.starts, inst.goals, paths)
        out["sum_of_costs"] = sum_of_costs(paths, inst.goals)
    return out


# -- table ------------------------------------------------------------------------


def table(cells: list[Cell], planners: list[str], runs: dict) -> str:
    head = (
        f"{'cell':<22}{'planner':<22}{'success':>8}{'SoC common':>12}{'n':>4}{'SoC/lacam':>11}{'SoC own':>10}"
        f"{'policy share':>14}{'rescues':>9}{'median s':>10}"
    )
    lines = [head, "-" * len(head)]
    fmt = lambda v, spec: "-" if v is None else format(v, spec)  # noqa: E731
    for cell in cells:
        per = {p: runs[(cell.key, p)] for p in planners}
        count = len(next(iter(per.values())))
        common = [k for k in range(count) if all(per[p][k]["solved"] for p in planners)]
        for p in planners:
            rs = per[p]
            solved = [r for r in rs if r["solved"]]
            soc_common = statistics.fmean(rs[k]["sum_of_costs"] for k in common) if common else None
            soc_own = statistics.fmean(r["sum_of_costs"] for r in solved) if solved else None
            ratios = [
                r["sum_of_costs"] / ref["sum_of_costs"]
                for r, ref in zip(rs, per.get("lacam", []))
                if r["solved"] and ref["solved"] and ref["sum_of_costs"]
            ]
            shares = [r["policy_step_share"] for r in solved if "policy_step_share" in r]
            rescues = [r["rescues"] for r in rs if "rescues" in r]
            lines.append(
                f"{cell.key:<22}{p:<22}{100 * len(solved) / len(rs):>7.0f}%{fmt(soc_common, '.1f'):>12}{len(common):>4}"
                f"{fmt(statistics.fmean(ratios) if ratios else None, '.2f'):>11}{fmt(soc_own, '.1f'):>10}"
                f"{fmt(statistics.fmean(shares) if shares else None, '.3f'):>14}"
                f"{fmt(statistics.fmean(rescues) if rescues else None, '.2f'):>9}"
                f"{statistics.median(r['runtime_s'] for r in rs):>10.2f}"
            )
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--instances", type=int, default=5, help="instances per cell (default 5)")
    ap.add_argument("--cells", default="default", help="'default', 'quick' or SPEC;SPEC... (see the module text)")
    ap.add_argument("--planners", default="primal,primal+rescue,lacam,odrm:10")
    ap.add_argument("--model", help="policy model file (default: the shipped model)")
    ap.add_argument(
        "--time-limit",
        type=float,
        default=60.0,
        help="seconds per LaCAM / ODrM* instance (default 60, the paper's ODrM* timeout)",
    )
    ap.add_argument(
        "--rescue-time-limit", type=float, default=10.0, help="seconds per rescue's LaCAM call (default 10)"
    )
    ap.add_argument(
        "--stall-steps",
        type=int,
        help="steps without progress (a new agent on goal, or the remaining distance at a new low) "
        f"that trigger a rescue (default {DEFAULT_STALL_STEPS}, {SHIELD_STALL_STEPS} through the shield)",
    )
    ap.add_argument(
        "--policy-cap",
        type=int,
        default=0,
        help="the policy's step cap (default 0: the paper's, 256 steps up to 40-worlds)",
    )
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1, help="torch threads for the policy (default 1)")
    ap.add_argument("--json", help="write every run's figures here")
    args = ap.parse_args(argv)
    if args.instances < 1:
        raise SystemExit("--instances must be at least 1")
    torch.set_num_threads(args.threads)
    cells = parse_cells(args.cells)
    planners = [p.strip() for p in args.planners.split(",") if p.strip()]
    # The shield's planners run the shield's model by default (primal.policy.model_io.default_model_path).
    runners = {
        shield: PolicyRunner.from_file(args.model, shield=shield)
        for shield in {p.startswith("primal+shield") for p in planners if p.startswith("primal")}
    }
    runs: dict = {}
    t_all = time.perf_counter()
    for cell in cells:
        insts = cell.instances(args.instances, args.seed)
        for p in planners:
            runs[(cell.key, p)] = []
            for k, inst in enumerate(insts):
                r = run_planner(p, inst, k, args, runners.get(p.startswith("primal+shield")))
                runs[(cell.key, p)].append(r)
                extra = f" share {r['policy_step_share']:.3f}" if "policy_step_share" in r and r["solved"] else ""
                print(
                    f"[{time.perf_counter() - t_all:7.1f}s] {cell.key:<20} {p:<14} #{k}: "
                    f"{'solved' if r['solved'] else 'failed'} in {r['runtime_s']:.2f}s{extra}",
                    file=sys.stderr,
                    flush=True,
                )
    print(
        f"model: {args.model or 'shipped (the shield planners: the shield model)'}; "
        f"{args.instances} instances per cell; time limit {args.time_limit:g}s; "
        f"rescue: stall {args.stall_steps or 'default'} steps, LaCAM limit {args.rescue_time_limit:g}s; "
        f"policy cap {args.policy_cap or 'paper'}"
    )
    print(table(cells, planners, runs))
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump({f"{c}|{p}": v for (c, p), v in runs.items()}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
