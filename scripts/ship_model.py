#!/usr/bin/env python3
"""Copy a training run's current weights into models/ as the shipped model.

    python scripts/ship_model.py RUN_DIR [--decision-mode sample] [--action-filter valid] [--temperature 1] [--temperature-clear 0.5] [--temperature-goal 0.2] [--yield-blocking 0.2] [--goal-radius 1] [--average-rounds 250:400] [--name primal]

Writes models/<name>.safetensors (weights + network/observation config + the
decision mode the planners should use by default + where it came from),
models/<name>.config.yaml (the full training config) and
models/<name>.curves.png (the run's training curves).  The model card
(models/MODEL_CARD.md) is written by hand from `primal eval` output.
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

from primal.policy.model_io import average_models, load_model, save_model

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run_dir", type=Path)
    ap.add_argument("--decision-mode", choices=("greedy", "sample"), default="greedy")
    ap.add_argument("--action-filter", choices=("none", "valid"), default="none", help="the planners' default: none (the paper's test rule) or valid")
    ap.add_argument("--temperature", type=float, default=1.0,
                    help="sampling temperature the planners use by default, in (0, 1] (1: the policy's own distribution)")
    ap.add_argument("--temperature-clear", type=float,
                    help="temperature of an agent with no obstacle in view (open floor), in (0, 1] (default: --temperature)")
    ap.add_argument("--temperature-goal", type=float,
                    help="temperature of an agent on its own goal, in (0, 1] (default: the one its view gives)")
    ap.add_argument("--yield-blocking", type=float,
                    help="an agent on its goal whose blocking prediction is above this, in (0, 1), gives way (default: off)")
    ap.add_argument("--goal-radius", type=int,
                    help="--temperature-goal holds only while no agent off its goal is within this many steps, 1 to 4 (default: always)")
    ap.add_argument("--yield-passage", action="store_true",
                    help="an agent on its goal that holds the one passage in its view between an agent off its goal and a free goal gives way")
    ap.add_argument("--average-rounds", metavar="FIRST:LAST",
                    help="ship the mean weights of the run's snapshots (RUN/snapshots, keep_snapshots: true) of rounds FIRST..LAST")
    ap.add_argument("--name", default="primal")
    ap.add_argument("--out", type=Path, default=ROOT / "models", help="folder to write to (default: models/)")
    args = ap.parse_args()
    if args.average_rounds:
        try:
            first, last = (int(v) for v in args.average_rounds.split(":"))
        except ValueError:
            ap.error(f"--average-rounds takes FIRST:LAST, got {args.average_rounds!r}")
        files = sorted(f for f in (args.run_dir / "snapshots").glob("round-*.safetensors") if first <= int(f.stem[6:]) <= last)
        if not files:
            ap.error(f"no snapshots of rounds {first}-{last} in {args.run_dir / 'snapshots'}")
        net, meta = average_models(files)
    else:
        net, meta = load_model(args.run_dir / "model.safetensors")
    meta["decision_mode"] = args.decision_mode
    meta["action_filter"] = args.action_filter
    clear = args.temperature if args.temperature_clear is None else args.temperature_clear
    for flag, value in (("--temperature", args.temperature), ("--temperature-clear", clear), ("--temperature-goal", args.temperature_goal)):
        if value is not None and not 0 < value <= 1:
            ap.error(f"{flag} must be in (0, 1], got {value}")
    meta["temperature"], meta["temperature_clear"] = args.temperature, clear
    if args.temperature_goal is not None:
        meta["temperature_goal"] = args.temperature_goal
    if args.yield_blocking is not None:
        if not 0 < args.yield_blocking < 1:
            ap.error(f"--yield-blocking must be in (0, 1), got {args.yield_blocking}")
        meta["yield_blocking"] = args.yield_blocking
    if args.goal_radius is not None:
        if args.temperature_goal is None or not 1 <= args.goal_radius <= 4:
            ap.error(f"--goal-radius takes 1 to 4 steps (inside the view) and needs --temperature-goal, got {args.goal_radius}")
        meta["goal_radius"] = args.goal_radius
    if args.yield_passage:
        meta["yield_passage"] = True
    out = args.out
    out.mkdir(exist_ok=True)
    save_model(out / f"{args.name}.safetensors", net, {k: v for k, v in meta.items() if k != "net"})
    shutil.copy(args.run_dir / "config.yaml", out / f"{args.name}.config.yaml")
    if (args.run_dir / "curves.png").exists():
        shutil.copy(args.run_dir / "curves.png", out / f"{args.name}.curves.png")
    averaged = f", the mean of rounds {meta['averaged_rounds']}" if args.average_rounds else ""
    print(f"shipped {args.run_dir} (round {meta['training']['round']}{averaged}, {meta['training']['episodes']} episodes) as {out / args.name}.safetensors, decision mode {args.decision_mode}, action filter {args.action_filter}, temperature {args.temperature} (clear view {clear}, on goal {args.temperature_goal or 'as its view'}{f' while settled within {args.goal_radius}' if args.goal_radius else ''}), yield_blocking {args.yield_blocking}, yield_passage {args.yield_passage}")


if __name__ == "__main__":
    main()
