"""``fleet_bringup``: a whole scene with one command, stopped cleanly.

Starts ``sim_node`` and one ``planner_node`` process per robot (as on real
robots; ``--planners-per-process K``: the per-robot planner nodes K to a
``planner_container`` process), or one batched ``fleet_planner_node`` with
``--fleet-planner``, and
with ``--rescue`` the ``rescue_planner`` (LaCAM takes over when the policy
stalls; should it die, the scene goes on: the sim hands its robots back after
``--rescue-timeout``); waits for the sim to end its episode, then stops the
planners.  Every child but ``fleet_viz`` is supervised: one that exits is
restarted after ``--respawn-delay`` (the sim from its own event log,
``resume_from``), at most ``--max-restarts`` times within ``--restart-window``,
then given up on (the scene goes on without it; without the sim it cannot, nor
after a lifelong sim's death, which cannot resume); the summary gets the record
(``supervision``).  ``--no-respawn``: any death stops the scene.  With
``--physical K`` the scenario's first K robots are physical: each gets an
``emulated_agv`` (the stand-in robot) and an ``agv_bridge``.  ``--join`` adds
robots through ``fleet/add_robot`` at a given step, each with its own planner.
``--rrd`` runs ``fleet_viz`` headless into a recording, stopped with SIGINT at
the end so the file is complete.  ``--tasks T.json`` runs a lifelong scene of a
task file's robots and goal sequences, ``--lifelong`` one with goals drawn for
the scenario's robots; ``--steps T`` is its length.  Ctrl-C (SIGINT) or SIGTERM
stops every child (SIGINT, then SIGKILL after a grace period); children also get
SIGTERM should this process die.  Exits 0 once the scene ran, solved or not; the
summary is the sim's, with ``supervision`` added (``--summary``).

    fleet_bringup --map maps/random-20-30.map --scen maps/random-20-30.scen --agents 8 --summary out.json
    fleet_bringup --map maps/random-20-30.map --tasks tasks.json --steps 128 --fleet-planner

The ROS environment (ROS_DOMAIN_ID, discovery range) is the caller's; where
the caller set no Fast DDS profile, the nodes get ``config/fastdds.xml``
(``DDS_PROFILE_ENV``), which keeps service answers from being dropped while
a caller is still being discovered.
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
from primal.files import write_atomic
from primal.fleet import STEP_RESOLUTIONS, robots_from_scen, scen_robot_ids
from primal.guidance import GUIDANCES
from primal.lifelong.tasks import read_tasks
from primal.occupancy import load_map
from primal_bringup.supervisor import EventLogTail, RespawnPolicy, Supervisor
from primal_ros.interface import grid_cell
from primal_ros.parameters import PLANNERS, RESCUE_PLANNER, SIM_NODE

RESCUE_NODE = "rescue_planner"
CONTAINER = "planner_container"
# Its processes' names: no planner_<robot_id> can start so.
CONTAINER_PREFIX = "planners_"
# A scene starts every planner process at once; each loads torch and the model, which on a busy machine takes
# longer than the sim's own default wait (SIM_NODE), so the bring-up gives its sim this long.
WAIT_FOR_PLANNERS_S = 60.0
# A scene's emulated AGVs run faster than emulated_agv's default, so that one cell takes about half a second.
AGV_SPEED = 2.0
AGV_LATENCY_S = 0.1
# rmw_fastrtps reads its XML profiles from the file this names.
DDS_PROFILE_ENV = "FASTRTPS_DEFAULT_PROFILES_FILE"
# SIGINT lets rclpy shut down and release its shared memory; past this, SIGKILL.
STOP_GRACE_S = 5.0
POLL_S = 0.1


def node_parameters(
    map_path: str,
    scen_path: str,
    agents: int = 0,
    *,
    fleet_planner: int = 0,
    planners_per_process: int = 1,
    max_steps: int = SIM_NODE["max_steps"].default,
    seed: int = 0,
    model_path: str = "",
    decision_mode: str = "",
    torch_threads: int | None = None,
    summary_path: str = "",
    event_log_path: str = "",
    step_timeout_s: float = SIM_NODE["step_timeout_s"].default,
    step_resolution: str = "",
    guidance: str = "",
    planner: str = "primal",
    wait_for_planners_s: float = WAIT_FOR_PLANNERS_S,
    rescue: bool = False,
    stall_steps: int = RESCUE_PLANNER["stall_steps"].default,
    rescue_timeout_s: float = SIM_NODE["rescue_timeout_s"].default,
    step_period_s: float = SIM_NODE["step_period_s"].default,
    physical: int = 0,
    agv_speed: float = AGV_SPEED,
    agv_latency_s: float = AGV_LATENCY_S,
    recorded: bool = False,
    tasks_path: str = "",
    lifelong: bool = False,
    lifelong_steps: int = 0,
) -> dict[str, dict]:
    """``{node name: parameters}`` of every node of a scene; the scene is checked first (InputError).

    Shared by ``fleet_bringup`` and ``launch/fleet.launch.py``.  Planner nodes
    are named ``planner_<robot_id>``; ``fleet_planner`` N >= 1 gives the robots to N batched
    ``fleet_planner_node`` processes instead, in N contiguous shares (``fleet_planner_node_<i>`` when
    N > 1; True is 1); with ``planners_per_process`` K > 1 they run K to a process, as
    ``planners_<i>`` entries (planner_container processes) (robots ``robot_ids``) whose parameters are their process's
    (:func:`container_arguments`).  With ``rescue`` a ``rescue_planner`` node joins them.
    The first ``physical`` robots get ``emulated_agv_<robot_id>`` and
    ``agv_bridge_<robot_id>`` nodes (executables: :func:`node_executable`).
    ``planner`` is the planners' (POLICY's ``planner``); ``step_resolution`` empty: ``shield`` for the ``pibt``
    planner (under which it is PIBT), else the sim's default; ``guidance`` empty: the sim's (congestion in a
    lifelong scene).
    With ``recorded`` the sim's step 1 waits for ``fleet_viz`` too (the recording starts at state 0).
    A lifelong scene takes its robots from ``tasks_path`` (in place of ``scen_path``), or, with
    ``lifelong``, draws goals for the scenario's; ``lifelong_steps`` 0: the sim's default length.
    """
    grid_map = load_map(map_path)
    if tasks_path:
        if scen_path or lifelong:
            raise InputError("--tasks", "the task file gives the robots and goals: not with --scen or --lifelong")
        starts = read_tasks(tasks_path, grid_map.grid).starts
        robots = list(zip(scen_robot_ids(len(starts)), starts))
    elif scen_path:
        robots = [(s.robot_id, s.cell) for s in robots_from_scen(scen_path, grid_map.grid, agents or None)]
    else:
        raise InputError("--scen", "a scene needs the robots of --scen or --tasks")
    ids = [rid for rid, _ in robots]
    if lifelong_steps and not (tasks_path or lifelong):
        raise InputError("--steps", "is the length of a lifelong scene: needs --tasks or --lifelong")
    if not 0 <= physical <= len(ids):
        raise InputError("--physical", f"{physical} physical robots asked for, the scene has {len(ids)}")
    if not planners_per_process >= 1:
        raise InputError("--planners-per-process", f"must be >= 1, got {planners_per_process}")
    if not 0 <= fleet_planner <= len(ids):
        raise InputError(
            "--fleet-planner", f"{fleet_planner} fleet planners asked for, the scene has {len(ids)} robots"
        )
    if fleet_planner and planners_per_process > 1:
        raise InputError("--planners-per-process", "groups per-robot planners: not with --fleet-planner")
    if planner not in PLANNERS:
        raise InputError("--planner", f"must be one of {', '.join(PLANNERS)}, got {planner!r}")
    if not step_resolution:
        step_resolution = "shield" if planner == "pibt" else SIM_NODE["step_resolution"].default
    if step_resolution not in STEP_RESOLUTIONS:
        raise InputError("--step-resolution", f"must be one of {', '.join(STEP_RESOLUTIONS)}, got {step_resolution!r}")
    if guidance and guidance not in GUIDANCES:
        raise InputError("--guidance", f"must be one of {', '.join(GUIDANCES)}, got {guidance!r}")
    policy = {
        "planner": planner,
        "model_path": model_path,
        "decision_mode": decision_mode,
        "seed": seed,
        "step_resolution": step_resolution,
    }
    if torch_threads is not None:
        if not torch_threads >= 0:
            raise InputError("--torch-threads", f"must be >= 0, got {torch_threads}")
        policy["torch_threads"] = torch_threads
    nodes = {
        "sim_node": {
            "map_path": os.path.abspath(map_path),
            **(
                {"tasks_path": os.path.abspath(tasks_path)}
                if tasks_path
                else {"scen_path": os.path.abspath(scen_path), "agents": len(ids)}
            ),
            "seed": seed,
            "step_resolution": step_resolution,
            "guidance": guidance,
            "max_steps": max_steps,
            "summary_path": summary_path,
            "event_log_path": event_log_path,
            "step_timeout_s": float(step_timeout_s),
            "wait_for_planners_s": float(wait_for_planners_s),
            "step_period_s": float(step_period_s),
            "rescue_timeout_s": float(rescue_timeout_s),
            # The fleet planner and the rescue send their moves on fleet/moves: no subscription per robot.
            "per_robot_moves": not fleet_planner,
        }
    }
    if lifelong:
        nodes["sim_node"].update(lifelong=True, lifelong_seed=seed)
    if tasks_path or lifelong:
        nodes["sim_node"]["lifelong_steps"] = lifelong_steps
    if physical:
        nodes["sim_node"]["physical_robots"] = ",".join(ids[:physical])
    if recorded:
        nodes["sim_node"]["wait_for_subscribers"] = "fleet_viz"
    for i, (rid, cell) in enumerate(robots[:physical]):
        nodes[f"emulated_agv_{rid}"] = {
            "robot_id": rid,
            **agv_start(cell, grid_map.resolution),
            "max_speed": float(agv_speed),
            "latency_s": float(agv_latency_s),
            "seed": seed + i,
        }
        nodes[f"agv_bridge_{rid}"] = {"robot_id": rid}
    if fleet_planner == 1:
        nodes["fleet_planner_node"] = {"robot_ids": ids, **policy}
    elif fleet_planner:
        # Contiguous shares of (nearly) equal size: each process decides its robots from the whole state.
        bounds = [len(ids) * i // fleet_planner for i in range(fleet_planner + 1)]
        nodes.update(
            {
                f"fleet_planner_node_{i}": {"robot_ids": ids[bounds[i] : bounds[i + 1]], **policy}
                for i in range(fleet_planner)
            }
        )
    elif planners_per_process > 1:
        k = planners_per_process
        nodes.update(
            {f"{CONTAINER_PREFIX}{i // k}": {"robot_ids": ids[i : i + k], **policy} for i in range(0, len(ids), k)}
        )
    else:
        nodes.update({f"planner_{rid}": {"robot_id": rid, **policy} for rid in ids})
    if rescue:
        nodes[RESCUE_NODE] = {"stall_steps": stall_steps, "max_steps": max_steps, "seed": seed}
        if tasks_path or lifelong:
            nodes[RESCUE_NODE]["lifelong"] = True
    return nodes


def agv_start(cell: tuple[int, int], resolution: float) -> dict[str, float]:
    """An emulated AGV's ``start_x``/``start_y`` parameters: the centre of its cell."""
    return {"start_x": (cell[0] + 0.5) * resolution, "start_y": (cell[1] + 0.5) * resolution}


# Node name prefix -> (package, executable); the rest are planner_<robot_id>.
_EXECUTABLES = {
    "sim_node": ("primal_sim", "sim_node"),
    "fleet_planner_node": ("primal_planner", "fleet_planner_node"),
    CONTAINER_PREFIX: ("primal_planner", CONTAINER),
    RESCUE_NODE: ("primal_planner", RESCUE_NODE),
    "emulated_agv_": ("primal_sim", "emulated_agv"),
    "agv_bridge_": ("primal_sim", "agv_bridge"),
}


def node_executable(node_name: str) -> tuple[str, str]:
    """The (package, executable) of a node of :func:`node_parameters`."""
    for prefix, exe in _EXECUTABLES.items():
        if node_name.startswith(prefix):
            return exe
    return ("primal_planner", "planner_node")


def planned_robots(nodes: dict[str, dict]) -> int:
    """How many robots the policy planners of :func:`node_parameters` decide for."""
    policy = {("primal_planner", exe) for exe in ("planner_node", CONTAINER, "fleet_planner_node")}
    return sum(
        len(p["robot_ids"]) if "robot_ids" in p else 1 for name, p in nodes.items() if node_executable(name) in policy
    )


def is_container(node_name: str) -> bool:
    return node_executable(node_name) == _EXECUTABLES[CONTAINER_PREFIX]


def container_arguments(node_name: str) -> list[str]:
    """The ROS arguments that name a planner_container process's own node.  Its parameters go to every node
    of the process (a ``/**`` section, or launch_ros's file for a node it does not name); a bare
    ``__node:=`` remap would rename all of them."""
    return ["-r", f"{CONTAINER}:__node:={node_name}"]


def parse_join(text: str) -> tuple[int, str, tuple[int, int], tuple[tuple[int, int], ...]]:
    """``ID:X,Y:GX,GY[:GX,GY...]@STEP`` -> (step, id, cell, goals)."""
    try:
        spec, step = text.split("@")
        rid, *cells = spec.split(":")
        (cx, cy), *goals = [tuple(int(v) for v in c.split(",")) for c in cells]
        if not goals or any(len(c) != 2 for c in [(cx, cy), *goals]):
            raise ValueError
        return int(step), rid, (cx, cy), tuple(goals)
    except ValueError:
        raise InputError(f"--join {text}", "expected ID:X,Y:GX,GY[:GX,GY...]@STEP") from None


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="fleet_bringup", description="Run a PRIMAL fleet scene: sim node and planners.")
    p.add_argument("--map", required=True, help="MovingAI .map or Nav2 map .yaml")
    p.add_argument("--scen", default="", help="MovingAI .scen with the robots' starts and goals")
    p.add_argument(
        "--tasks",
        default="",
        metavar="T.json",
        help="lifelong scene: the task file's robots and goal sequences (in place of --scen)",
    )
    p.add_argument("--lifelong", action="store_true", help="lifelong scene: goals drawn for the --scen robots (--seed)")
    steps = SIM_NODE["lifelong_steps"]
    p.add_argument("--steps", type=int, default=steps.default, metavar="T", help=steps.description)
    p.add_argument("--agents", type=int, default=0, metavar="N", help="the scenario's first N agents (default: all)")
    p.add_argument(
        "--physical",
        type=int,
        default=0,
        metavar="K",
        help="the first K robots are physical: an emulated_agv and an agv_bridge each",
    )
    p.add_argument("--agv-speed", type=float, default=AGV_SPEED, metavar="M/S", help="the emulated AGVs' speed limit")
    p.add_argument(
        "--join",
        action="append",
        default=[],
        metavar="ID:X,Y:GX,GY[:GX,GY...]@STEP",
        help="add a simulated robot at cell X,Y with goal GX,GY once the fleet reaches STEP; "
        "in a lifelong scene, further goals are appended to its queue (fleet/append_goals)",
    )
    p.add_argument(
        "--max-steps",
        type=int,
        default=SIM_NODE["max_steps"].default,
        metavar="T",
        help=f"episode length cap (default {SIM_NODE['max_steps'].default})",
    )
    p.add_argument(
        "--seed", type=int, default=0, metavar="K", help="seed of the sim's move order and sampled decisions"
    )
    p.add_argument("--summary", metavar="OUT.json", help="write the sim's episode summary here")
    p.add_argument("--rrd", metavar="OUT.rrd", help="write a Rerun recording of the run (fleet_viz, headless)")
    p.add_argument("--headless", action="store_true", help="no viewer window (the only mode)")
    p.add_argument(
        "--fleet-planner",
        type=int,
        nargs="?",
        const=1,
        default=0,
        metavar="N",
        help="batched fleet planners instead of one per robot: N processes (default 1), each for a share of the "
        "robots (one torch thread each unless --torch-threads)",
    )
    p.add_argument(
        "--planners-per-process",
        type=int,
        default=1,
        metavar="K",
        help="run the per-robot planner nodes K to a planner_container process (default 1: a process each)",
    )
    p.add_argument("--model", default="", metavar="PATH", help="model file (default: the shipped model)")
    p.add_argument(
        "--decision-mode", choices=("greedy", "sample"), default="", help="default: the model's own, else greedy"
    )
    p.add_argument(
        "--torch-threads",
        type=int,
        metavar="N",
        help="torch CPU threads of each planner process (default 1; 0: torch's default, every core): "
        "more than 1 pays only for the fleet planner on cores nothing else needs",
    )
    p.add_argument(
        "--step-timeout",
        type=float,
        default=SIM_NODE["step_timeout_s"].default,
        metavar="S",
        help="longest wait for a step's moves",
    )
    resolution = SIM_NODE["step_resolution"]
    p.add_argument(
        "--step-resolution",
        choices=STEP_RESOLUTIONS,
        default="",
        help=f"{resolution.description} (default shield with --planner pibt, else {resolution.default}); "
        "the planners decide to match",
    )
    p.add_argument(
        "--guidance",
        choices=GUIDANCES,
        default="",
        help="the shield's ranking: congestion (distances weighted by the traffic so far) or none (true distance); "
        "default congestion in a lifelong scene, else none",
    )
    p.add_argument(
        "--planner",
        choices=PLANNERS,
        default="primal",
        help="the robots' planner: primal (the learned policy, default) or pibt (a deterministic stand-in that needs "
        "no model: shortest-path asks, which the sim's shield resolves as plain PIBT)",
    )
    p.add_argument(
        "--step-period",
        type=float,
        default=SIM_NODE["step_period_s"].default,
        metavar="S",
        help=f"shortest time between two steps (a watchable pace; default {SIM_NODE['step_period_s'].default:g})",
    )
    p.add_argument(
        "--wait-for-planners",
        type=float,
        default=WAIT_FOR_PLANNERS_S,
        metavar="S",
        help=f"longest wait for every planner's first move (default {WAIT_FOR_PLANNERS_S:g})",
    )
    p.add_argument(
        "--rescue", action="store_true", help="run the rescue planner: LaCAM finishes the scene when the policy stalls"
    )
    stall, timeout = RESCUE_PLANNER["stall_steps"], SIM_NODE["rescue_timeout_s"]
    p.add_argument(
        "--stall-steps",
        type=int,
        default=stall.default,
        metavar="N",
        help=f"with --rescue: {stall.description} (default {stall.default})",
    )
    p.add_argument(
        "--rescue-timeout",
        type=float,
        default=timeout.default,
        metavar="S",
        help=f"{timeout.description} (default {timeout.default:g})",
    )
    p.add_argument("--event-log", default="", metavar="OUT.jsonl", help="the sim's per-step event log")
    respawn = RespawnPolicy()
    p.add_argument(
        "--no-respawn",
        action="store_true",
        help="fail fast: a planner, bridge or emulated robot that exits stops the scene (the sim's exit ends it)",
    )
    p.add_argument(
        "--respawn-delay",
        type=float,
        default=respawn.delay_s,
        metavar="S",
        help=f"wait this long before restarting a child that exited (default {respawn.delay_s:g})",
    )
    p.add_argument(
        "--max-restarts",
        type=int,
        default=respawn.max_restarts,
        metavar="N",
        help=f"restarts of one child within --restart-window before it is given up on (default {respawn.max_restarts})",
    )
    p.add_argument(
        "--restart-window",
        type=float,
        default=respawn.window_s,
        metavar="S",
        help=f"the window --max-restarts counts in, seconds (default {respawn.window_s:g})",
    )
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


def dds_profile() -> str:
    """The installed ``config/fastdds.xml`` of primal_sim."""
    from ament_index_python.packages import get_package_share_directory

    return os.path.join(get_package_share_directory("primal_sim"), "config", "fastdds.xml")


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
    if args.stall_steps < 1:
        say("error: --stall-steps must be >= 1")
        return 2
    for name in ("agents", "max_steps", "physical", "steps", "respawn_delay", "max_restarts"):
        if not getattr(args, name) >= 0:  # NaN too
            say(f"error: --{name.replace('_', '-')} must be >= 0")
            return 2
    if not args.restart_window > 0:
        say("error: --restart-window must be > 0")
        return 2

    with tempfile.TemporaryDirectory(prefix="fleet_bringup-") as tmp:
        summary_path = os.path.abspath(args.summary) if args.summary else os.path.join(tmp, "summary.json")
        # Always kept: deaths are placed on its steps, and a restarted sim resumes from it.
        event_log = os.path.abspath(args.event_log) if args.event_log else os.path.join(tmp, "events.jsonl")
        try:
            nodes = node_parameters(
                args.map,
                args.scen,
                args.agents,
                fleet_planner=args.fleet_planner,
                planners_per_process=args.planners_per_process,
                max_steps=args.max_steps,
                seed=args.seed,
                model_path=os.path.abspath(args.model) if args.model else "",
                decision_mode=args.decision_mode,
                torch_threads=args.torch_threads,
                summary_path=summary_path,
                event_log_path=event_log,
                step_timeout_s=args.step_timeout,
                step_resolution=args.step_resolution,
                guidance=args.guidance,
                planner=args.planner,
                wait_for_planners_s=args.wait_for_planners,
                rescue=args.rescue,
                stall_steps=args.stall_steps,
                rescue_timeout_s=args.rescue_timeout,
                step_period_s=args.step_period,
                physical=args.physical,
                agv_speed=args.agv_speed,
                recorded=bool(args.rrd),
                tasks_path=args.tasks,
                lifelong=args.lifelong,
                lifelong_steps=args.steps,
            )
            joins = sorted(parse_join(j) for j in args.join)
            if any(len(goals) > 1 for *_, goals in joins) and not (args.tasks or args.lifelong):
                raise InputError("--join", "several goals need a lifelong scene (--tasks or --lifelong)")
            if joins:
                nodes["sim_node"]["per_robot_moves"] = True  # a joining robot brings a planner_node of its own
            exes = {name: _executable(*node_executable(name)) for name in nodes}
            join_exe = _executable("primal_planner", "planner_node")
            viz_exe = _executable("primal_sim", "fleet_viz") if args.rrd else None
        except InputError as e:
            say(f"error: {e}")
            return 2
        os.environ.setdefault(DDS_PROFILE_ENV, dds_profile())
        import yaml

        def write_params(path: str, sections: dict) -> str:
            with open(path, "w", encoding="utf-8") as f:
                yaml.safe_dump({name: {"ros__parameters": p} for name, p in sections.items()}, f)
            return path

        params_file = write_params(os.path.join(tmp, "params.yaml"), nodes)

        stop_signal = []
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda signum, frame: stop_signal.append(signum))

        def command(exe: str, node_name: str, *params: str) -> list[str]:
            if is_container(node_name):
                own = write_params(os.path.join(tmp, f"{node_name}.yaml"), {"/**": nodes[node_name]})
                return [exe, "--ros-args", *container_arguments(node_name), "--params-file", own]
            cmd = [exe, "--ros-args", "-r", f"__node:={node_name}", "--params-file", params_file]
            return cmd + [a for p in params for a in ("-p", p)]

        def spawn(cmd: list[str]) -> subprocess.Popen:
            return subprocess.Popen(cmd, stdin=subprocess.DEVNULL, preexec_fn=_die_with_parent)

        tail = EventLogTail(event_log)
        resolution = load_map(args.map).resolution if args.physical else 1.0

        def restart_command(name: str, cmd: list[str]) -> list[str]:
            if name == "sim_node" and tail.started:
                return [*cmd, "-p", f"resume_from:={event_log}"]
            rid = nodes.get(name, {}).get("robot_id")
            if name.startswith("emulated_agv_") and rid in tail.cells:
                # A robot whose computer restarts is where it stopped, not back on its start.
                return [
                    *cmd,
                    *(a for k, v in agv_start(tail.cells[rid], resolution).items() for a in ("-p", f"{k}:={v}")),
                ]
            return cmd

        policy = None if args.no_respawn else RespawnPolicy(args.respawn_delay, args.max_restarts, args.restart_window)
        scene = _SceneClient(joins)
        sup = Supervisor(policy, spawn, tail, say, restart_command, scene.report)
        # fleet_viz is not supervised: a restarted recorder would start its recording over.
        viz = {"fleet_viz": spawn([viz_exe, "--rrd", os.path.abspath(args.rrd)])} if viz_exe else {}

        def every_child() -> dict[str, subprocess.Popen]:
            return {**viz, **sup.procs()}

        for name in nodes:
            if name != "sim_node":
                sup.start(name, command(exes[name], name))
        sup.start("sim_node", command(exes["sim_node"], "sim_node"), finishes=True)
        agv_nodes = 2 * args.physical
        say(
            f"started sim_node and {len(nodes) - 1 - args.rescue - agv_nodes} planner process(es) "
            f"for {planned_robots(nodes)} robots"
            + (f" ({args.planners_per_process} planner nodes per {CONTAINER})" if args.planners_per_process > 1 else "")
            + (" and the rescue planner" if args.rescue else "")
            + (f"; {args.physical} of them physical (emulated_agv + agv_bridge)" if args.physical else "")
        )
        sim_status = None
        while sim_status is None:
            for rid in scene.poll():
                sup.start(f"planner_{rid}", command(join_exe, f"planner_{rid}", f"robot_id:={rid}"))
                say(f"{rid} joined the fleet at step {scene.step}; started its planner")
            if stop_signal:
                say("interrupted: stopping the scene")
                _stop(every_child(), first_wait_s=1.0)
                scene.close()
                return 130
            for death in sup.poll():
                name, status = death["process"], death["status"]
                # Failing fast, the lines are as they always were; supervised, they say when.
                exited = f"{name} exited with status {status}"
                at = f"{exited} at step {death['step']}" if death["step"] is not None else exited
                if name == "sim_node" and (status == 0 or policy is None):
                    sim_status = status  # the episode ended (or, failing fast, the scene)
                elif policy is None and name == RESCUE_NODE:
                    # The sim does without it: its robots go back to their planners after rescue_timeout_s.
                    say(f"warning: {exited}; the scene goes on without it")
                elif policy is None:
                    say(f"error: {exited}; stopping the scene")
                    _stop(every_child())
                    return 1
                elif name == "sim_node" and (args.tasks or args.lifelong):
                    say(f"error: {at}; a lifelong run cannot resume from its log: stopping the scene")
                    _stop(every_child())
                    return 1
                elif n := sup.restart(name):
                    how = " from its event log" if name == "sim_node" and tail.started else ""
                    say(
                        f"{at}; restarting it{how} in {policy.delay_s:g} s "
                        f"(restart {n} of {policy.max_restarts} within {policy.window_s:g} s)"
                    )
                else:
                    given_up = (
                        f"{at} after {policy.max_restarts} restart(s) within {policy.window_s:g} s: giving up on it"
                    )
                    if name == "sim_node":
                        say(f"error: {given_up}; stopping the scene")
                        _stop(every_child())
                        return 1
                    say(f"warning: {given_up}; the scene goes on without it")
        scene.close()
        if viz_exe:
            time.sleep(1.0)  # the last state on its way to the recorder
        _stop(every_child())
        if sim_status != 0:
            say(f"error: sim_node exited with status {sim_status}")
            return 1
        try:
            with open(summary_path, encoding="utf-8") as f:
                summary = json.load(f)
        except (OSError, json.JSONDecodeError) as e:
            say(f"error: no summary from sim_node ({e})")
            return 1
        summary["supervision"] = sup.close()
        with write_atomic(summary_path) as tmp_summary, open(tmp_summary, "w", encoding="utf-8") as f:
            json.dump(summary, f, indent=2)
            f.write("\n")
        outcome = (
            f"lifelong run of {summary['steps']} steps: {summary['goals_reached']} goals reached, "
            f"throughput {summary['throughput']:.3f}"
            if "throughput" in summary
            else f"{'solved' if summary['solved'] else 'not solved'} after {summary['steps']} steps: "
            f"{summary['on_goal']}/{summary['num_robots']} robots on goal"
        )
        say(outcome + (f"; summary {summary_path}" if args.summary else ""))
        deaths = summary["supervision"]["deaths"]
        if deaths:
            say(
                f"{len(deaths)} process exit(s), {sum(d['restarted'] for d in deaths)} restarted"
                + (f"; given up on: {', '.join(sup.given_up)}" if sup.given_up else "")
            )
        if args.rrd:
            say(f"Rerun recording {os.path.abspath(args.rrd)} (replay: rerun {args.rrd})")
        return 0


class _SceneClient:
    """fleet_bringup's own node: adds the ``--join`` robots through ``fleet/add_robot`` when the fleet state
    reaches their step, appends their further goals through ``fleet/append_goals``, and publishes every
    process exit and restart on ``fleet/supervision`` (the sim logs them, the viewer marks them)."""

    def __init__(self, joins):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions

        from primal_msgs.msg import FleetState, ProcessEvent
        from primal_msgs.srv import AddRobot, AppendGoals
        from primal_ros.interface import (
            ADD_ROBOT_SERVICE,
            APPEND_GOALS_SERVICE,
            STATE_QOS,
            STATE_TOPIC,
            SUPERVISION_QOS,
            SUPERVISION_TOPIC,
        )

        self._rclpy = rclpy
        self.context = rclpy.context.Context()
        # No rclpy signal handlers: fleet_bringup's own stop the scene.
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node("fleet_bringup", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.todo = list(joins)
        self.step = 0
        self.future = None
        self._appending = False  # self.future is the append_goals call of self.todo[0]
        self._request = AddRobot.Request
        self._append_request = AppendGoals.Request
        self.client = self.node.create_client(AddRobot, ADD_ROBOT_SERVICE)
        self.append_client = self.node.create_client(AppendGoals, APPEND_GOALS_SERVICE)
        if joins:  # a 1024-robot state costs a reader a few ms a step: read only when needed
            self.node.create_subscription(FleetState, STATE_TOPIC, self._on_state, STATE_QOS)
        self.supervision = self.node.create_publisher(ProcessEvent, SUPERVISION_TOPIC, SUPERVISION_QOS)
        self._seq = 0

    def report(self, event: str, record: dict) -> None:
        from primal_ros.interface import process_event_msg

        self._seq += 1
        self.supervision.publish(process_event_msg(self._seq, event, record, self.node.get_clock().now().to_msg()))

    def _on_state(self, msg) -> None:
        self.step = max(self.step, int(msg.step))

    def poll(self) -> list[str]:
        """Spin a little; the ids added since the last call."""
        self.executor.spin_once(timeout_sec=POLL_S)
        added = []
        if self.future is not None and self.future.done():
            (_, rid, _, goals), result = self.todo[0], self.future.result()
            self.future = None
            if not result.success:
                say(f"{'append_goals' if self._appending else 'add_robot'} {rid} refused: {result.message}")
            elif not self._appending:
                added.append(rid)
                if len(goals) > 1:
                    self._appending = True
                    self.future = self.append_client.call_async(
                        self._append_request(robot_id=rid, goals=[grid_cell(g) for g in goals[1:]])
                    )
            if self.future is None:
                self.todo.pop(0)
                self._appending = False
        ready = self.client.service_is_ready() and self.append_client.service_is_ready()
        if self.future is None and self.todo and self.step >= self.todo[0][0] and ready:
            _, rid, cell, goals = self.todo[0]
            self.future = self.client.call_async(
                self._request(robot_id=rid, kind=0, cell=grid_cell(cell), goal=grid_cell(goals[0]))
            )
        return added

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        self._rclpy.try_shutdown(context=self.context)


if __name__ == "__main__":
    sys.exit(main())
