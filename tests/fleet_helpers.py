"""Shared by the fleet tests: a small untrained model file, and scenes written to tmp_path."""

from __future__ import annotations

from pathlib import Path

DATA = Path(__file__).parent / "data"
INSTALL = Path(__file__).resolve().parents[1] / "ros_ws" / "install"


# The deterministic stand-in for the policy (the planners' ``planner`` pibt) and the sim's step resolution that
# makes its asks PIBT: tests of the fleet's infrastructure use them, so no model, shipped or retrained, decides
# whether they pass.
STAND_IN_PLANNER = "planner:=pibt"
STAND_IN_SIM = "step_resolution:=shield"
STAND_IN_BRINGUP = ("--planner", "pibt")


def executable(package: str, name: str) -> Path:
    """A console script as colcon installs it (where `ros2 run` looks)."""
    return INSTALL / package / "lib" / package / name


def share(package: str, *parts: str) -> Path:
    return INSTALL.joinpath(package, "share", package, *parts)


def write_tiny_model(path, decision_mode: str | None = None, seed: int = 0) -> Path:
    """An untrained small PRIMAL net: enough to check plumbing (its moves are arbitrary, but reproducible)."""
    import torch

    from primal.policy.model_io import save_model
    from primal.policy.network import NetConfig, PrimalNet

    torch.manual_seed(seed)
    net = PrimalNet(NetConfig(conv1=8, conv2=16, goal_features=4, hidden=32, lstm=32, distance_scale=20.0))
    extra = {"observation": {"distance_cap": 75.0, "fov": 10}}
    if decision_mode:
        extra["decision_mode"] = decision_mode
    save_model(path, net, extra)
    return Path(path)


def assert_each_fails_in_one_line(ros_processes, command, runs, name: str, timeout: float = 60) -> None:
    """Start ``command + args`` for each ``(args, message)`` of ``runs`` (all at once); each must exit 2
    with exactly one ERROR line, which contains ``message``."""
    from ros_helpers import wait_until

    procs = [ros_processes.start([*command, *args], name=name) for args, _ in runs]
    for proc, (_, message) in zip(procs, runs):
        wait_until(lambda proc=proc: proc.returncode is not None, f"{name} to exit", timeout=timeout)
        assert proc.returncode == 2, proc.describe()
        errors = [line for line in proc.stderr().splitlines() if "ERROR" in line]
        assert len(errors) == 1 and message in errors[0], proc.describe()


def core_scene(
    map_path,
    scen_path,
    agents: int,
    seed: int,
    mode: str,
    max_steps: int,
    step_resolution: str = "random_order",
    planner: str = "primal",
):
    """A scene run in the test process without ROS (:func:`primal.policy.fleet_decider.run_fleet`) with the
    shipped model, its shield model under the shield (``planner`` "pibt": the stand-in): the reference a run
    through the nodes must equal.  Returns (step events, summary)."""
    from primal.fleet import FleetSim, robots_from_scen
    from primal.occupancy import load_map
    from primal.policy.fleet_decider import DistanceDecider, FleetDecider, run_fleet
    from primal.policy.rollout import PolicyRunner

    grid = load_map(map_path).grid
    sim = FleetSim(grid, seed=seed, step_resolution=step_resolution)
    for s in robots_from_scen(scen_path, grid, agents):
        sim.add_robot(s.robot_id, s.cell, s.goal)
    if planner == "pibt":
        decider: FleetDecider | DistanceDecider = DistanceDecider()
    else:
        runner = PolicyRunner.from_file(None, mode, seed, shield=step_resolution == "shield")
        decider = FleetDecider(runner, step_resolution=step_resolution)
    summary = run_fleet(decider, sim, max_steps, source=planner)
    return [e for e in sim.pop_events() if e["event"] == "step"], summary


def run_bringup(ros_processes, out: Path, args: list, timeout: float, name: str = "fleet_bringup", while_running=None):
    """``fleet_bringup ARGS --summary OUT/summary.json --event-log OUT/events.jsonl`` to its end: it must exit 0,
    and every recorded step replay clean against the safety invariant, agreeing with the summary.
    ``while_running(process)`` is called once it started (to talk to the scene).
    Returns (process, summary, step events)."""
    import json

    from primal.eventlog import replay
    from ros_helpers import wait_until

    out.mkdir(parents=True, exist_ok=True)
    proc = ros_processes.start(
        [
            executable("primal_bringup", "fleet_bringup"),
            *args,
            "--summary",
            out / "summary.json",
            "--event-log",
            out / "events.jsonl",
        ],
        name=name,
    )
    if while_running is not None:
        while_running(proc)
    wait_until(lambda: proc.returncode is not None, f"{name} to finish", timeout=timeout)
    assert proc.returncode == 0, proc.describe()
    summary = json.loads((out / "summary.json").read_text())
    report = replay(out / "events.jsonl", out / "summary.json")
    assert report.violations == [] and report.steps == summary["steps"], report
    events = [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()]
    return proc, summary, [e for e in events if e["event"] == "step"]


def scene_args(map_path, scen_path, agents: int, max_steps: int, seed: int, mode: str, step_timeout_s: float) -> list:
    """fleet_bringup's arguments for a scene of the first ``agents`` robots of a scenario."""
    return [
        "--map",
        map_path,
        "--scen",
        scen_path,
        "--agents",
        str(agents),
        "--max-steps",
        str(max_steps),
        "--seed",
        str(seed),
        "--decision-mode",
        mode,
        "--step-timeout",
        str(step_timeout_s),
    ]
