"""Every node's parameters are declared once (primal_ros.parameters): the shipped YAML files, fleet_bringup and the
launch file agree with those tables, and a node refuses a value out of range in one line."""

from pathlib import Path

import pytest
import yaml

from ros_helpers import require_ros_env

SRC = Path(__file__).resolve().parents[1] / "ros_ws" / "src"
# Shipped parameter file -> the node it is for.
SHIPPED_YAML = {
    SRC / "primal_sim" / "config" / "sim.yaml": "sim_node",
    SRC / "primal_planner" / "config" / "planner.yaml": "planner_node",
    SRC / "primal_planner" / "config" / "fleet_planner.yaml": "fleet_planner_node",
}


@pytest.fixture(autouse=True)
def _ros_env():
    require_ros_env()


def test_every_shipped_yaml_is_listed():
    assert set(SRC.glob("*/config/*.yaml")) == set(SHIPPED_YAML)


@pytest.mark.parametrize("path", sorted(SHIPPED_YAML), ids=lambda p: p.name)
def test_a_shipped_yaml_sets_declared_parameters_to_their_defaults(path):
    from primal_ros.parameters import NODES

    table = NODES[SHIPPED_YAML[path]]
    values = yaml.safe_load(path.read_text())["/**"]["ros__parameters"]
    assert set(values) - set(table) == set(), f"{path.name}: keys no node declares"
    for name, value in values.items():
        table[name].check(name, value)
        assert value == table[name].default, (
            f"{path.name}: {name} is {value!r}, the node's default {table[name].default!r}"
        )
        assert type(value) is type(table[name].default), f"{path.name}: {name} has another type than the node's"


def test_ranges_are_in_the_descriptors_and_checked():
    from primal.errors import InputError
    from primal_ros.parameters import AGV_BRIDGE, NODES, SIM_NODE

    for table in NODES.values():
        for name, p in table.items():
            d = p.descriptor()
            assert d.read_only and d.description == p.description
            assert bool(d.floating_point_range or d.integer_range) == (p.low is not None), name
            p.check(name, p.default)  # every default is valid
    (r,) = SIM_NODE["step_timeout_s"].descriptor().floating_point_range
    assert r.from_value == 0.0 and r.to_value > 1e300
    assert SIM_NODE["max_steps"].descriptor().integer_range[0].from_value == 0
    for bad in (-1.0, float("nan"), float("inf")):
        with pytest.raises(InputError, match=r"^step_timeout_s: must be a number >= 0, got"):
            SIM_NODE["step_timeout_s"].check("step_timeout_s", bad)
    with pytest.raises(InputError, match=r"must be a number > 0, got 0.0"):
        SIM_NODE["resolution"].check("resolution", 0.0)
    with pytest.raises(InputError, match=r"must be a number in \(0, 0.5\], got 0.6"):
        AGV_BRIDGE["tolerance"].check("tolerance", 0.6)


def test_a_value_out_of_range_is_refused_as_bad_input(ros_context):
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    from primal.errors import InputError
    from primal_ros.parameters import RESCUE_PLANNER, declare

    node = Node("range_probe", context=ros_context, parameter_overrides=[Parameter("stall_steps", value=0)])
    try:
        with pytest.raises(InputError, match=r"^stall_steps: must be an integer >= 1$"):
            declare(node, RESCUE_PLANNER)
    finally:
        node.destroy_node()
    node = Node("range_probe_ok", context=ros_context, parameter_overrides=[Parameter("stall_steps", value=3)])
    try:
        assert declare(node, RESCUE_PLANNER)["stall_steps"] == 3
        assert node.describe_parameter("stall_steps").integer_range[0].from_value == 1
    finally:
        node.destroy_node()


def test_bringup_and_the_launch_file_take_the_nodes_defaults():
    from primal_bringup.bringup import WAIT_FOR_PLANNERS_S, build_parser
    from primal_ros.parameters import RESCUE_PLANNER, SIM_NODE

    args = build_parser().parse_args(["--map", "m", "--scen", "s"])
    assert args.max_steps == SIM_NODE["max_steps"].default
    assert args.step_timeout == SIM_NODE["step_timeout_s"].default
    assert args.step_period == SIM_NODE["step_period_s"].default
    assert args.rescue_timeout == SIM_NODE["rescue_timeout_s"].default
    assert args.stall_steps == RESCUE_PLANNER["stall_steps"].default
    assert args.steps == SIM_NODE["lifelong_steps"].default and args.lifelong == SIM_NODE["lifelong"].default
    # The bring-up's own wait: it starts every planner process at once (the sim's default is for a sim alone).
    assert args.wait_for_planners == WAIT_FOR_PLANNERS_S

    # The launch file's defaults are read from the same tables, never written as numbers (ros2 launch is not
    # on the pip path: read it as source).
    import ast

    tree = ast.parse((SRC / "primal_bringup" / "launch" / "fleet.launch.py").read_text())
    (arguments,) = [n.value for n in tree.body if isinstance(n, ast.Assign) and n.targets[0].id == "ARGUMENTS"]
    defaults = {k.value: v.elts[0] for k, v in zip(arguments.keys, arguments.values)}
    for name in ("max_steps", "step_timeout", "stall_steps", "rescue_timeout", "lifelong", "lifelong_steps"):
        assert ast.unparse(defaults[name]).startswith("str("), f"fleet.launch.py: {name} has a literal default"
