"""Crowds: success and sum of costs of the policy with and without the collision shield, beside plain
PIBT and LaCAM, on the same POGEMA-generated instances (128 steps, all agents on goal at once).

    .venv-pogema/bin/python scripts/pogema_instances.py --out data/crowds   # once (see that script)
    python scripts/bench_crowds.py --instances data/crowds [--planners primal,primal+shield,pibt,lacam]

Prints one row per cell (map kind and team size) and planner: instances solved, the success rate,
the mean sum of costs over the instances both it and the baseline (``--baseline``, plain PIBT) solved,
the baseline's mean on the same instances, seconds per instance, and for the rescue planners the mean
share of agent-steps the policy decided on the solved instances (``--stall-steps`` sets their stall
rule).  LaCAM counts as solved when
its plan ends within the horizon.  Plans are validated
(:func:`primal.plans.validate_plan`) as ``primal solve`` does.
"""

from __future__ import annotations

import argparse
import sys
import time

from tqdm import tqdm

from instance_folders import instance_cells, instance_seed
from primal import solve
from primal.movingai import read_map, read_scen


def planner_args(
    planner: str, horizon: int, time_limit: float, patience: int | None, model: str | None, stall_steps: int | None
):
    p = argparse.ArgumentParser()
    solve.add_arguments(p)
    argv = [
        "--map",
        "-",
        "--scen",
        "-",
        "--out",
        "-",
        "--planner",
        planner,
        "--max-steps",
        str(horizon),
        "--time-limit",
        str(time_limit),
    ]
    if patience is not None:
        argv += ["--shield-patience", str(patience)]
    if model:
        argv += ["--model", model]
    if stall_steps is not None:
        argv += ["--stall-steps", str(stall_steps)]
    return p.parse_args(argv)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument(
        "--instances", required=True, help="folder of KIND-AGENTS-SEED.map/.scen (scripts/pogema_instances.py)"
    )
    p.add_argument("--planners", default="primal,primal+shield,pibt,lacam")
    p.add_argument("--cells", help="KIND:AGENTS,... to run (default: every cell in the folder)")
    p.add_argument("--limit", type=int, help="at most this many instances per cell")
    p.add_argument("--horizon", type=int, default=128, help="steps (POGEMA's 128)")
    p.add_argument("--time-limit", type=float, default=10.0, help="LaCAM's limit per instance, seconds")
    p.add_argument("--shield-patience", type=int, help="primal+shield's patience (default: primal solve's)")
    p.add_argument("--model", help="model file (default: the shipped model)")
    p.add_argument("--stall-steps", type=int, help="the rescue planners' stall rule (default: primal solve's)")
    p.add_argument("--baseline", default="pibt", help="the planner sums of costs are compared with (default pibt)")
    args = p.parse_args()
    cells = instance_cells(args.instances, ".map", args.cells)
    if not cells:
        print(f"bench_crowds: no KIND-AGENTS-SEED.map instances in {args.instances}", file=sys.stderr)
        return 2
    planners = args.planners.split(",")
    run_planners = planners + ([args.baseline] if args.baseline not in planners else [])
    print(
        f"{'cell':<16} {'planner':<22} {'solved':>7} {'success':>8} {'SoC':>8} {args.baseline + ' SoC':>9} "
        f"{'(on)':>5} {'s/inst':>7} {'policy':>7}"
    )
    for (kind, agents), files in sorted(cells.items()):
        files = files[: args.limit] if args.limit else files
        runs: dict[str, list[dict]] = {}
        for planner in run_planners:
            pargs = planner_args(
                planner, args.horizon, args.time_limit, args.shield_patience, args.model, args.stall_steps
            )
            rows = []
            for f in tqdm(files, desc=f"{kind}@{agents} {planner}", leave=False, file=sys.stderr):
                grid = read_map(str(f))
                team = read_scen(str(f.with_suffix(".scen")), grid)
                pargs.seed = instance_seed(f)
                t0 = time.perf_counter()
                doc = solve.solve(grid, [a.start for a in team], [a.goal for a in team], pargs)
                ok = doc["solved"] and doc["makespan"] <= args.horizon
                rows.append(
                    {
                        "solved": ok,
                        "soc": doc["sum_of_costs"],
                        "s": time.perf_counter() - t0,
                        "share": doc.get("policy_step_share"),
                    }
                )
            runs[planner] = rows
        base = runs[args.baseline]
        for planner in planners:
            rows = runs[planner]
            solved = sum(r["solved"] for r in rows)
            both = [k for k, r in enumerate(rows) if r["solved"] and base[k]["solved"]]
            soc, base_soc = (
                (sum(rs[k]["soc"] for k in both) / len(both)) if both else float("nan") for rs in (rows, base)
            )
            secs = sum(r["s"] for r in rows) / len(rows)
            shares = [r["share"] for r in rows if r["solved"] and r["share"] is not None]
            share = f"{sum(shares) / len(shares):.2f}" if shares else "-"
            print(
                f"{kind + '@' + str(agents):<16} {planner:<22} {solved:>3}/{len(rows):<3} {solved / len(rows):>8.1%} "
                f"{soc:>8.1f} {base_soc:>9.1f} {len(both):>5} {secs:>7.2f} {share:>7}",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
