"""`primal eval`: the paper's study on a tiny subset, every planner on the same instances."""

import json
import subprocess
import sys

import pytest

from primal.errors import InputError
from primal.evaluate import Cell, cell_instances, paper_cells, parse_cells, wilson_interval
from primal.policy.model_io import save_model
from primal.policy.network import NetConfig, PrimalNet


def test_cells_parse_and_paper_grid():
    assert parse_cells("10:0.3:4,8;40:0.1:64") == [Cell(10, 0.3, 4), Cell(10, 0.3, 8), Cell(40, 0.1, 64)]
    cells = paper_cells()
    assert max(c.agents for c in cells if c.size == 10) == 32 and max(c.agents for c in cells if c.size == 20) == 128
    assert max(c.agents for c in cells if c.size == 160) == 1024 and {c.density for c in cells} == {0.0, 0.1, 0.2, 0.3}
    with pytest.raises(InputError, match="SIZE:DENSITY"):
        parse_cells("10:0.3")


def test_success_intervals_are_wilson_scores():
    lo, hi = wilson_interval(9, 10)
    assert abs(lo - 0.5958) < 1e-3 and abs(hi - 0.9821) < 1e-3
    assert wilson_interval(0, 10)[0] == 0.0 and abs(wilson_interval(0, 10)[1] - 0.2775) < 1e-3
    assert wilson_interval(100, 100)[1] == 1.0 and wilson_interval(0, 0) == (0.0, 1.0)
    narrow, wide = wilson_interval(90, 100), wilson_interval(9, 10)
    assert wide[0] < narrow[0] < 0.9 < narrow[1] < wide[1]


def test_instances_are_the_same_for_every_run():
    a, b = cell_instances(Cell(10, 0.3, 4), 3, seed=1), cell_instances(Cell(10, 0.3, 4), 3, seed=1)
    assert [x.starts for x in a] == [x.starts for x in b] and all((x.grid == y.grid).all() for x, y in zip(a, b))


@pytest.mark.slow
def test_eval_command_end_to_end(tmp_path):
    model = tmp_path / "m.safetensors"
    save_model(
        model,
        PrimalNet(NetConfig(conv1=8, conv2=8, hidden=16, goal_features=4, lstm=8)),
        {"observation": {"distance_cap": 75.0}},
    )
    out = tmp_path / "eval.json"
    cmd = [
        sys.executable,
        "-m",
        "primal.cli",
        "eval",
        "--cells",
        "10:0.2:2,4",
        "--planners",
        "primal,odrm:2,lacam",
        "--instances",
        "2",
        "--model",
        str(model),
        "--out",
        str(out),
        "--plot",
        str(tmp_path / "eval.png"),
        "--no-progress",
    ]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    doc = json.loads(out.read_text())
    rows = {(x["cell"], x["planner"]): x for x in doc["results"]}
    assert set(rows) == {(c, p) for c in ("10/0.2/2", "10/0.2/4") for p in ("primal", "odrm:2", "lacam")}
    assert rows[("10/0.2/2", "lacam")]["success"] == 1.0  # instances are solvable by construction
    assert rows[("10/0.2/2", "lacam")]["success_ci95"] == [round(v, 4) for v in wilson_interval(2, 2)]
    assert rows[("10/0.2/2", "odrm:2")]["mean_sum_of_costs"] >= rows[("10/0.2/2", "lacam")]["mean_sum_of_costs"] / 2
    assert "10/0.2/2" in r.stdout and (tmp_path / "eval.png").stat().st_size > 0
    # --resume skips what is done.
    r = subprocess.run(cmd + ["--resume"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and len(json.loads(out.read_text())["results"]) == 6


def test_a_planner_spec_names_the_whole_decision_rule(tmp_path):
    from primal.evaluate import PlannerSpec

    model = tmp_path / "m.safetensors"
    save_model(
        model, PrimalNet(NetConfig(conv1=8, conv2=8, hidden=16, goal_features=4, lstm=8)), {"temperature_clear": 0.5}
    )
    runner = PlannerSpec(
        "primal:mode=sample,action_filter=valid,temperature=1,temperature_clear=0.4,yield_blocking=0.2",
        str(model),
        {},
        0,
    ).runner
    rule = runner.rule
    assert (rule.mode, rule.action_filter, rule.temperature, rule.clear) == ("sample", "valid", 1.0, 0.4)
    assert rule.temperature_goal is None and rule.yield_blocking == 0.2
    assert PlannerSpec("primal", str(model), {}, 0).runner.rule.yield_blocking is None  # the model's rule: no yielding
    with pytest.raises(InputError, match="--planners.*yield_blocking"):
        PlannerSpec(
            "primal:mode=sample,action_filter=valid,temperature_clear=0.5,yield_blocking=1.5", str(model), {}, 0
        )
    assert PlannerSpec("primal:yield_passage=1", str(model), {}, 0).runner.rule.yield_passage
    assert not PlannerSpec("primal", str(model), {}, 0).runner.rule.yield_passage
    with pytest.raises(InputError, match="--planners.*0 or 1"):
        PlannerSpec("primal:yield_passage=yes", str(model), {}, 0)


def test_the_shielded_policy_and_plain_pibt_run_in_the_study_with_valid_plans(tmp_path):
    from primal.evaluate import Cell, PlannerSpec, cell_instances

    model = tmp_path / "m.safetensors"
    save_model(model, PrimalNet(NetConfig(conv1=8, conv2=8, hidden=16, goal_features=4, lstm=8)), {})
    inst = cell_instances(Cell(10, 0.2, 6), 2, 0)
    for name in ("pibt", "primal+shield", "primal+shield:mode=sample"):
        spec = PlannerSpec(name, str(model), {}, 0)
        # an untrained policy under the shield still makes progress (patience): the plans are validated when solved
        runs = [spec.run(i, k) for k, i in enumerate(inst)]
        assert all(r["solved"] for r in runs), (name, runs)
    with pytest.raises(InputError, match="unknown planner.*primal\\+shield"):
        PlannerSpec("shield", str(model), {}, 0)


@pytest.mark.slow
def test_eval_on_two_ray_workers_gives_the_single_process_results(tmp_path, local_ray, capsys):
    """`primal eval --workers 2` on the session's local Ray: the same document as one process (the same
    instances and, for every planner, the same runs), but for the runtimes."""
    from primal.cli import main

    args = ["eval", "--cells", "10:0.3:4,8", "--planners", "primal,primal-sample,pibt,lacam", "--instances", "5"]
    args += ["--seed", "3", "--no-progress"]
    assert main([*args, "--out", str(tmp_path / "one.json")]) == 0
    assert main([*args, "--out", str(tmp_path / "two.json"), "--workers", "2"]) == 0
    assert local_ray.is_initialized()  # the session's runtime, neither replaced nor stopped

    def without_runtimes(path):
        doc = json.loads(path.read_text())
        rows = [{k: v for k, v in r.items() if k != "median_runtime_s"} for r in doc.pop("results")]
        return doc, rows

    one, two = without_runtimes(tmp_path / "one.json"), without_runtimes(tmp_path / "two.json")
    assert len(one[1]) == 8 and one == two
    capsys.readouterr()
    assert main([*args, "--out", str(tmp_path / "x.json"), "--ray-address", "127.0.0.1:1"]) == 2
    assert capsys.readouterr().err.strip() == "--ray-address: needs --workers N"
