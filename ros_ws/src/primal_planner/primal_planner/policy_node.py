"""What the two planner nodes share: model parameters, the map, fleet state in, one GridMove per robot out."""

from __future__ import annotations

from collections.abc import Collection

import numpy as np
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node

from nav_msgs.msg import OccupancyGrid
from primal_msgs.msg import FleetState, GridMove

from primal.errors import InputError
from primal.fleet import RESCUE
from primal.policy.fleet_decider import FleetDecider, RobotView

from .interface import (
    MAP_QOS, MAP_TOPIC, MOVE_PUB_EVENTS, MOVE_QOS, STATE_QOS, STATE_TOPIC, map_msg_to_grid, move_msg, move_topic,
    robot_views,
)


def read_only(description: str) -> ParameterDescriptor:
    # The model and the robots are fixed when the node starts; changing them later is refused.
    return ParameterDescriptor(description=description, read_only=True)


class PolicyPlannerNode(Node):
    """Runs the policy on every FleetState for the robots :meth:`controlled` names."""

    def __init__(self, node_name: str, **kwargs):
        super().__init__(node_name, **kwargs)
        self.declare_parameter("model_path", "", read_only("model file (.safetensors); empty: the shipped model"))
        self.declare_parameter("distance_cap", 0.0, read_only("goal distance cap of the observation; 0: the model's"))
        self.declare_parameter("decision_mode", "", read_only("greedy or sample; empty: the model's, else greedy"))
        self.declare_parameter("seed", 0, read_only("seed of sampled decisions (drawn per robot and step)"))
        # One thread: on a shared CPU torch's thread pool costs more than it brings (measured: 2 threads are
        # 2-5x slower on 2 busy cores), and per-robot processes must not fight each other.
        self.declare_parameter("torch_threads", 1, read_only("torch CPU threads; 0: torch's default"))
        self._move_publishers: dict[str, object] = {}
        self.setup_robots()
        self.decider = FleetDecider(self._load_runner(), self._distance_cap())
        self._pending: FleetState | None = None  # a state that came before the map
        # Moves held until their topic is matched with the sim: a volatile message sent before that is lost.
        self._outbox: dict[str, GridMove] = {}
        self._outbox_timer = self.create_timer(0.01, self._flush_outbox)
        self._outbox_timer.cancel()
        self.create_subscription(OccupancyGrid, MAP_TOPIC, self.on_map, MAP_QOS)
        self.create_subscription(FleetState, STATE_TOPIC, self.on_state, STATE_QOS)

    def _distance_cap(self) -> float | None:
        cap = self.get_parameter("distance_cap").value
        if not isinstance(cap, float) or not np.isfinite(cap) or cap < 0:
            raise InputError("distance_cap", f"must be a number >= 0 (0: the model's), got {cap!r}")
        return cap or None

    def _load_runner(self):
        import torch

        from primal.policy.model_io import default_model_path, load_model
        from primal.policy.rollout import DECISION_MODES, PolicyRunner

        threads = self.get_parameter("torch_threads").value
        if not isinstance(threads, int) or threads < 0:
            raise InputError("torch_threads", f"must be an integer >= 0, got {threads!r}")
        if threads:
            torch.set_num_threads(threads)
        path = self.get_parameter("model_path").value or str(default_model_path())
        net, meta = load_model(path)
        mode = self.get_parameter("decision_mode").value or meta.get("decision_mode") or "greedy"
        if mode not in DECISION_MODES:
            raise InputError("decision_mode", f"must be one of {DECISION_MODES}, got {mode!r}")
        seed = self.get_parameter("seed").value
        self.get_logger().info(f"model {path} ({mode})")
        return PolicyRunner(net, meta, mode, seed)

    def setup_robots(self) -> None:
        """Declare and check the parameters naming the robots (before the model loads)."""
        raise NotImplementedError

    def controlled(self, robots: list[RobotView]) -> Collection[str]:
        """The robot ids this node decides for, given the robots of the current state."""
        raise NotImplementedError

    def publisher(self, robot_id: str):
        pub = self._move_publishers.get(robot_id)
        if pub is None:
            pub = self._move_publishers[robot_id] = self.create_publisher(
                GridMove, move_topic(robot_id), MOVE_QOS, event_callbacks=MOVE_PUB_EVENTS)
        return pub

    def drop_publishers(self, keep: Collection[str]) -> None:
        for rid in [r for r in self._move_publishers if r not in keep]:
            self.destroy_publisher(self._move_publishers.pop(rid))
            self._outbox.pop(rid, None)

    def _send(self, robot_id: str, msg: GridMove) -> None:
        pub = self.publisher(robot_id)
        if pub.get_subscription_count() > 0:
            pub.publish(msg)
        else:
            self._outbox[robot_id] = msg
            if self._outbox_timer.is_canceled():
                self._outbox_timer.reset()

    def _flush_outbox(self) -> None:
        for rid, msg in list(self._outbox.items()):
            pub = self._move_publishers.get(rid)
            if pub is not None and pub.get_subscription_count() > 0:
                pub.publish(msg)
                del self._outbox[rid]
        if not self._outbox:
            self._outbox_timer.cancel()

    def on_map(self, msg: OccupancyGrid) -> None:
        try:
            grid = map_msg_to_grid(msg)
        except InputError as e:
            self.get_logger().warning(f"ignored a map: {e}")
            return
        if self.decider.set_map(grid):
            self.get_logger().info(f"map {grid.shape[1]}x{grid.shape[0]}")
        if self._pending is not None:
            pending, self._pending = self._pending, None
            self.on_state(pending)

    def on_state(self, msg: FleetState) -> None:
        if not self.decider.has_map:
            self._pending = msg
            return
        robots = robot_views(msg)
        if self.decider.last_step != int(msg.step):
            self._outbox.clear()  # held moves are for an older step
        # Robots the rescue planner commands in this state are its alone (primal.fleet.FleetSim.set_rescue);
        # leaving them out also drops their memory, so the policy restarts them from the zero state.
        rescued = {r.robot_id for r in msg.robots if r.planner == RESCUE}
        controlled = [rid for rid in self.controlled(robots) if rid not in rescued]
        decisions, warnings = self.decider.decide(int(msg.step), robots, controlled)
        for w in warnings:
            self.get_logger().warning(f"fleet state {msg.step}: {w}")
        stamp = self.get_clock().now().to_msg()
        for d in decisions:
            self._send(d.robot_id, move_msg(d, stamp))
