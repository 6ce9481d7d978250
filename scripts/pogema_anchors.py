"""Extract the POGEMA benchmark's lifelong (LMAPF) anchors, per instance, from its raw data.

    git clone https://github.com/CognitiveAISystems/pogema-benchmark && git -C pogema-benchmark checkout 3303133
    python scripts/pogema_anchors.py --raw-data pogema-benchmark/raw_data_LMAPF

Writes ``scripts/pogema_lmapf_anchors.json``: one row per run of RHCR and Follower on the random, maze,
warehouse and MovingAI-city maps (map name, environment seed, team size, throughput), the runs
``scripts/pogema_instances.py --lifelong`` remakes as task files (it records each file's map name, seed and
team size under ``pogema``), so ``scripts/bench_lifelong.py`` compares on the same instances.  The
repository's latest commit holds only a README; 3303133 is the last with the data.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import yaml

FOLDERS = ("01-random", "02-mazes", "03-warehouse", "04-movingai")
ALGORITHMS = ("RHCR", "Follower")
OUT = Path(__file__).with_name("pogema_lmapf_anchors.json")


def fixed_values(config: Path) -> dict:
    """The environment settings a folder's runs share (those that are not a grid search)."""
    env = yaml.safe_load(config.read_text())["environment"]
    return {k: v for k, v in env.items() if k in ("map_name", "seed") and not isinstance(v, dict)}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--raw-data", required=True, help="the raw_data_LMAPF folder of a pogema-benchmark checkout")
    p.add_argument("--out", default=str(OUT), help=f"file to write (default {OUT.name} beside this script)")
    args = p.parse_args()
    raw = Path(args.raw_data)
    rows = []
    for folder in FOLDERS:
        config = raw / folder / f"{folder}.yaml"
        if not config.is_file():
            print(f"pogema_anchors: {config}: missing (is {raw} the raw_data_LMAPF folder?)", file=sys.stderr)
            return 2
        shared = fixed_values(config)
        for algorithm in ALGORITHMS:
            for run in json.loads((raw / folder / f"{algorithm}.json").read_text()):
                where = {**shared, **run["env_grid_search"]}
                rows.append(
                    [
                        where["map_name"],
                        int(where["seed"]),
                        int(where["num_agents"]),
                        algorithm,
                        run["metrics"]["avg_throughput"],
                    ]
                )
    head = {
        "source": "POGEMA benchmark raw data, raw_data_LMAPF (github.com/CognitiveAISystems/pogema-benchmark, 3303133)",
        "columns": ["map_name", "seed", "num_agents", "algorithm", "throughput"],
    }
    lines = ",\n".join(json.dumps(r) for r in sorted(rows))  # a run a line: diffs stay readable
    Path(args.out).write_text(json.dumps(head)[:-1] + ', "rows": [\n' + lines + "\n]}\n")
    print(f"pogema_anchors: {len(rows)} runs -> {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
