"""The fleet across hosts, and a partition: the sim and half the planners in one network namespace, the
other half in another, joined by a veth pair (192.0.2.0/24), as a sim and the robots' computers are.

Discovery is not limited to localhost here (ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET) and Fast DDS uses UDP
only: its shared-memory transport would carry the traffic past a cut link, since both namespaces share
one kernel. The namespaces are made and removed by the test; it needs root and iproute2.
"""

import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from fleet_helpers import DATA, STAND_IN_PLANNER, STAND_IN_SIM, executable
from primal.eventlog import replay
from primal.fleet import RobotStatus
from primal.movingai import write_map
from ros_helpers import require_ros_env, wait_until

SIM_NODE = executable("primal_sim", "sim_node")
FLEET_PLANNER = executable("primal_planner", "fleet_planner_node")
AGV = executable("primal_sim", "emulated_agv")
BRIDGE = executable("primal_sim", "agv_bridge")
RECORDER = os.path.join(os.path.dirname(__file__), "ros_helpers", "state_recorder.py")
MAP, SCEN = DATA / "sparse-20.map", DATA / "sparse-20.scen"
NEAR = [f"robot_{i}" for i in range(4)]  # planned beside the sim
FAR = [f"robot_{i}" for i in range(4, 8)]  # planned across the link
SUBNET_ENV = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET", "FASTDDS_BUILTIN_TRANSPORTS": "UDPv4"}


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, timeout=10)


class TwoHosts:
    """Namespaces ``sim`` and ``far`` with one veth link between them."""

    def __init__(self):
        tag = str(os.getpid())
        self.sim, self.far = f"primal-{tag}-sim", f"primal-{tag}-far"
        self.links = {self.sim: (f"pv{tag}s", "192.0.2.1/24"), self.far: (f"pv{tag}f", "192.0.2.2/24")}

    def create(self) -> None:
        for ns in self.links:
            _ip("netns", "add", ns)
        (sim_link, _), (far_link, _) = self.links.values()
        _ip("link", "add", sim_link, "type", "veth", "peer", "name", far_link)
        for ns, (link, address) in self.links.items():
            _ip("link", "set", link, "netns", ns)
            for cmd in (
                ["addr", "add", address, "dev", link],
                ["link", "set", link, "up"],
                ["link", "set", "lo", "up"],
                ["route", "add", "224.0.0.0/4", "dev", link],  # DDS discovery is multicast
            ):
                _ip("netns", "exec", ns, "ip", *cmd)

    def set_far_link(self, up: bool) -> None:
        """Down on the far side only: the sim's side keeps its address, so what runs beside it is unaffected."""
        _ip("netns", "exec", self.far, "ip", "link", "set", self.links[self.far][0], "up" if up else "down")

    def remove(self) -> None:
        for ns in self.links:
            subprocess.run(["ip", "netns", "del", ns], capture_output=True, timeout=10)

    def run(self, ns: str | None, args) -> list:
        return (["ip", "netns", "exec", ns] if ns else []) + [str(a) for a in args]


@pytest.fixture
def two_hosts():
    require_ros_env()
    if os.geteuid() != 0 or shutil.which("ip") is None:
        pytest.skip("network namespaces need root and iproute2")
    hosts = TwoHosts()
    try:
        hosts.create()
    except subprocess.CalledProcessError as e:
        hosts.remove()
        pytest.skip(f"cannot make network namespaces here: {e.stderr.decode().strip()}")
    try:
        yield hosts
    finally:
        hosts.remove()


def scene(ros_processes, hosts, out, sim_ns, far_ns, *sim_params, env=None):
    """The sim, a recorder and the near planner in ``sim_ns``, the far robots' planner in ``far_ns``."""
    out.mkdir()
    sim = ros_processes.start(
        hosts.run(
            sim_ns,
            [
                SIM_NODE,
                "--ros-args",
                "-p",
                f"map_path:={MAP}",
                "-p",
                f"scen_path:={SCEN}",
                "-p",
                f"summary_path:={out / 'summary.json'}",
                "-p",
                f"event_log_path:={out / 'events.jsonl'}",
                "-p",
                STAND_IN_SIM,
                *[a for p in sim_params for a in ("-p", p)],
            ],
        ),
        name=f"sim_node-{out.name}",
        env=env,
    )
    recorder = ros_processes.start(
        hosts.run(sim_ns, [sys.executable, RECORDER, "--out", out / "states.jsonl"]),
        name=f"recorder-{out.name}",
        env=env,
    )
    planners = [
        ros_processes.start(
            hosts.run(
                ns,
                [
                    FLEET_PLANNER,
                    "--ros-args",
                    "-r",
                    f"__node:=planner_{side}",
                    "-p",
                    f"robot_ids:=[{', '.join(robots)}]",
                    "-p",
                    STAND_IN_PLANNER,
                ],
            ),
            name=f"planner_{side}-{out.name}",
            env=env,
        )
        for side, ns, robots in (("near", sim_ns, NEAR), ("far", far_ns, FAR))
    ]
    return sim, [recorder, *planners]


def steps_of(events_path) -> list[dict]:
    """The step records of an event log the sim may be writing: a line not yet complete is left out."""
    if not events_path.exists():
        return []
    records = []
    for line in events_path.read_text().splitlines():
        try:
            records.append(json.loads(line))
        except json.JSONDecodeError:
            break
    return [e for e in records if e["event"] == "step"]


def moves(events_path):
    return [{r["robot_id"]: (r["from"], r["to"]) for r in e["robots"]} for e in steps_of(events_path)]


def test_a_fleet_across_two_hosts_decides_as_on_one(ros_processes, two_hosts, tmp_path):
    params = ("step_timeout_s:=10.0", "max_steps:=60")
    runs = {}
    for name, sim_ns, far_ns, env in (
        ("one-host", None, None, None),
        ("two-hosts", two_hosts.sim, two_hosts.far, SUBNET_ENV),
    ):
        sim, others = scene(ros_processes, two_hosts, tmp_path / name, sim_ns, far_ns, *params, env=env)
        wait_until(
            lambda sim=sim: sim.returncode is not None, f"the {name} run to finish", timeout=120, processes=others
        )
        assert sim.returncode == 0, sim.describe()
        ros_processes.stop(*others)
        summary = json.loads((tmp_path / name / "summary.json").read_text())
        assert summary["solved"] and summary["missing_moves"] == 0, summary
        runs[name] = moves(tmp_path / name / "events.jsonl")
    assert runs["two-hosts"] == runs["one-host"]


def test_a_cut_link_holds_the_far_robots_and_they_rejoin_when_it_heals(ros_processes, two_hosts, tmp_path):
    out = tmp_path / "partition"
    sim, others = scene(
        ros_processes,
        two_hosts,
        out,
        two_hosts.sim,
        two_hosts.far,
        "step_timeout_s:=0.5",
        "step_period_s:=0.3",
        "stale_after_missing:=2",
        "max_steps:=120",
        env=SUBNET_ENV,
    )
    events = out / "events.jsonl"
    wait_until(lambda: len(steps_of(events)) >= 2, "two steps over the link", timeout=120, processes=[sim, *others])
    two_hosts.set_far_link(False)
    cut_at = len(steps_of(events))

    def far_missing_in_a_row() -> int:
        run = 0
        for e in steps_of(events)[cut_at:]:
            far = [r for r in e["robots"] if r["robot_id"] in FAR]
            run = run + 1 if all(r["move"] == "missing" for r in far) else 0
        return run

    wait_until(lambda: far_missing_in_a_row() >= 4, "4 steps without the far planner", timeout=60, processes=[sim])
    two_hosts.set_far_link(True)
    healed_at = len(steps_of(events))
    wait_until(lambda: sim.returncode is not None, "the fleet to finish", timeout=120, processes=others)
    assert sim.returncode == 0, sim.describe()
    ros_processes.stop(*others)

    summary = json.loads((out / "summary.json").read_text())
    report = replay(events, out / "summary.json")
    assert report.violations == [] and summary["solved"], (report, summary)
    steps = steps_of(events)
    cut = steps[cut_at:healed_at]
    # While cut off, the far robots stay where they are and nobody enters their cells; the near ones go on.
    for e in cut:
        held = [r for r in e["robots"] if r["move"] == "missing"]
        assert {r["robot_id"] for r in held} <= set(FAR) and all(r["to"] == r["from"] for r in held), e
        cells = [r["from"] for r in held]
        assert not [r for r in e["robots"] if r["to"] in cells and r not in held], e
    assert any(r["move"] == "accepted" for e in cut for r in e["robots"] if r["robot_id"] in NEAR)
    # The fleet state showed them STALE, and after the link came back they moved again, accepted.
    states = [json.loads(line) for line in (out / "states.jsonl").read_text().splitlines()]
    stale = {rid for s in states for rid, (_, _, status) in s["robots"].items() if status == RobotStatus.STALE}
    assert stale == set(FAR), stale
    after = steps[healed_at:]
    assert all(any(r["robot_id"] == rid and r["move"] == "accepted" for e in after for r in e["robots"]) for rid in FAR)
    assert {s["robot_id"] for s in summary["silent_robots"]} == set(FAR), summary["silent_robots"]


def test_a_physical_robot_whose_bridge_is_cut_off_is_held_stale_and_rejoins(ros_processes, two_hosts, tmp_path):
    """The robot's computer (its emulated AGV and agv_bridge) across the link, the sim and the planner beside
    each other: while cut off, the robot is held STALE where it is and the simulated robot goes on."""
    write_map(tmp_path / "m.map", np.zeros((4, 8), dtype=bool))
    (tmp_path / "fleet.yaml").write_text(
        "robots:\n  - {robot_id: d, cell: [0, 0], goal: [7, 0]}\n  - {robot_id: a, cell: [0, 3], goal: [7, 3]}\n"
    )
    out = tmp_path / "run"
    out.mkdir()
    run = two_hosts.run
    sim = ros_processes.start(
        run(
            two_hosts.sim,
            [
                SIM_NODE,
                "--ros-args",
                *[
                    a
                    for p in (
                        f"map_path:={tmp_path / 'm.map'}",
                        f"fleet_path:={tmp_path / 'fleet.yaml'}",
                        "physical_robots:=d",
                        "physical_stale_s:=1.0",
                        "step_timeout_s:=0.5",
                        "step_period_s:=0.5",
                        "max_steps:=200",
                        f"summary_path:={out / 'summary.json'}",
                        f"event_log_path:={out / 'events.jsonl'}",
                        STAND_IN_SIM,
                    )
                    for a in ("-p", p)
                ],
            ],
        ),
        name="sim_node",
        env=SUBNET_ENV,
    )
    others = [
        ros_processes.start(
            run(two_hosts.sim, [sys.executable, RECORDER, "--out", out / "states.jsonl"]),
            name="recorder",
            env=SUBNET_ENV,
        ),
        ros_processes.start(
            run(two_hosts.sim, [FLEET_PLANNER, "--ros-args", "-p", STAND_IN_PLANNER]),
            name="planner",
            env=SUBNET_ENV,
        ),
        ros_processes.start(run(two_hosts.far, [AGV, "--ros-args", "-p", "robot_id:=d"]), name="agv", env=SUBNET_ENV),
        ros_processes.start(
            run(two_hosts.far, [BRIDGE, "--ros-args", "-p", "robot_id:=d"]), name="bridge", env=SUBNET_ENV
        ),
    ]
    states_path = out / "states.jsonl"

    def states() -> list[dict]:
        if not states_path.exists():
            return []
        return [json.loads(line) for line in states_path.read_text().splitlines() if line.endswith("}")]

    def d_moved() -> bool:
        return any(s["robots"]["d"][:2] != [0, 0] for s in states())

    wait_until(d_moved, "d to make a move over the link", timeout=120, processes=[sim, *others])
    two_hosts.set_far_link(False)
    cut_at = len(states())
    wait_until(
        lambda: any(s["robots"]["d"][2] == RobotStatus.STALE for s in states()[cut_at:]),
        "d held STALE",
        timeout=60,
        processes=[sim],
    )
    held = states()[-1]["robots"]["d"][:2]
    wait_until(lambda: len(states()) >= cut_at + 6, "the fleet stepping without d", timeout=60, processes=[sim])
    during = states()[cut_at:]
    two_hosts.set_far_link(True)
    wait_until(lambda: sim.returncode is not None, "the fleet to finish", timeout=120, processes=others)
    assert sim.returncode == 0, sim.describe()
    ros_processes.stop(*others)

    summary = json.loads((out / "summary.json").read_text())
    report = replay(out / "events.jsonl", out / "summary.json")
    assert report.violations == [] and summary["solved"], (report, summary)
    stale = [s for s in during if s["robots"]["d"][2] == RobotStatus.STALE]
    assert all(s["robots"]["d"][:2] == held for s in stale), stale  # held where it was
    assert len({tuple(s["robots"]["a"][:2]) for s in during}) > 1  # a went on meanwhile
    last = states()[-1]["robots"]["d"]
    assert last[:2] == [7, 0] and last[2] == RobotStatus.ON_GOAL, last
