"""Write MovingAI instances made by POGEMA's own generators (the POGEMA benchmark's map kinds).

Runs in a venv of its own with pogema and pogema-toolbox (their pins clash with the project's numpy):

    python3.11 -m venv .venv-pogema && .venv-pogema/bin/pip install pogema==1.4.0 pogema-toolbox==0.1.1
    .venv-pogema/bin/python scripts/pogema_instances.py --out data/crowds

Map kinds, as the benchmark makes them: ``random`` (17-21 cells a side, density 0.1-0.3;
validation seeds 0..), ``mazes`` (the toolbox's maze generator at the benchmark's 17-21 cells a side, same seeds)
and ``warehouse`` (the toolbox's warehouse with wall width 10: starts on the side bays, goals beside the shelves).
Starts and goals come from a POGEMA environment reset with the instance's seed.  Each instance is
``KIND-AGENTS-SEED.map`` and ``.scen`` (MovingAI; x the column, y the row from the top).

With ``--lifelong`` the environment is POGEMA's lifelong one and each instance is ``KIND-AGENTS-K.map``
and ``.tasks.json`` (``primal lifelong --tasks``): every agent's start and the sequence of goals POGEMA's
own per-agent generators hand out (``get_lifelong_targets_xy``), long enough for the episode, which is
POGEMA's lifelong horizon for the kind (``--steps`` overrides it).  As the POGEMA benchmark's lifelong
runs: random and mazes instance K is map K (the generators above make the benchmark's validation maps
exactly) under environment seed 0; warehouse instance K is seed K on one map.

``--maps FILE.yaml`` takes named maps from a POGEMA maps file (name: map text, as MAPF-GPT's
``eval_configs/*/maps.yaml``): ``wfi_warehouse`` (the benchmark's 33x46 warehouse) replaces the
toolbox's for ``warehouse``, and ``cities`` takes the MovingAI city maps (64x64), each city's first
map first.  Give it once per file (``--maps 03-warehouse.yaml --maps 04-movingai.yaml``).  The files
the benchmark's runs loaded are also its repository's ``algorithms/experiments/*/maps.yaml``; the
warehouse copy under ``raw_data_LMAPF`` marks the start bays and goal cells the other way round.

Each task file records the benchmark run it remakes (``pogema``: map name, environment seed, team
size), which ``scripts/bench_lifelong.py`` looks up in ``scripts/pogema_lmapf_anchors.json``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import yaml
from pogema import GridConfig, pogema_v0
from pogema_toolbox.generators.maze_generator import MazeGenerator, MazeRangeSettings
from pogema_toolbox.generators.random_generator import MapRangeSettings, generate_map
from pogema_toolbox.generators.warehouse_generator import WarehouseConfig, generate_wfi_warehouse

# The benchmark's mazes are about 21x21 (the toolbox's defaults make 7-11 cells a side).
MAZES = MazeRangeSettings(width_min=17, width_max=21, height_min=17, height_max=21)
DEFAULT_CELLS = "random:16,random:32,random:64,mazes:16,mazes:32,mazes:64,warehouse:64,warehouse:128"
LIFELONG_CELLS = "random:32,random:64,mazes:32,mazes:64,warehouse:128"
MAX_SKIPPED = 50  # maps without a placement before a cell is given up (the warehouse's bays hold fewer than 192)
LIFELONG_STEPS = {"random": 256, "mazes": 128, "warehouse": 256, "cities": 256}  # the benchmark's lifelong horizons
NAMED = ("validation-", "wfi_warehouse")  # names in a maps file that are not MovingAI cities


def make_map(kind: str, seed: int, named: dict[str, str]) -> tuple[str, str]:
    """The map of instance ``seed`` of ``kind``: its name in the POGEMA benchmark and its text."""
    if kind == "warehouse":
        if "wfi_warehouse" in named:
            return "wfi_warehouse", named["wfi_warehouse"]
        return "toolbox-warehouse", generate_wfi_warehouse(WarehouseConfig(wall_width=10))
    if kind == "cities":
        # every city's first map, then every city's second...: the first instances span the cities
        cities = sorted((n for n in named if not n.startswith(NAMED)), key=lambda n: (n.rsplit("_", 1)[1], n))
        if seed >= len(cities):
            raise SystemExit(f"pogema_instances: {len(cities)} city maps given (--maps), instance {seed} asked for")
        return cities[seed], named[cities[seed]]
    if kind == "random":
        return f"validation-random-seed-{seed:03d}", generate_map(MapRangeSettings().sample(seed))
    if kind == "mazes":
        return f"validation-mazes-seed-{seed:03d}", MazeGenerator.generate_maze(**MAZES.sample(seed))
    raise SystemExit(f"pogema_instances: unknown map kind {kind!r} (random, mazes, warehouse, cities with --maps)")


def starts_and_goals(map_str: str, agents: int, seed: int, lifelong_steps: int | None = None):
    """Obstacles (bool [row, col]) and the agents' (row, col) starts and goals from a reset POGEMA env; with
    ``lifelong_steps``, each agent's goal sequence for a lifelong episode that long."""
    cfg = GridConfig(
        map=map_str,
        num_agents=agents,
        seed=seed,
        max_episode_steps=lifelong_steps or 128,
        obs_radius=5,
        on_target="restart" if lifelong_steps else "nothing",
    )
    env = pogema_v0(grid_config=cfg)
    env.reset(seed=seed)
    grid = env.unwrapped.grid
    obstacles = np.asarray(grid.get_obstacles(ignore_borders=True), dtype=bool)
    starts = grid.get_agents_xy(ignore_borders=True)
    if lifelong_steps:
        return obstacles, starts, env.unwrapped.get_lifelong_targets_xy(ignore_borders=True)
    return obstacles, starts, grid.get_targets_xy(ignore_borders=True)


def write_map(out: Path, name: str, obstacles: np.ndarray) -> None:
    h, w = obstacles.shape
    rows = ["".join("@" if b else "." for b in row) for row in obstacles]
    (out / f"{name}.map").write_text(f"type octile\nheight {h}\nwidth {w}\nmap\n" + "\n".join(rows) + "\n")


def write_tasks(out: Path, name: str, steps: int, starts, sequences, benchmark: dict) -> None:
    doc = {
        "map": f"{name}.map",
        "max_steps": steps,
        "source": "POGEMA 1.4.0 lifelong (on_target=restart), get_lifelong_targets_xy",
        "pogema": benchmark,
        "agents": [
            {"start": [int(c), int(r)], "goals": [[int(gc), int(gr)] for gr, gc in seq]}
            for (r, c), seq in zip(starts, sequences)
        ],
    }
    (out / f"{name}.tasks.json").write_text(json.dumps(doc) + "\n")


def write_instance(out: Path, name: str, obstacles: np.ndarray, starts, goals) -> None:
    write_map(out, name, obstacles)
    h, w = obstacles.shape
    lines = ["version 1"]
    for (sr, sc), (gr, gc) in zip(starts, goals):
        lines.append(f"0\t{name}.map\t{w}\t{h}\t{sc}\t{sr}\t{gc}\t{gr}\t0")
    (out / f"{name}.scen").write_text("\n".join(lines) + "\n")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", required=True, help="folder to write the instances to")
    p.add_argument("--cells", help=f"KIND:AGENTS,... (default {DEFAULT_CELLS}; with --lifelong {LIFELONG_CELLS})")
    p.add_argument("--lifelong", action="store_true", help="lifelong instances: task files of goal sequences")
    p.add_argument("--steps", type=int, help="--lifelong: episode length (default: POGEMA's for the map kind)")
    p.add_argument(
        "--instances", type=int, default=8, help="instances per cell (the first N seeds POGEMA can place the team on)"
    )
    p.add_argument("--maps", action="append", default=[], help="a POGEMA maps file (name: map), for named maps")
    args = p.parse_args()
    named: dict[str, str] = {}
    for f in args.maps:
        named.update(yaml.safe_load(Path(f).read_text()))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cells = args.cells or (LIFELONG_CELLS if args.lifelong else DEFAULT_CELLS)
    for cell in cells.split(","):
        kind, agents = cell.split(":")
        steps = (args.steps or LIFELONG_STEPS[kind]) if args.lifelong else None
        made, seed, skipped = 0, 0, []
        while made < args.instances:
            name = f"{kind}-{int(agents)}-{seed}"
            try:
                # the benchmark's lifelong runs: seed 0 on each random or maze map, seeds 0.. on the one warehouse
                env_seed = 0 if steps and kind != "warehouse" else seed
                map_name, map_str = make_map(kind, seed, named)
                obstacles, starts, goals = starts_and_goals(map_str, int(agents), env_seed, steps)
            except OverflowError:  # POGEMA found no placement for this many agents on this map
                skipped.append(seed)
                if len(skipped) >= MAX_SKIPPED:
                    raise SystemExit(f"pogema_instances: no placement for {cell} on {MAX_SKIPPED} maps") from None
            else:
                if steps:
                    write_map(out, name, obstacles)
                    # the run of the benchmark's raw data this instance remakes (scripts/bench_lifelong.py)
                    benchmark = {"map_name": map_name, "seed": env_seed, "num_agents": int(agents)}
                    write_tasks(out, name, steps, starts, goals, benchmark)
                else:
                    write_instance(out, name, obstacles, starts, goals)
                made += 1
            seed += 1
        note = f" (seeds {skipped} skipped: no placement)" if skipped else ""
        print(f"{kind}:{agents}: {made} instances -> {out}{note}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
