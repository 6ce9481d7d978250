#!/usr/bin/env python3
"""The evaluation study on Ray workers: runs a second with 0 (one process, no Ray), 1 and 2 workers, in one run.

Each row runs the same study (``--cells``, ``--planners``, ``--instances``)
through :func:`primal.evaluate.run_study` and checks that its results equal
the single-process row's but for the runtimes.  Ray's start-up (``ray.init``
of a local runtime) and the resident memory of its processes (the driver's
children, sampled after the study) are reported apart.

    source scripts/env.sh
    python scripts/bench_workers.py                                  # 40:0.1:64, primal and lacam, 8 instances
    python scripts/bench_workers.py --cells "20:0.3:16" --planners primal --instances 20 --workers 0 2
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import psutil

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "ros_ws" / "src" / "primal"))

from primal.evaluate import PlannerSpec, parse_cells, run_study, split_planners  # noqa: E402


def without_runtimes(doc: dict) -> list[dict]:
    return [{k: v for k, v in r.items() if k != "median_runtime_s"} for r in doc["results"]]


def children_rss() -> int:
    return sum(c.memory_info().rss for c in psutil.Process().children(recursive=True) if c.is_running())


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cells", default="40:0.1:64")
    parser.add_argument("--planners", default="primal,lacam")
    parser.add_argument("--instances", type=int, default=8)
    parser.add_argument("--workers", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    cells, planners = parse_cells(args.cells), split_planners(args.planners)
    runs = len(cells) * len(planners) * args.instances
    for p in planners:  # torch imported and the model read before the first row's clock starts
        PlannerSpec(p, None, {}, args.seed)
    rows, reference = [], None
    with tempfile.TemporaryDirectory(prefix="bench-workers-") as tmp:
        for n in args.workers:
            start_s, rss = 0.0, 0
            if n:
                import ray

                t0 = time.perf_counter()
                ray.init(num_cpus=n, include_dashboard=False, log_to_driver=False)
                start_s = time.perf_counter() - t0
            t0 = time.perf_counter()
            doc = run_study(
                cells, planners, args.instances, Path(tmp) / f"w{n}.json", seed=args.seed, progress=False, workers=n
            )
            wall = time.perf_counter() - t0
            if n:
                rss = children_rss()
                ray.shutdown()
            same = reference is None or without_runtimes(doc) == reference
            reference = reference if reference is not None else without_runtimes(doc)
            rows.append((n, wall, runs / wall, start_s, rss, same))
            print(f"{n} workers: {wall:.1f} s", file=sys.stderr, flush=True)
    base = rows[0][2]
    print(f"\n{args.cells}, planners {args.planners}, {args.instances} instances: {runs} runs a row\n")
    print("| workers | wall s | runs/s | vs first row | Ray start-up s | Ray processes' RSS | results |")
    print("|---:|---:|---:|---:|---:|---:|---|")
    for n, wall, rate, start_s, rss, same in rows:
        print(
            f"| {n or '0 (no Ray)'} | {wall:.1f} | {rate:.2f} | {rate / base:.2f}x | "
            f"{start_s:.1f} | {rss / 2**20:.0f} MiB | {'same' if same else 'DIFFERENT'} |"
        )
    print(json.dumps({"rows": [dict(zip(("workers", "wall_s", "runs_per_s"), r[:3])) for r in rows]}))
    return 0 if all(r[5] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
