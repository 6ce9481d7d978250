"""Lifelong: throughput of the policy (with and without the collision shield, repaired by windowed LNS), plain
PIBT and the rolling horizons of LaCAM and windowed LNS on the same POGEMA-generated task files, beside the POGEMA
benchmark's anchors.

    .venv-pogema/bin/python scripts/pogema_instances.py --lifelong --out data/lifelong   # once (see that script)
    python scripts/bench_lifelong.py --instances data/lifelong [--planners primal,primal+shield,pibt,lns]

Prints one row per cell (map kind and team size) and planner: the mean throughput (goals reached by the
team per step, POGEMA's rule) over the cell's instances, its lowest and highest, the step times (the
median of the runs' medians, the highest of their 95th percentiles), the steps over the per-step limit,
the share of agent-steps that made the policy's own move (``primal+shield+rescue``; nan for the others),
and the anchors, RHCR and Follower: their mean over the same instances (the POGEMA benchmark's runs that
the task files remake, from its raw data, ``scripts/pogema_lmapf_anchors.json``; nan unless every file is
one of them) and, in brackets, the benchmark's published mean over all its instances of the cell.  Every
run's paths are validated (:func:`primal.plans.validate_moves`) as ``primal lifelong`` does.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from tqdm import tqdm

from instance_folders import instance_cells, instance_seed
from primal.lifelong import command
from primal.lifelong.tasks import GoalSequences, read_tasks
from primal.movingai import read_map

# POGEMA benchmark, LMAPF, published mean throughput over its instances: (RHCR, Follower).  Its warehouse is the 33x46
# wfi_warehouse (scripts/pogema_instances.py --maps); without that file the toolbox's 28x64 one is made instead.
ANCHORS = {
    ("random", 32): (2.29, 1.80),
    ("random", 64): (3.82, 2.42),
    ("mazes", 32): (1.70, 1.34),
    ("mazes", 64): (2.59, 1.65),
    ("warehouse", 128): (3.49, 3.15),
    ("warehouse", 192): (1.57, 3.94),
    ("cities", 128): (3.00, 2.82),
    ("cities", 256): (5.13, 4.81),
}


def benchmark_runs() -> dict[tuple, float]:
    """The benchmark's throughput per (map name, seed, team size, algorithm) (scripts/pogema_anchors.py)."""
    doc = json.loads(Path(__file__).with_name("pogema_lmapf_anchors.json").read_text())
    return {(m, s, n, a): t for m, s, n, a, t in doc["rows"]}


def same_instance_mean(runs: dict[tuple, float], files: list[Path], algorithm: str) -> float:
    """The algorithm's mean throughput over the benchmark's runs these task files remake; NaN unless all are."""
    values = []
    for f in files:
        run = json.loads(f.read_text()).get("pogema") or {}
        values.append(runs.get((run.get("map_name"), run.get("seed"), run.get("num_agents"), algorithm)))
    return float(np.mean(values)) if values and None not in values else float("nan")


def planner_args(planner: str, extra: list[str]) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    command.add_arguments(p)
    return p.parse_args(["--map", "-", "--agents", "1", "--out", "-", "--planner", planner, "--no-progress", *extra])


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--instances", required=True, help="folder of KIND-AGENTS-SEED.tasks.json and their maps")
    p.add_argument(
        "--planners",
        default="primal,primal+shield,primal+shield+rescue,pibt,lacam,lns",
        help="planners of primal lifelong; NAME:none or NAME:congestion sets a guided planner's --guidance",
    )
    p.add_argument("--cells", help="KIND:AGENTS,... to run (default: every cell in the folder)")
    p.add_argument("--limit", type=int, help="at most this many instances per cell")
    p.add_argument("--window", type=int, help="steps of a lacam or lns plan followed (default: primal lifelong's)")
    p.add_argument("--model", help="model file (default: the shipped model)")
    p.add_argument("--shield-patience", type=int, help="the shield's patience (default: primal lifelong's)")
    args = p.parse_args()
    cells = instance_cells(args.instances, ".tasks.json", args.cells)
    if not cells:
        print(f"bench_lifelong: no KIND-AGENTS-SEED.tasks.json in {args.instances}", file=sys.stderr)
        return 2
    extra = []
    flags = (("--window", args.window), ("--model", args.model), ("--shield-patience", args.shield_patience))
    for flag, value in flags:
        if value is not None:
            extra += [flag, str(value)]
    print(
        f"{'cell':<16} {'planner':<22} {'throughput':>10} {'min':>6} {'max':>6} {'step ms':>8} {'p95':>7} "
        f"{'over':>5} {'policy':>6} {'RHCR (all)':>13} {'Follower (all)':>14}"
    )
    runs = benchmark_runs()
    for (kind, agents), files in sorted(cells.items()):
        files = files[: args.limit] if args.limit else files
        published = ANCHORS.get((kind, agents), (float("nan"), float("nan")))
        anchors = "".join(
            f" {same_instance_mean(runs, files, a):>{w - 7}.2f} ({p:.2f})"
            for a, p, w in zip(("RHCR", "Follower"), published, (13, 14))
        )
        for planner in args.planners.split(","):
            name, _, guidance = planner.partition(":")  # NAME:GUIDANCE, the shield's ranking
            pargs = planner_args(name, extra + (["--guidance", guidance] if guidance else []))
            throughput, medians, p95s, shares, over = [], [], [], [], 0
            for f in tqdm(files, desc=f"{kind}@{agents} {planner}", leave=False, file=sys.stderr):
                grid = read_map(f.with_name(f.name.replace(".tasks.json", ".map")))
                tasks = read_tasks(f, grid)
                pargs.seed = instance_seed(f)
                doc = command.run_document(pargs, grid, tasks.starts, GoalSequences(tasks.goals), tasks.max_steps)
                throughput.append(doc["throughput"])
                medians.append(doc["step_time_ms"]["median"])
                p95s.append(doc["step_time_ms"]["p95"])
                shares.append(doc.get("policy_step_share", float("nan")))
                over += doc["steps_over_time_limit"]
            print(
                f"{kind + '@' + str(agents):<16} {planner:<22} {np.mean(throughput):>10.2f} "
                f"{min(throughput):>6.2f} {max(throughput):>6.2f} {np.median(medians):>8.1f} {max(p95s):>7.1f} "
                f"{over:>5} {np.mean(shares):>6.2f}{anchors}",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
