"""``fleet_bringup``: a whole scene with one command, stopped cleanly.

Starts ``sim_node`` and one ``planner_node`` process per robot (as on real
robots), or one batched ``fleet_planner_node`` with ``--fleet-planner``;
waits for the sim to end its episode, then stops the planners.  Ctrl-C
(SIGINT) or SIGTERM stops every child (SIGINT, then SIGKILL after a grace
period); children also get SIGTERM should this process die.  Exits 0 once
the scene ran, solved or not; the summary is the sim's (``--summary``).

    fleet_bringup --map maps/random-20-30.map --scen maps/random-20-30.scen --agents 8 --summary out.json

The ROS environment (ROS_DOMAIN_ID, discovery range) is the caller's.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time

from primal.errors import InputError
from primal.fleet import robots_from_scen
from primal.occupancy import load_map

# SIGINT lets rclpy shut down and release its shared memory; past this, SIGKILL.
STOP_GRACE_S = 5.0
POLL_S = 0.1


def node_parameters(map_path: str, scen_path: str, agents: int = 0, *, fleet_planner: bool = False,
                    max_steps: int = 256, seed: int = 0, model_path: str = "", decision_mode: str = "",
                    summary_path: str = "", event_log_path: str = "", step_timeout_s: float = 1.0,
                    wait_for_planners_s: float = 60.0) -> dict[str, dict]:
    """``{node name: parameters}`` of every node of a scene; the scene is checked first (InputError).

    Shared by ``fleet_bringup`` and ``launch/fleet.launch.py``.  Planner nodes
    are named ``planner_<robot_id>``.
    """
    specs = robots_from_scen(scen_path, load_map(map_path).grid, agents or None)
    ids = [s.robot_id for s in specs]
    policy = {"model_path": model_path, "decision_mode": decision_mode, "seed": seed}
    nodes = {"sim_node": {
        "map_path": os.path.abspath(map_path), "scen_path": os.path.abspath(scen_path), "agents": len(ids),
        "seed": seed, "max_steps": max_steps, "summary_path": summary_path, "event_log_path": event_log_path,
        "step_timeout_s": float(step_timeout_s), "wait_for_planners_s": float(wait_for_planners_s),
    }}
    if fleet_planner:
        nodes["fleet_planner_node"] = {"robot_ids": ids, **policy}
    else:
        nodes.update({f"planner_{rid}": {"robot_id": rid, **policy} for rid in ids})
    return nodes


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="fleet_bringup", description="Run a PRIMAL fleet scene: sim node and planners.")
    p.add_argument("--map", required=True, help="MovingAI .map or Nav2 map .yaml")
    p.add_argument("--scen", required=True, help="MovingAI .scen with the robots' starts and goals")
    p.add_argument("--agents", type=int, default=0, metavar="N", help="the scenario's first N agents (default: all)")
    p.add_argument("--physical", type=int, default=0, metavar="K", help="K of the robots are physical AGVs")
    p.add_argument("--max-steps", type=int, default=256, metavar="T", help="episode length cap (default 256)")
    p.add_argument("--seed", type=int, default=0, metavar="K", help="seed of the sim's move order and sampled decisions")
    p.add_argument("--summary", metavar="OUT.json", help="write the sim's episode summary here")
    p.add_argument("--rrd", metavar="OUT.rrd", help="Rerun recording (not built yet: accepted and ignored)")
    p.add_argument("--headless", action="store_true", help="no viewer (the only mode so far)")
    p.add_argument("--fleet-planner", action="store_true", help="one batched fleet planner instead of one per robot")
    p.add_argument("--model", default="", metavar="PATH", help="model file (default: the shipped model)")
    p.add_argument("--decision-mode", choices=("greedy", "sample"), default="",
                   help="default: the model's own, else greedy")
    p.add_argument("--step-timeout", type=float, default=1.0, metavar="S", help="longest wait for a step's moves")
    p.add_argument("--wait-for-planners", type=float, default=60.0, metavar="S",
                   help="longest wait for every planner's first move")
    p.add_argument("--event-log", default="", metavar="OUT.jsonl", help="the sim's per-step event log")
    return p


def _executable(package: str, name: str) -> str:
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix

    try:
        path = os.path.join(get_package_prefix(package), "lib", package, name)
    except PackageNotFoundError:
        raise InputError(package, "package not found: source scripts/env.sh (or install/setup.bash) first") from None
    if not os.access(path, os.X_OK):
        raise InputError(path, "executable missing: rebuild with scripts/setup.sh")
    return path


def _die_with_parent() -> None:
    # Linux: the child gets SIGTERM when fleet_bringup dies, even by SIGKILL, so no node outlives it.
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def _stop(procs: dict[str, subprocess.Popen], first_wait_s: float = 0.0) -> list[str]:
    """Stop every child: a moment to exit by itself, SIGINT, then SIGKILL; returns the names killed."""
    deadline = time.monotonic() + first_wait_s
    while time.monotonic() < deadline and any(p.poll() is None for p in procs.values()):
        time.sleep(POLL_S)
    for p in procs.values():
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    deadline = time.monotonic() + STOP_GRACE_S
    killed = []
    for name, p in procs.items():
        try:
            p.wait(timeout=max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
            killed.append(name)
    if killed:
        fastdds = os.path.join(os.path.dirname(sys.executable), "fastdds")
        if os.access(fastdds, os.X_OK):
            subprocess.run([fastdds, "shm", "clean"], capture_output=True, timeout=30, check=False)
    return killed


def say(msg: str) -> None:
    print(f"fleet_bringup: {msg}", flush=True)


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    if args.physical:
        say("physical robots come with the agv_bridge (not built yet)")
        return 2
    if args.rrd:
        say(f"note: --rrd {args.rrd} ignored: the Rerun recording comes with the viewer (not built yet)")
    for name in ("agents", "max_steps"):
        if getattr(args, name) < 0:
            say(f"error: --{name.replace('_', '-')} must be >= 0")
            return 2

    with tempfile.TemporaryDirectory(prefix="fleet_bringup-") as tmp:
        summary_path = os.path.abspath(args.summary) if args.summary else os.path.join(tmp, "summary.json")
        try:
            nodes = node_parameters(
                args.map, args.scen, args.agents, fleet_planner=args.fleet_planner, max_steps=args.max_steps,
                seed=args.seed, model_path=os.path.abspath(args.model) if args.model else "",
                decision_mode=args.decision_mode, summary_path=summary_path,
                event_log_path=os.path.abspath(args.event_log) if args.event_log else "",
                step_timeout_s=args.step_timeout, wait_for_planners_s=args.wait_for_planners)
            sim_exe = _executable("primal_sim", "sim_node")
            planner_exe = _executable("primal_planner", "fleet_planner_node" if args.fleet_planner else "planner_node")
        except InputError as e:
            say(f"error: {e}")
            return 2
        import yaml

        params_file = os.path.join(tmp, "params.yaml")
        with open(params_file, "w", encoding="utf-8") as f:
            yaml.safe_dump({name: {"ros__parameters": p} for name, p in nodes.items()}, f)

        stop_signal = []
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda signum, frame: stop_signal.append(signum))

        def start(exe: str, node_name: str) -> subprocess.Popen:
            cmd = [exe, "--ros-args", "-r", f"__node:={node_name}", "--params-file", params_file]
            return subprocess.Popen(cmd, stdin=subprocess.DEVNULL, preexec_fn=_die_with_parent)

        planners = {name: start(planner_exe, name) for name in nodes if name != "sim_node"}
        procs = dict(planners)
        procs["sim_node"] = sim = start(sim_exe, "sim_node")
        say(f"started sim_node and {len(planners)} planner process(es) for {nodes['sim_node']['agents']} robots")

        while sim.poll() is None:
            if stop_signal:
                say("interrupted: stopping the scene")
                _stop(procs, first_wait_s=1.0)
                return 130
            dead = [name for name, p in planners.items() if p.poll() is not None]
            if dead:
                say(f"error: {dead[0]} exited with status {planners[dead[0]].returncode}; stopping the scene")
                _stop(procs)
                return 1
            time.sleep(POLL_S)
        _stop(procs)
        if sim.returncode != 0:
            say(f"error: sim_node exited with status {sim.returncode}")
            return 1
        try:
            with open(summary_path, encoding="utf-8") as f:
                summary = json.load(f)
        except (OSError, json.JSONDecodeError) as e:
            say(f"error: no summary from sim_node ({e})")
            return 1
        say(f"{'solved' if summary['solved'] else 'not solved'} after {summary['steps']} steps: "
            f"{summary['on_goal']}/{summary['num_robots']} robots on goal"
            + (f"; summary {summary_path}" if args.summary else ""))
        return 0


if __name__ == "__main__":
    sys.exit(main())
