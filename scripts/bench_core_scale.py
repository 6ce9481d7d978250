#!/usr/bin/env python3
"""Fleet scale in the core: lifelong steps of thousands of agents on a 500x500 warehouse, their time and memory.

Each (team size, planner) runs in a process of its own, the same code as
``primal lifelong --map OUT/warehouse-500.map --agents N --seed S --planner P``
(its starts, drawn goals, step planners and :func:`primal.lifelong.run.run_lifelong`),
for ``1 + --steps`` steps.  Printed per run: the first step, split into the
distance tables' searches (every goal's, :class:`primal.planners.astar.DistanceTables`)
and the rest; the median, 95th percentile and maximum of the following steps
(searches of new goals included); the tables the store keeps and their bytes;
and the process's peak resident memory.  The map and a ``.scen`` of the
largest team's starts and first goals are written to ``--out`` (for ``primal
solve`` too); nothing is written into the repository.

    python scripts/bench_core_scale.py [--agents 1024,4096,10000] [--planners primal+shield,pibt] [--steps 10]
    python scripts/bench_core_scale.py --agents 10000 --planners primal+shield --steps 2 --profile   # the profile

``--profile`` prints a cProfile of the second step (the first warm one).
``--threads`` sets torch's threads (default 1, as CONTRIBUTING asks; ``primal
lifelong`` sets none, so it runs on torch's default, all cores: ``--threads 2``
on a 2-core machine).  Timings move with the machine's load: run it several
times.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import json
import os
import pstats
import resource
import subprocess
import sys
import time

import numpy as np

from primal.instances import warehouse_grid
from primal.lifelong import command
from primal.lifelong.run import run_lifelong
from primal.lifelong.tasks import DrawnGoals
from primal.movingai import read_map, write_map, write_scen
from primal.planners.astar import distance_cache


def lifelong_args(planner: str, agents: int, seed: int, model: str | None) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    command.add_arguments(p)
    extra = ["--model", model] if model else []
    return p.parse_args(
        ["--map", "-", "--agents", str(agents), "--seed", str(seed), "--out", "-", "--planner", planner]
        + ["--no-progress", *extra]
    )


def one_run(args) -> dict:
    """One team size and planner, in this process: the numbers as a dict."""
    import torch

    torch.set_num_threads(args.threads)
    t0 = time.perf_counter()
    grid = read_map(args.map)
    starts = command.drawn_starts(grid, args.one_agents, args.seed)
    goals = DrawnGoals(grid, starts, args.seed)
    factory, _ = command._planner_factory(lifelong_args(args.one_planner, args.one_agents, args.seed, args.model), grid)
    tables = distance_cache(grid).tables
    if args.budget_mb is not None:
        tables.budget = int(args.budget_mb * 2**20)
    setup_s = time.perf_counter() - t0
    searched_s = []  # the tables' search time after each step, cumulative
    profiler = cProfile.Profile() if args.profile else None

    def on_step(t, world):
        searched_s.append(tables.search_s)
        if profiler is not None and t in (1, 2):
            profiler.enable() if t == 1 else profiler.disable()

    res = run_lifelong(grid, starts, goals, 1 + args.steps, factory, seed=args.seed, on_step=on_step)
    times = np.asarray(res.step_times_s) * 1e3
    search = np.diff(np.asarray(searched_s), prepend=0.0) * 1e3
    out = {
        "agents": args.one_agents,
        "planner": args.one_planner,
        "setup_s": setup_s,
        "first_ms": float(times[0]),
        "first_search_ms": float(search[0]),
        "median_ms": float(np.median(times[1:])),
        "p95_ms": float(np.percentile(times[1:], 95)),
        "max_ms": float(times[1:].max()),
        "search_median_ms": float(np.median(search[1:])),
        "goals": sum(res.goals_reached),
        "tables": len(tables._kept),
        "tables_mb": tables.nbytes / 1e6,
        "table_kb": tables.nbytes / max(1, len(tables._kept)) / 1e3,
        "budget_mb": tables.budget / 1e6,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    }
    if profiler is not None:
        text = io.StringIO()
        pstats.Stats(profiler, stream=text).sort_stats("cumulative").print_stats(40)
        out["profile"] = text.getvalue()
    return out


def write_instance(out: str, side: int, agents: int, seed: int) -> str:
    """The warehouse map and a .scen of ``agents`` starts with their first drawn goals; the map's path."""
    os.makedirs(out, exist_ok=True)
    grid = warehouse_grid(side)
    name = f"warehouse-{side}"
    path = os.path.join(out, name + ".map")
    write_map(path, grid)
    starts = command.drawn_starts(grid, agents, seed)
    first = DrawnGoals(grid, starts, seed).first_goals()
    write_scen(os.path.join(out, name + ".scen"), name + ".map", grid, starts, first)
    return path


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--agents", default="1024,4096,10000", help="team sizes, comma-separated")
    p.add_argument("--planners", default="primal+shield,pibt", help=f"of {', '.join(command.PLANNERS)}")
    p.add_argument("--steps", type=int, default=10, help="steps timed after the first (default 10)")
    p.add_argument("--side", type=int, default=500, help="the warehouse's side in cells (default 500)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    p.add_argument("--budget-mb", type=float, help="the distance tables' budget (default: the store's)")
    p.add_argument("--model", help="model file (default: the shipped model)")
    p.add_argument("--profile", action="store_true", help="print a cProfile of the second step of each run")
    p.add_argument("--out", default="/tmp/primal-scale", help="folder of the map and .scen (default /tmp/primal-scale)")
    p.add_argument("--json", help="also write the rows to this JSON file")
    p.add_argument("--map", help=argparse.SUPPRESS)  # one run in this process: the map, team size and planner
    p.add_argument("--one-agents", type=int, help=argparse.SUPPRESS)
    p.add_argument("--one-planner", help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.one_planner is not None:
        print(json.dumps(one_run(args)))
        return 0
    if args.steps < 1:
        p.error("--steps must be at least 1")
    teams = [int(a) for a in args.agents.split(",")]
    path = write_instance(args.out, args.side, max(teams), args.seed)
    print(f"{path}: {args.side}x{args.side} warehouse, torch threads {args.threads}, {args.steps} steps after the 1st")
    print(
        f"{'agents':>6} {'planner':<14} {'first ms':>9} {'(search)':>9} {'median':>7} {'p95':>7} {'max':>7} "
        f"{'(search)':>8} {'goals':>6} {'tables':>6} {'MB':>7} {'kB each':>7} {'peak RSS MB':>11}"
    )
    rows = []
    for n in teams:
        for planner in args.planners.split(","):
            cmd = [sys.executable, os.path.abspath(__file__), "--map", path, "--one-agents", str(n)]
            cmd += ["--one-planner", planner, "--seed", str(args.seed), "--steps", str(args.steps)]
            cmd += ["--threads", str(args.threads)]
            for flag, value in (("--budget-mb", args.budget_mb), ("--model", args.model)):
                if value is not None:
                    cmd += [flag, str(value)]
            cmd += ["--profile"] if args.profile else []
            done = subprocess.run(cmd, capture_output=True, text=True)
            if done.returncode != 0:
                print(f"{n:>6} {planner:<14} failed (exit {done.returncode}): {done.stderr.strip()[-300:]}")
                continue
            r = json.loads(done.stdout.strip().splitlines()[-1])
            rows.append(r)
            print(
                f"{n:>6} {planner:<14} {r['first_ms']:>9.0f} {r['first_search_ms']:>9.0f} {r['median_ms']:>7.0f} "
                f"{r['p95_ms']:>7.0f} {r['max_ms']:>7.0f} {r['search_median_ms']:>8.0f} {r['goals']:>6} "
                f"{r['tables']:>6} {r['tables_mb']:>7.0f} {r['table_kb']:>7.0f} {r['peak_rss_mb']:>11.0f}",
                flush=True,
            )
            if "profile" in r:
                print(r["profile"])
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump(rows, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
