"""The paper's evaluation study (Section V-A): success rate and path length per world cell.

A *cell* is (world side, obstacle density, team size).  Every planner runs on
the very same seeded instances of a cell.  Results go to a JSON file that is
rewritten after every cell, so a long study can be stopped and resumed
(``resume=True`` skips cells already in the file), and to a PNG of success
against team size per (side, density), with the paper's numbers beside ours.
"""

from __future__ import annotations

import json
import math
import os
import statistics
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import paper_results
from .errors import InputError
from .files import write_atomic
from .instances import random_instance
from .plans import makespan, sum_of_costs, validate_plan
from .shield import DEFAULT_PATIENCE, pibt_rollout

QUICK_CELLS = [(10, 0.3, 4), (10, 0.3, 8), (20, 0.3, 8), (40, 0.1, 16)]


@dataclass(frozen=True)
class Cell:
    size: int
    density: float
    agents: int

    @property
    def key(self) -> str:
        return f"{self.size}/{self.density:g}/{self.agents}"


def paper_cells(sizes=paper_results.SIZES, densities=paper_results.DENSITIES) -> list[Cell]:
    return [Cell(s, d, n) for s in sizes for d in densities for n in paper_results.team_sizes(s)]


def parse_cells(spec: str) -> list[Cell]:
    """``"10:0.3:4,8,16;40:0.1:64"`` -> cells; ``"quick"`` and ``"paper"`` are presets."""
    if spec == "quick":
        return [Cell(*c) for c in QUICK_CELLS]
    if spec == "paper":
        return paper_cells()
    cells = []
    for part in filter(None, (p.strip() for p in spec.split(";"))):
        try:
            size, density, agents = part.split(":")
            cells += [Cell(int(size), float(density), int(n)) for n in agents.split(",")]
        except ValueError:
            raise InputError("--cells", f"{part!r} is not SIZE:DENSITY:N[,N...]") from None
    if not cells:
        raise InputError("--cells", "no cells given")
    return cells


def split_planners(text: str) -> list[str]:
    """``"primal:mode=sample,goal_radius=1,odrm:10"`` -> ``["primal:mode=sample,goal_radius=1", "odrm:10"]``: a part
    that is a FIELD=VALUE with no planner name goes on naming the previous planner's decision rule."""
    planners: list[str] = []
    for part in filter(None, (p.strip() for p in text.split(","))):
        if planners and "=" in part and ":" not in part:
            planners[-1] += "," + part
        else:
            planners.append(part)
    return planners


def cell_instances(cell: Cell, count: int, seed: int):
    """The ``count`` instances of a cell, the same for every planner and every run."""
    rng = np.random.default_rng([seed, cell.size, int(round(cell.density * 1000)), cell.agents])
    return [random_instance(rng, cell.size, cell.density, cell.agents) for _ in range(count)]


class PlannerSpec:
    """A planner named on the command line: ``primal[:FIELD=VALUE,...]`` (fields of the decision rule),
    ``primal-sample``, ``primal+shield[:FIELD=VALUE,...]`` (every step through the collision shield),
    ``pibt`` (the shield with no learning), ``cbs``, ``odrm:E``, ``lacam``, ``prioritized``."""

    def __init__(self, name: str, model: str | None, time_limits: dict[str, float], seed: int):
        self.name = name
        self.seed = seed
        base, _, arg = name.partition(":")
        self.base = base
        if base in ("primal", "primal-sample", "primal+shield"):
            from .policy.decision_rule import FIELDS, DecisionRule
            from .policy.model_io import load_model
            from .policy.rollout import PolicyRunner

            # primal:FIELD=VALUE,...: the model's decision rule with the fields named changed (DecisionRule;
            # "none" switches an optional setting off); primal-sample = primal:mode=sample.
            net, meta = load_model(model, shield=base == "primal+shield")
            try:
                rule = DecisionRule.from_meta(meta).parse(("mode=sample," if base == "primal-sample" else "") + arg)
                self.runner = PolicyRunner(net, meta, seed=seed, rule=rule)
            except ValueError as e:
                raise InputError(
                    "--planners", f"{name!r}: {e} (use primal:FIELD=VALUE,... with fields {', '.join(FIELDS)})"
                ) from None
        elif base == "odrm":
            try:
                self.epsilon = float(arg or 1.0)
            except ValueError:
                raise InputError("--planners", f"{name!r}: odrm takes an inflation, e.g. odrm:1.5") from None
        elif base not in ("cbs", "prioritized", "lacam", "pibt"):
            raise InputError(
                "--planners",
                f"unknown planner {name!r} "
                "(primal, primal-sample, primal+shield, pibt, cbs, odrm:E, lacam, prioritized)",
            )
        self.time_limit = time_limits.get(base, 60.0)

    def run(self, inst, k: int) -> dict:
        from .policy.rollout import paper_step_cap, run_episode

        t0 = time.perf_counter()
        cap = paper_step_cap(inst.grid.shape[0])
        if self.base.startswith("primal"):
            patience = DEFAULT_PATIENCE if self.base == "primal+shield" else None
            res = run_episode(
                self.runner, inst.grid, inst.starts, inst.goals, cap, seed=self.seed + k, shield_patience=patience
            )
            paths, solved = res.paths, res.solved
            out: dict = {"solved": solved, "steps": res.steps, "on_goal": res.on_goal}
        elif self.base == "pibt":
            solved, steps, paths = pibt_rollout(inst.grid, inst.starts, inst.goals, cap, seed=self.seed + k)
            out = {"solved": solved, "steps": steps}
        else:
            from .planners import cbs, lacam, odrm, prioritized

            module = {"cbs": cbs, "odrm": odrm, "prioritized": prioritized, "lacam": lacam}[self.base]
            kwargs = {"epsilon": self.epsilon} if self.base == "odrm" else {}
            res = module.plan(inst.grid, inst.starts, inst.goals, time_limit=self.time_limit, **kwargs)
            paths, solved = res.paths, res.solved
            out = {"solved": solved, "reason": res.reason}
        if solved:
            validate_plan(inst.grid, inst.starts, inst.goals, paths)
            out.update(makespan=makespan(paths, inst.goals), sum_of_costs=sum_of_costs(paths, inst.goals))
        out["runtime_s"] = time.perf_counter() - t0
        return out


def wilson_interval(successes: int, trials: int, z: float = 1.96) -> tuple[float, float]:
    """The Wilson score interval of a success rate (95% for z=1.96): honest at 0 and n successes,
    where the normal approximation collapses to a point."""
    if trials == 0:
        return 0.0, 1.0
    p = successes / trials
    centre = (p + z * z / (2 * trials)) / (1 + z * z / trials)
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / (1 + z * z / trials)
    lo = 0.0 if successes == 0 else max(0.0, centre - half)
    hi = 1.0 if successes == trials else min(1.0, centre + half)
    return lo, hi


def success_interval(row: dict) -> tuple[float, float]:
    """A results row's 95% interval (rows written before it was stored included)."""
    return wilson_interval(round(row["success"] * row["instances"]), row["instances"])


def summarise(cell: Cell, planner: str, runs: list[dict]) -> dict:
    solved = [r for r in runs if r["solved"]]
    med = lambda xs: statistics.median(xs) if xs else None  # noqa: E731
    return {
        "cell": cell.key,
        "size": cell.size,
        "density": cell.density,
        "agents": cell.agents,
        "planner": planner,
        "instances": len(runs),
        "success": len(solved) / len(runs) if runs else 0.0,
        "success_ci95": [round(v, 4) for v in wilson_interval(len(solved), len(runs))] if runs else None,
        "mean_makespan": statistics.fmean(r["makespan"] for r in solved) if solved else None,
        "mean_sum_of_costs": statistics.fmean(r["sum_of_costs"] for r in solved) if solved else None,
        "median_runtime_s": med([r["runtime_s"] for r in runs]),
        "mean_on_goal_fraction": statistics.fmean(r["on_goal"] / cell.agents for r in runs)
        if runs and "on_goal" in runs[0]
        else None,
    }


def run_study(
    cells: list[Cell],
    planners: list[str],
    instances: int,
    out: str | os.PathLike,
    model: str | None = None,
    seed: int = 0,
    time_limits: dict[str, float] | None = None,
    resume: bool = False,
    progress: bool = True,
    skip_after_failures: bool = True,
    workers: int = 0,
    ray_address: str | None = None,
) -> dict:
    """Run every planner on every cell; returns (and writes) the results document.

    With ``skip_after_failures``, a planner that solved nothing in a cell is
    not run on larger teams of the same side and density (recorded as 0%),
    as a study of this size would otherwise spend days on timeouts.
    ``workers`` > 0 runs a cell's instances on that many Ray workers
    (:mod:`primal.workers`; a local Ray, or the cluster at ``ray_address``):
    the same document, but for the runtimes.
    """
    from tqdm import tqdm

    limits = dict(paper_results.TIMEOUTS_S) | (time_limits or {})
    out = Path(out)
    doc: dict = {"seed": seed, "instances": instances, "time_limits_s": limits, "model": model, "results": []}
    if resume and out.exists():
        doc = json.loads(out.read_text())
    done = {(r["cell"], r["planner"]) for r in doc["results"]}
    specs = [PlannerSpec(p, model, limits, seed) for p in planners]
    todo = [(c, s) for c in cells for s in specs if (c.key, s.name) not in done]
    bar = tqdm(total=len(todo) * instances, desc="eval", unit="run", disable=not progress, dynamic_ncols=True)
    pool = None
    if workers and todo:
        from .workers import EvalPool

        pool = EvalPool(workers, ray_address, model, limits, seed)
    dead: set[tuple[str, int, float]] = set()
    try:
        for cell in cells:
            insts = None
            for spec in specs:
                if (cell.key, spec.name) in done:
                    continue
                if skip_after_failures and (spec.name, cell.size, cell.density) in dead:
                    row = summarise(cell, spec.name, [])
                    row["skipped"] = "solved none of a smaller team"
                    bar.update(instances)
                else:
                    insts = insts or cell_instances(cell, instances, seed)
                    results = pool.run(spec.name, insts) if pool else (spec.run(i, k) for k, i in enumerate(insts))
                    runs = []
                    for result in results:
                        runs.append(result)
                        bar.update(1)
                        bar.set_postfix(cell=cell.key, planner=spec.name)
                    row = summarise(cell, spec.name, runs)
                    if row["success"] == 0.0:
                        dead.add((spec.name, cell.size, cell.density))
                doc["results"].append(row)
                with write_atomic(out) as tmp:
                    tmp.write_text(json.dumps(doc, indent=1))
    finally:
        if pool is not None:
            pool.close()
    bar.close()
    return doc


def print_table(doc: dict) -> None:
    rows = doc["results"]
    planners = list(dict.fromkeys(r["planner"] for r in rows))
    cells = list(dict.fromkeys(r["cell"] for r in rows))
    by = {(r["cell"], r["planner"]): r for r in rows}
    head = f"{'cell (side/density/agents)':<28}" + "".join(f"{p:>16}" for p in planners) + f"{'paper PRIMAL':>14}"
    print(head)
    print("-" * len(head))
    for c in cells:
        size, density, agents = c.split("/")
        paper = paper_results.PRIMAL_SUCCESS.get((int(size), float(density)), {}).get(int(agents))
        pct = lambda v: "" if v is None else f"{100 * v:.0f}%"  # noqa: E731
        line = f"{c:<28}"
        for p in planners:
            r = by.get((c, p))
            ci = None if r is None or not r["instances"] else success_interval(r)
            text = pct(None if r is None else r["success"]) + (f" ({100 * ci[0]:.0f}-{100 * ci[1]:.0f})" if ci else "")
            line += f"{text:>16}"
        line += f"{pct(paper):>14}"
        print(line)
    print("success (95% Wilson interval over the cell's instances); paper: read off its plots, about +-3 points")


def plot_study(doc: dict, path: str | os.PathLike) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = doc["results"]
    groups = list(dict.fromkeys((r["size"], r["density"]) for r in rows))
    cols = min(4, len(groups))
    nrows = (len(groups) + cols - 1) // cols
    fig, axes = plt.subplots(nrows, cols, figsize=(4.2 * cols, 3.4 * nrows), squeeze=False)
    for ax, (size, density) in zip(axes.flat, groups):
        for planner in dict.fromkeys(r["planner"] for r in rows):
            mine = sorted(
                (r for r in rows if (r["size"], r["density"], r["planner"]) == (size, density, planner)),
                key=lambda r: r["agents"],
            )
            if mine:
                ci = [success_interval(r) if r["instances"] else (r["success"],) * 2 for r in mine]
                ys = [r["success"] for r in mine]
                err = [[y - c[0] for y, c in zip(ys, ci)], [c[1] - y for y, c in zip(ys, ci)]]
                ax.errorbar([r["agents"] for r in mine], ys, yerr=err, marker="o", capsize=3, label=planner)
        paper = paper_results.PRIMAL_SUCCESS.get((size, density))
        if paper:
            ax.plot(list(paper), list(paper.values()), "k--", marker="x", label="PRIMAL (paper)")
        ax.set_xscale("log", base=2)
        ax.set_ylim(-0.03, 1.03)
        ax.set_title(f"{size}x{size}, density {density:g}")
        ax.set_xlabel("agents")
        ax.set_ylabel("success")
        ax.legend(fontsize=7)
    for ax in list(axes.flat)[len(groups) :]:
        ax.axis("off")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def add_arguments(p) -> None:
    p.add_argument(
        "--cells",
        default="quick",
        help="'quick' (CI subset), 'paper' (the whole study) or SIZE:DENSITY:N[,N...];... (default: quick)",
    )
    from .policy.decision_rule import FIELDS

    p.add_argument(
        "--planners",
        default="primal,odrm:10",
        help=(
            "comma-separated: primal[:FIELD=VALUE,...] (the model's decision rule with the fields named changed; "
            f"fields {', '.join(FIELDS)}; VALUE none switches an optional setting off; "
            "e.g. primal:mode=sample,goal_radius=none), "
            "primal-sample, cbs, odrm:E, lacam, prioritized (default: primal,odrm:10)"
        ),
    )
    p.add_argument("--instances", type=int, default=20, help="instances per cell (default 20)")
    p.add_argument("--model", help="model file (default: the shipped model)")
    p.add_argument("--seed", type=int, default=0, help="seed of the instances and of sampled decisions")
    p.add_argument(
        "--cbs-time-limit",
        type=float,
        default=paper_results.TIMEOUTS_S["cbs"],
        help="seconds per CBS instance (paper: 300)",
    )
    p.add_argument(
        "--odrm-time-limit",
        type=float,
        default=paper_results.TIMEOUTS_S["odrm"],
        help="seconds per ODrM* instance (paper: 60)",
    )
    p.add_argument("--out", default="eval.json", help="results JSON (rewritten after every cell)")
    p.add_argument("--plot", help="PNG of success against team size, with the paper's numbers")
    p.add_argument("--resume", action="store_true", help="skip cells already in --out")
    p.add_argument(
        "--workers",
        type=int,
        default=0,
        metavar="N",
        help="run each cell's instances on N Ray workers (default 0: in this process, without Ray); "
        "the same results, but for the runtimes",
    )
    p.add_argument(
        "--ray-address",
        metavar="ADDRESS",
        help="with --workers: the Ray cluster to use (HOST:PORT, as `ray start --head` prints; "
        "default: a local Ray with N CPUs, stopped at the end)",
    )
    p.add_argument("--no-progress", action="store_true")


def run(args) -> int:
    if args.instances < 1:
        raise InputError("--instances", "must be at least 1")
    if args.workers < 0:
        raise InputError("--workers", f"must be >= 0, got {args.workers}")
    if args.ray_address and not args.workers:
        raise InputError("--ray-address", "needs --workers N")
    cells = parse_cells(args.cells)
    doc = run_study(
        cells,
        split_planners(args.planners),
        args.instances,
        args.out,
        model=args.model,
        seed=args.seed,
        time_limits={
            "cbs": args.cbs_time_limit,
            "odrm": args.odrm_time_limit,
            "prioritized": args.odrm_time_limit,
            "lacam": args.odrm_time_limit,
        },
        resume=args.resume,
        progress=not args.no_progress,
        workers=args.workers,
        ray_address=args.ray_address,
    )
    print_table(doc)
    if args.plot:
        plot_study(doc, args.plot)
        print(f"plot: {args.plot}")
    print(f"results: {args.out}")
    return 0
