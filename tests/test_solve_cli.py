"""``primal solve`` end to end, as a subprocess: the PLAN.json contract, coordinates, exit codes."""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import pytest

from primal.grid import movingai_to_world
from primal.movingai import read_map
from primal.plans import sum_of_costs, validate_plan

ROOT = Path(__file__).resolve().parents[1]
MAPS = ROOT / "maps"


def primal(*args: str, timeout: float = 120.0) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT / "ros_ws" / "src" / "primal"), env.get("PYTHONPATH", "")])
    return subprocess.run(
        [sys.executable, "-m", "primal.cli", *args], capture_output=True, text=True, timeout=timeout, env=env, cwd=ROOT
    )


def children_cpu_s() -> float:
    """CPU seconds of this process's finished children so far."""
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def scen_cells(path: Path, n: int) -> list[tuple[tuple[int, int], tuple[int, int]]]:
    """(start, goal) of the first ``n`` agents as written in the file (MovingAI frame)."""
    rows = [line.split("\t") for line in path.read_text().splitlines()[1:] if line.strip()]
    return [((int(r[4]), int(r[5])), (int(r[6]), int(r[7]))) for r in rows[:n]]


@pytest.mark.parametrize(
    "planner, extra",
    [
        ("cbs", []),
        ("odrm", ["--epsilon", "2"]),
        ("pibt", []),
        pytest.param("primal+shield", [], marks=pytest.mark.slow),
    ],
)
def test_solve_writes_a_valid_plan_in_movingai_coordinates(tmp_path, planner, extra):
    out = tmp_path / "plan.json"
    name = "random-20-30"
    res = primal(
        "solve",
        "--map",
        str(MAPS / f"{name}.map"),
        "--scen",
        str(MAPS / f"{name}.scen"),
        "--agents",
        "6",
        "--planner",
        planner,
        *extra,
        "--time-limit",
        "30",
        "--out",
        str(out),
    )
    assert res.returncode == 0, res.stderr
    doc = json.loads(out.read_text())
    assert set(doc) == {"planner", "solved", "reason", "runtime_s", "sum_of_costs", "makespan", "paths"}
    assert doc["planner"] == planner and doc["solved"] is True and doc["reason"] is None
    assert (
        isinstance(doc["runtime_s"], float)
        and isinstance(doc["sum_of_costs"], int)
        and isinstance(doc["makespan"], int)
    )
    cells = scen_cells(MAPS / f"{name}.scen", 6)
    assert len(doc["paths"]) == 6
    for path, (start, goal) in zip(doc["paths"], cells):
        assert tuple(path[0]) == start and tuple(path[-1]) == goal  # file coordinates, y from the top line
        assert all(isinstance(c, list) and len(c) == 2 and all(isinstance(v, int) for v in c) for c in path)
    grid = read_map(MAPS / f"{name}.map")
    h = grid.shape[0]
    world = [[movingai_to_world(tuple(c), h) for c in p] for p in doc["paths"]]
    starts = [movingai_to_world(s, h) for s, _ in cells]
    goals = [movingai_to_world(g, h) for _, g in cells]
    validate_plan(grid, starts, goals, world)
    assert sum_of_costs(world, goals) == doc["sum_of_costs"]


@pytest.mark.slow
def test_unsolved_runs_exit_zero(tmp_path):
    out = tmp_path / "plan.json"
    res = primal(
        "solve",
        "--map",
        str(MAPS / "corridor-deadend.map"),
        "--scen",
        str(MAPS / "corridor-deadend.scen"),
        "--planner",
        "cbs",
        "--out",
        str(out),
    )
    assert res.returncode == 0, res.stderr
    doc = json.loads(out.read_text())
    assert (doc["solved"], doc["reason"], doc["sum_of_costs"], doc["makespan"]) == (False, "no_solution", None, None)
    assert isinstance(doc["paths"], list)

    t0, c0 = time.perf_counter(), children_cpu_s()
    res = primal(
        "solve",
        "--map",
        str(MAPS / "random-40-10.map"),
        "--scen",
        str(MAPS / "random-40-10.scen"),
        "--planner",
        "odrm",
        "--time-limit",
        "1",
        "--out",
        str(out),
    )
    wall, cpu = time.perf_counter() - t0, children_cpu_s() - c0
    assert res.returncode == 0, res.stderr
    doc = json.loads(out.read_text())
    assert (doc["solved"], doc["reason"], doc["paths"]) == (False, "timeout", [])
    # At most 0.1 s past the limit, not counting time the command spent waiting for a core on a loaded machine.
    assert doc["runtime_s"] <= 1.1 + max(0.0, wall - cpu)


@pytest.mark.slow
def test_bad_input_is_one_line_on_stderr(tmp_path):
    out = str(tmp_path / "plan.json")
    ragged = tmp_path / "ragged.map"
    ragged.write_text("type octile\nheight 2\nwidth 3\nmap\n...\n..\n")
    cases = [
        (["--map", str(tmp_path / "missing.map"), "--scen", str(MAPS / "random-10-30.scen")], "missing.map"),
        (["--map", str(ragged), "--scen", str(MAPS / "random-10-30.scen")], "ragged.map:6"),
        (
            [
                "--map",
                str(MAPS / "corridor-deadend.map"),
                "--scen",
                str(MAPS / "corridor-deadend.scen"),
                "--agents",
                "3",
            ],
            "3 agents asked for",
        ),
        (["--map", str(MAPS / "random-10-30.map"), "--scen", str(MAPS / "random-20-30.scen")], "20x20"),
        (
            [
                "--map",
                str(MAPS / "corridor-deadend.map"),
                "--scen",
                str(MAPS / "corridor-deadend.scen"),
                "--epsilon",
                "0.5",
            ],
            "--epsilon",
        ),
        (
            [
                "--map",
                str(MAPS / "corridor-deadend.map"),
                "--scen",
                str(MAPS / "corridor-deadend.scen"),
                "--agents",
                "many",
            ],
            "--agents",
        ),
        (
            [
                "--map",
                str(MAPS / "corridor-deadend.map"),
                "--scen",
                str(MAPS / "corridor-deadend.scen"),
                "--shield-patience",
                "-1",
            ],
            "--shield-patience",
        ),
    ]
    for args, needle in cases:
        res = primal("solve", *args, "--planner", "odrm", "--out", out)
        assert res.returncode != 0, args
        lines = res.stderr.strip().splitlines()
        assert len(lines) == 1 and needle in lines[0], res.stderr
        assert not os.path.exists(out)
